"""Detours round parked agents (rlorca.detour), the earlier form round standing ones and the
form round standing ones of higher priority: cases checkable by hand, an exactly symmetric
start, and the crowd version against the one-agent one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca import detour
from rlorca.detour import (SIDES, detour_goal, detour_goal_reference, detour_goals, priorities, shortest_path,
                           wall_mask)
from rlorca.neighbours import nearest_within

R = 0.25  # [m] every disc's radius here
M = 0.03  # [m] safety margin
KEEP_OUT = 2 * R + 2 * M  # [m]
STANDING = 0.05  # [m/s]


def goal_for(position, goal, nbr_pos, nbr_vel=None):
    nbr_pos = np.asarray(nbr_pos, dtype=float).reshape(-1, 2)
    nbr_vel = np.zeros_like(nbr_pos) if nbr_vel is None else np.asarray(nbr_vel, dtype=float)
    return detour_goal(np.asarray(position, float), np.array([0.5, 0.0]), np.asarray(goal, float), R, nbr_pos, nbr_vel,
                       np.full(len(nbr_pos), R), STANDING, M)


def test_a_free_way_leaves_the_goal_as_it_is():
    goal = np.array([4.0, 0.0])
    assert goal_for([0, 0], goal, []) is goal or np.array_equal(goal_for([0, 0], goal, []), goal)
    # Standing beside the way (farther than the keep-out distance from the segment): no detour.
    assert np.array_equal(goal_for([0, 0], goal, [[2.0, KEEP_OUT + 0.01], [5.0, 0.0]]), goal)


def test_a_moving_neighbour_in_the_way_is_left_to_orca():
    goal = np.array([4.0, 0.0])
    assert np.array_equal(goal_for([0, 0], goal, [[2.0, 0.0]], [[0.0, 0.3]]), goal)


def test_one_standing_neighbour_on_the_way_is_passed_round_its_polygon():
    """Agent at the origin, goal 4 m ahead, a parked agent halfway: the path runs through
    the octagon's top (or bottom) corner, 0.56 / cos(22.5 deg) = 0.606 m above the disc's centre,
    so it is 2 hypot(2, 0.606) = 4.180 m long, and the policy sees the goal that far along
    the first leg."""
    shown = goal_for([0, 0], [4, 0], [[2.0, 0.0]])
    corner_out = KEEP_OUT / math.cos(math.pi / SIDES) * (1 + 1e-6)
    length = 2 * math.hypot(2.0, corner_out)
    assert np.linalg.norm(shown) == pytest.approx(length, rel=1e-9)
    assert abs(shown[1]) / shown[0] == pytest.approx(corner_out / 2.0, rel=1e-9)  # towards the corner


def test_a_wall_with_a_gap_too_narrow_is_gone_round_at_its_end():
    """Five parked agents 0.9 m apart across the way (gaps narrower than the 1.12 m an
    agent needs): the path leaves round the wall's nearer end."""
    wall = [[2.0, y] for y in (-1.6, -0.7, 0.2, 1.1, 2.0)]
    first, length = shortest_path(np.array([0.0, 0.0]), np.array([4.0, 0.0]), np.array(wall),
                                  np.full(5, KEEP_OUT))
    assert first[1] < -1.6 and first[0] < 2.0  # a corner below the lower end, the nearer one
    shown = goal_for([0, 0], [4, 0], wall)
    assert np.linalg.norm(shown) == pytest.approx(length)
    assert length > 2 * math.hypot(2.0, 1.6 + KEEP_OUT) - 1e-9


def test_a_goal_walled_in_all_round_is_left_as_it_is():
    ring = [[4 + 0.9 * math.cos(a), 0.9 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 7)[:-1]]
    assert shortest_path(np.array([0.0, 0.0]), np.array([4.0, 0.0]), np.array(ring), np.full(6, KEEP_OUT)) is None
    assert np.array_equal(goal_for([0, 0], [4, 0], ring), [4, 0])


def test_a_neighbour_standing_on_the_goal_or_on_the_agent_is_left_out():
    assert np.array_equal(goal_for([0, 0], [4, 0], [[3.9, 0.1]]), [4, 0])
    assert np.array_equal(goal_for([0, 0], [4, 0], [[0.3, 0.0]]), [4, 0])


def test_round_parked_agents_only_the_parked_ones_are_walls():
    """The "parked" form: a neighbour that has stopped without arriving is left to ORCA (in
    a jam it is the crowd, not a wall); one parked at its goal is gone round, also by an
    agent that stands itself."""
    goal, wall = np.array([4.0, 0.0]), np.array([[2.0, 0.0]])
    still, r = np.zeros((1, 2)), np.full(1, R)
    for own in (np.array([0.5, 0.0]), np.zeros(2)):
        assert np.array_equal(detour_goal(np.zeros(2), own, goal, R, wall, still, r, STANDING, M, np.array([False])), goal)
        shown = detour_goal(np.zeros(2), own, goal, R, wall, still, r, STANDING, M, np.array([True]))
        assert np.array_equal(shown, goal_for([0, 0], goal, wall))  # the same path as the standing form's


@pytest.mark.parametrize("seed, form", [(s, f) for s in range(6) for f in ("standing", "parked", "priority")])
def test_the_crowd_version_is_the_one_agent_version_for_each(seed, form):
    """detour_goals (the simulator's) gives each agent, bit for bit, what detour_goal gives
    it from its own K nearest neighbours in range in id order (what an agent process does),
    round the standing ones or round the parked ones."""
    rng = np.random.default_rng(seed)
    n, k, sensing = 40, 10, 5.0
    positions = rng.uniform(-4, 4, (n, 2))
    goals = rng.uniform(-4, 4, (n, 2))
    velocities = np.where(rng.random((n, 1)) < 0.6, 0.0, rng.normal(0, 0.5, (n, 2)))
    radii = rng.uniform(0.2, 0.3, n)
    active = rng.random(n) < 0.8
    parked = prio = None
    if form != "standing":  # those parked have arrived, so compute for the others
        parked = rng.random(n) < (0.4 if form == "parked" else 0.1)
        active &= ~parked
    if form == "priority":
        prio = priorities(seed, np.arange(n))
    out = detour_goals(positions, goals, radii, velocities, active, k, sensing, STANDING, M, parked, prio)
    moved = 0
    for i in range(n):
        others = np.delete(np.arange(n), i)
        seen = np.sort(others[nearest_within(positions[i], positions[others], k, sensing)])
        walls = None if parked is None else parked[seen]
        if prio is not None:
            walls = wall_mask(velocities[seen], parked[seen], STANDING, prio[i], prio[seen])
        alone = detour_goal(positions[i], velocities[i], goals[i], radii[i], positions[seen], velocities[seen], radii[seen],
                            STANDING, M, walls) if active[i] else goals[i]
        assert np.array_equal(out[i], alone), i
        moved += not np.array_equal(out[i], goals[i])
    assert moved > 0  # the case is exercised


def test_an_agent_that_stands_itself_is_not_sent_round():
    nbr = np.array([[2.0, 0.0]])
    shown = detour_goal(np.zeros(2), np.zeros(2), np.array([4.0, 0.0]), R, nbr, np.zeros((1, 2)), np.full(1, R),
                        STANDING, M)
    assert np.array_equal(shown, [4.0, 0.0])


def test_priorities_are_a_pure_function_of_seed_and_id_and_never_tie():
    ids = np.arange(1000)
    a = priorities(7, ids)
    assert a.dtype == np.uint64 and len(np.unique(a)) == 1000
    assert np.array_equal(a, priorities(7, ids)) and np.array_equal(a[[5, 3]], priorities(7, [5, 3]))
    assert not np.array_equal(a, priorities(8, ids))


def test_of_two_agents_stopped_nose_to_nose_the_lower_priority_one_goes_round():
    """By hand: agents 0 and 1 stand 0.7 m apart, each with its goal 3 m beyond the other.
    Round standing neighbours of higher priority, exactly one of them is sent round (the
    one below), along the shortest path round the other's octagon; the one above keeps its goal and
    waits (ORCA keeps it off); the other way round with priorities swapped. Parked
    neighbours are walls whatever their priority."""
    positions = np.array([[-0.35, 0.0], [0.35, 0.0]])
    goals = np.array([[3.35, 0.0], [-3.35, 0.0]])
    still, radii, both = np.zeros((2, 2)), np.full(2, R), np.ones(2, dtype=bool)
    for prio in (np.array([1, 2], dtype=np.uint64), np.array([2, 1], dtype=np.uint64)):
        low, high = int(np.argmin(prio)), int(np.argmax(prio))
        out = detour_goals(positions, goals, radii, still, both, 10, 5.0, STANDING, M, np.zeros(2, dtype=bool), prio)
        assert np.array_equal(out[high], goals[high])
        first, length = shortest_path(positions[low], goals[low], positions[[high]], np.array([KEEP_OUT]))
        assert np.linalg.norm(out[low] - positions[low]) == pytest.approx(length, rel=1e-12)
        assert length > 3.7 and abs(out[low][1]) > 0.1  # off the straight line: round the other
    assert list(wall_mask(still, [False, True], STANDING, np.uint64(5), np.array([1, 2], dtype=np.uint64))) == [False, True]
    moving = np.array([[0.3, 0.0], [0.0, 0.0]])  # a neighbour on the move is ORCA's, not a wall
    assert list(wall_mask(moving, [False, False], STANDING, np.uint64(0), np.array([1, 2], dtype=np.uint64))) == [False, True]


@pytest.mark.parametrize("n", [4, 6, 12])
def test_an_exactly_symmetric_knot_has_one_agent_that_yields_to_nobody(n):
    """n agents stopped on a ring 0.8 m across round the origin (each 0.6 m or more from the
    next, out of each other's keep-out distance), goals antipodal 4 m out: exactly symmetric,
    so the "standing" form would send all alike round their neighbours in the same sense.
    Round standing neighbours of higher priority, of any two that see each other at most
    one is a wall for the other, the highest of the knot goes round nobody and keeps its
    goal, and the lowest has every neighbour standing in its way as a wall."""
    angles = 2 * math.pi * np.arange(n) / n
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    spread = max(0.4, 0.62 / (2 * math.sin(math.pi / n)))  # [m] the ring's radius
    positions, goals = spread * ring, -4.0 * ring
    still, parked = np.zeros((n, 2)), np.zeros(n, dtype=bool)
    for seed in range(5):
        prio = priorities(seed, np.arange(n))
        walls = np.array([wall_mask(still, parked, STANDING, prio[i], prio) for i in range(n)])
        np.fill_diagonal(walls, False)
        assert not np.any(walls & walls.T)  # never both ways
        top, bottom = int(np.argmax(prio)), int(np.argmin(prio))
        assert not walls[top].any() and walls[bottom].sum() == n - 1
        out = detour_goals(positions, goals, np.full(n, R), still, np.ones(n, dtype=bool), n, 5.0, STANDING, M,
                           parked, prio)
        assert np.array_equal(out[top], goals[top])
        assert not np.array_equal(out[bottom], goals[bottom])  # its way runs through the knot


@pytest.mark.parametrize("form", ["parked", "standing", "priority"])
def test_the_lockstep_case_of_test_runtime_cli_takes_detours(form):
    """random 6 at 2.5 diameters, seed 3, with the shipped parameters (detours round parked
    agents) and with the standing form, and circle 8 at 2 diameters, seed 5, round standing
    agents of higher priority: the runs tests/test_runtime_cli.py holds the networked agents
    to eval on must exercise them (the last, round agents that have not parked)."""
    from rlorca.policy import load_policy
    from rlorca.recovery import RecoveryParams
    from rlorca.scenarios import make_scenario
    from rlorca.simulator import Simulator

    scenario = make_scenario("circle", 8, 2.0, 5) if form == "priority" else make_scenario("random", 6, 2.5, 3)
    sim = Simulator(scenario, policy=load_policy(), recovery=RecoveryParams(detour_round=form))
    assert sim.recovery.params.detour  # on by default
    detoured = unparked = 0
    while not sim.finished:
        sim.step()
        shown = sim.policy_goals[~sim.recovery.escaping]
        detoured += bool(np.any(shown != sim.goals[~sim.recovery.escaping]))
        unparked += bool(np.any(shown != sim.goals[~sim.recovery.escaping]) and not sim.metrics.arrived.any())
    assert detoured >= 10
    if form == "priority":
        assert unparked >= 10  # detours before anyone has parked: round standing agents above


def test_a_built_kernel_has_the_compiled_search():
    """A kernel built before rlorca/_detour.h is out of date: an error here, not a silent
    fall back to the numpy search (rebuild it: pip install -e . or python setup.py build_ext)."""
    if detour._kernel is None:
        pytest.skip("the compiled kernel is not built (pip install -e .)")
    assert detour._fast(), "rlorca/_kernel lacks detour_paths / detour_crowd: rebuild it"
    assert hasattr(detour._kernel, "detour_crowd")
    assert hasattr(detour._kernel, "OneDetour"), "rlorca/_kernel lacks OneDetour (rlorca/_one_agent.h): rebuild it"
    assert detour.OneDetour(R, 10, 5.0, M)._one is not None


def _random_case(rng):
    """One agent among up to 10 others, drawn to hit the search's edge cases: walls strung
    along the way (collinear, some a hair off it), on a half-metre lattice (equal path
    lengths, so ties in A*'s queue), two walls on one spot, the goal or the agent inside a
    keep-out, goal on the agent, goals walled in (no path)."""
    m = int(rng.integers(1, 11))
    position, goal = rng.uniform(-3, 3, 2), rng.uniform(-4, 4, 2)
    nbr = rng.uniform(-3, 3, (m, 2))
    kind = rng.integers(6)
    if kind == 0:  # collinear on the way, some a hair or a little off it
        along = np.sort(rng.uniform(0.1, 0.9, m))
        nbr = position + along[:, None] * (goal - position)
        nbr[:, 1] += rng.choice([0.0, 1e-9, -1e-9, 0.3], m)
    elif kind == 1:  # a lattice: ties
        position, goal, nbr = (np.round(a * 2) / 2 for a in (position, goal, nbr))
    elif kind == 2:  # a ring round the goal: no way in
        angles = np.linspace(0, 2 * math.pi, m + 1)[:-1]
        nbr = goal + 0.9 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    elif kind == 3:  # the goal or the agent inside a keep-out, two on one spot
        nbr[0] = goal + rng.uniform(-0.3, 0.3, 2)
        if m > 2:
            nbr[1] = position + rng.uniform(-0.3, 0.3, 2)
            nbr[2] = nbr[m - 1]
    elif kind == 4:  # the goal on the agent
        goal = position.copy()
    velocities = np.where(rng.random((m, 1)) < 0.6, 0.0, rng.normal(0, 0.3, (m, 2)))
    radii = rng.choice([0.2, 0.25, 0.3], m) if rng.random() < 0.5 else np.full(m, R)
    parked = (rng.random(m) < 0.7) if rng.random() < 0.8 else None
    return (position, rng.normal(0, 0.5, 2), goal, float(rng.choice([0.2, R])), nbr, velocities, radii,
            float(rng.uniform(0.02, 0.1)), float(rng.uniform(0.0, 0.06)), parked)


@pytest.mark.skipif(not detour._fast(), reason="the compiled kernel is not built (pip install -e .)")
def test_the_compiled_search_is_the_reference_bit_for_bit():
    """detour_goal (the compiled search, rlorca/_detour.h) against detour_goal_reference (numpy)
    on 3000 random cases with their edge cases (_random_case), round parked and round standing
    agents, random radii, margins and standing speeds: the same bits, detour or not."""
    rng = np.random.default_rng(19)
    moved = walled_in = 0
    for case in range(3000):
        args = _random_case(rng)
        expected = detour_goal_reference(*args)
        assert np.array_equal(detour_goal(*args), expected), case
        moved += not np.array_equal(expected, args[2])
        walled_in += shortest_path(args[0], args[2], args[4], np.full(len(args[4]), 2 * R + 0.06)) is None
    assert moved > 500 and walled_in > 100, (moved, walled_in)


@pytest.mark.skipif(not detour._fast(), reason="the compiled kernel is not built (pip install -e .)")
@pytest.mark.parametrize("seed, form", [(s, f) for s in range(4) for f in ("standing", "parked", "priority")])
def test_the_crowd_version_compiled_is_the_crowd_version_in_numpy(seed, form, monkeypatch):
    """detour_goals with the compiled search (all agents in one call) against the same
    without the kernel (the reference, agent by agent), bit for bit, on crowds dense enough
    that many are walled off, on a lattice now and then (ties)."""
    rng = np.random.default_rng(100 + seed)
    n, k, sensing = 300, 10, 3.0
    positions = rng.uniform(-10, 10, (n, 2))
    if seed % 2:
        positions = np.round(positions)
    goals = positions + rng.uniform(-6, 6, (n, 2))
    velocities = np.where(rng.random((n, 1)) < 0.5, 0.0, rng.normal(0, 0.5, (n, 2)))
    radii = rng.uniform(0.2, 0.3, n)
    parked = None if form == "standing" else rng.random(n) < 0.3
    active = rng.random(n) < 0.9
    if parked is not None:
        active &= ~parked
    prio = priorities(seed, np.arange(n)) if form == "priority" else None
    fast = detour_goals(positions, goals, radii, velocities, active, k, sensing, STANDING, M, parked, prio)
    monkeypatch.setattr(detour, "_kernel", None)
    assert not detour._fast()
    reference = detour_goals(positions, goals, radii, velocities, active, k, sensing, STANDING, M, parked, prio)
    assert np.array_equal(fast, reference)
    assert np.count_nonzero(np.any(fast != goals, axis=1)) > 20


@pytest.mark.skipif(not hasattr(detour._kernel, "OneDetour"), reason="the compiled kernel is not built (pip install -e .)")
def test_one_agents_compiled_detour_is_its_reference_bit_for_bit():
    """rlorca.detour.OneDetour.goal (its K nearest chosen and the search run in one compiled
    call) against OneDetour.goal_reference (nearest_within, then detour_goal_reference), on
    _random_case's edge cases with up to 40 others, random K, sensing ranges, margins and
    radii, rows of 2 or 4 columns, walls as a bool array or as bytes, a neighbour with no
    position (NaN) now and then, and no neighbours at all: the same bits, detour or not."""
    rng = np.random.default_rng(23)
    moved = 0
    for case in range(3000):
        position, _, goal, radius, nbr, velocities, radii, _, margin, parked = _random_case(rng)
        extra = int(rng.integers(0, 30))  # more than K, some out of range
        nbr = np.concatenate([nbr, position + rng.normal(size=(extra, 2)) * rng.uniform(0.5, 5.0)])
        radii = np.concatenate([radii, rng.choice([0.2, 0.25, 0.3], extra)])
        walls = np.concatenate([rng.random(len(radii) - extra) < 0.7 if parked is None else parked,
                                rng.random(extra) < 0.5])
        if case % 50 == 0:
            nbr, radii, walls = nbr[:0], radii[:0], walls[:0]
        elif case % 17 == 0:
            nbr[int(rng.integers(len(nbr)))] = np.nan
        one = detour.OneDetour(radius, int(rng.integers(1, 16)), float(rng.uniform(0.5, 6.0)), margin)
        rows = np.concatenate([nbr, rng.normal(size=nbr.shape)], axis=1) if case % 2 else nbr
        own = np.array([*position, 0.3, 0.5]) if case % 3 else position
        shown_radii = None if case % 4 == 0 else radii
        if shown_radii is None:
            radii = np.full(len(radii), radius)
        shown_walls = walls.astype(np.uint8).tobytes() if case % 5 == 0 else walls
        expected = one.goal_reference(own, goal, rows, radii, walls)
        got = one.goal(own, goal, rows, shown_radii, shown_walls)
        assert np.array_equal(got, expected) and got.shape == (2,), (case, got, expected)
        moved += not np.array_equal(expected, goal)
    assert moved > 500, moved

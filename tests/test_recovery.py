"""Backing off (rlorca.recovery) and the ORCA choices for standing neighbours."""

from __future__ import annotations


import numpy as np
import pytest

from rlorca.dynamics import bicycle
from rlorca.dynamics.bicycle import DT, BicycleParams
from rlorca.decision import DecisionParams, decide, decide_batch
from rlorca.neighbours import neighbour_table
from rlorca.orca import orca_lines
from rlorca.recovery import OneRecovery, Recovery, RecoveryParams, back_off_target

SOLVER_TOL = 1e-9  # [rad, m/s^2] one agent (compiled) against a batch (the reference): both solve the QP exactly
from rlorca.scenarios import Scenario
from rlorca.simulator import Simulator

BIKE = BicycleParams()


# -- the stall watch -------------------------------------------------------------------------


def test_an_agent_that_does_not_move_for_stall_time_backs_off_for_back_off_time():
    params = RecoveryParams(stall_time=2.0, stall_distance=0.2, back_off_time=1.5)
    rec = Recovery(np.zeros((1, 2)), params)
    ticks = np.arange(0, 81) * DT  # 4 s
    flags = np.array([rec.update(t, np.zeros((1, 2)))[0] for t in ticks])
    start = int(round(2.0 / DT))
    assert not flags[:start].any()
    assert flags[start : start + int(round(1.5 / DT))].all()  # backs off from t = 2 s to 3.5 s
    assert not flags[start + int(round(1.5 / DT))]  # then drives on, and the watch restarts
    assert not flags[start + 30 : start + 30 + int(round(2.0 / DT))].any()


def test_moving_agents_and_arrived_agents_never_back_off():
    rec = Recovery(np.zeros((2, 2)), RecoveryParams(stall_time=0.5, stall_distance=0.2))
    for k in range(100):
        t = k * DT
        # agent 0 creeps 0.05 m a tick (a metre a second); agent 1 stands, but has arrived
        flags = rec.update(t, np.array([[0.05 * k, 0.0], [0.0, 0.0]]), np.array([False, True]))
        assert not flags.any()


def test_a_disabled_recovery_never_backs_off():
    rec = Recovery(np.zeros((1, 2)), RecoveryParams(enabled=False))
    assert not any(rec.update(k * DT, np.zeros((1, 2)))[0] for k in range(200))


@pytest.mark.parametrize("goal, steer", [((1.0, 1.0), -1.0), ((1.0, -1.0), 1.0), ((-1.0, 0.5), -1.0)])
def test_back_off_steers_against_the_goal_side(goal, steer):
    # Heading +x: a goal on the left needs the heading to turn left, which reversing does
    # with the wheels turned right.
    target = back_off_target(np.array(0.0), np.array(goal))
    np.testing.assert_array_equal(target, [steer, -1.0])


# -- backing off in the decision -------------------------------------------------------------


def boxed_in():
    """An agent at rest nose to nose with a parked one, its goal beyond it."""
    state = np.array([0.0, 0.0, 0.0, 0.0])
    velocity = np.zeros(2)
    goal = np.array([3.0, 0.5])
    nbr_pos = np.array([[0.6, 0.0]])
    nbr_vel = np.zeros((1, 2))
    return state, velocity, goal, nbr_pos, nbr_vel


def test_a_backing_agent_reverses_and_a_normal_one_does_not(make_policy):
    policy = make_policy(3)
    state, velocity, goal, nbr_pos, nbr_vel = boxed_in()
    normal = decide(state, velocity, goal, nbr_pos, nbr_vel, policy=policy)
    backing = decide(state, velocity, goal, nbr_pos, nbr_vel, backing=True, policy=policy)
    assert normal.action[1] >= -1e-9  # at rest, forward-only: never a negative acceleration
    assert backing.backing and not normal.backing
    assert backing.action[1] == pytest.approx(-BIKE.max_accel)  # full reverse is safe here
    assert backing.action[0] == pytest.approx(-BIKE.max_steer)  # goal on the left: wheels right
    after, _ = bicycle.step(state, backing.action, BIKE)
    assert after[3] == pytest.approx(-BIKE.max_accel * DT)  # it moves backwards


def test_backing_only_applies_to_rl_orca(make_policy):
    state, velocity, goal, nbr_pos, nbr_vel = boxed_in()
    for method in ("rl", "orca"):
        d = decide(state, velocity, goal, nbr_pos, nbr_vel, backing=True, policy=make_policy(0), method=method)
        assert not d.backing
        assert d.action[1] >= -1e-9


def test_backing_batch_equals_one_agent_at_a_time(make_policy):
    policy = make_policy(5)
    rng = np.random.default_rng(11)
    n = 12
    states = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.3, 1, n)])
    velocities = bicycle.heading_velocity(states)
    goals = rng.uniform(-5, 5, (n, 2))
    backing = rng.uniform(size=n) < 0.5
    params = DecisionParams()
    idx, mask = neighbour_table(states[:, :2], params.max_neighbours, params.sensing_range)
    batch = decide_batch(states, velocities, goals, states[idx, :2], velocities[idx], mask, None, backing,
                         policy=policy, params=params)
    for i in range(n):
        others = np.delete(np.arange(n), i)
        one = decide(states[i], velocities[i], goals[i], states[others, :2], velocities[others], False,
                     bool(backing[i]), policy=policy, params=params)
        np.testing.assert_allclose(one.action, batch.actions[i], atol=SOLVER_TOL, err_msg=f"agent {i}")
        assert one.status == batch.status[i] and one.backing == bool(batch.backing[i])


# -- standing neighbours ---------------------------------------------------------------------


def orca_line(px, py, vx, vy, radius, qx, qy, qvx, qvy, q_radius, tau, dt, responsibility=0.5):
    """One half-plane of :func:`orca_lines`: ``(point x, y, direction x, y)``."""
    lines = orca_lines(np.array([px, py]), np.array([vx, vy]), radius, np.array([[qx, qy]]), np.array([[qvx, qvy]]),
                       q_radius, tau, dt, responsibility)
    return tuple(np.r_[lines.points[0], lines.directions[0]])


def test_full_responsibility_moves_the_line_twice_as_far():
    args = (0.0, 0.0, 1.0, 0.0, 0.27, 1.0, 0.1, 0.0, 0.0, 0.27, 2.0, DT)
    half = orca_line(*args)
    full = orca_line(*args, responsibility=1.0)
    assert full[2:] == half[2:]  # same direction
    u_half = np.subtract(half[:2], (1.0, 0.0))
    np.testing.assert_allclose(np.subtract(full[:2], (1.0, 0.0)), 2 * u_half, atol=1e-15)


def test_a_standing_neighbour_gets_the_standing_horizon_and_full_responsibility(make_policy):
    params = DecisionParams(standing_time_horizon=0.5, time_horizon=2.0)
    r = BIKE.radius + params.safety_margin
    state, velocity = np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0])
    nbr = np.array([[1.2, 0.2]])
    for nbr_vel, tau, share in ((np.zeros((1, 2)), 0.5, 1.0), (np.array([[0.3, 0.0]]), 2.0, 0.5)):
        d = decide(state, velocity, np.array([5.0, 0.0]), nbr, nbr_vel, policy=make_policy(0), params=params)
        expect = orca_line(0.0, 0.0, 1.0, 0.0, r, 1.2, 0.2, *nbr_vel[0], r, tau, DT, share)
        np.testing.assert_allclose(np.r_[d.lines.points[0], d.lines.directions[0]], expect, atol=1e-12)


# -- in the simulator ------------------------------------------------------------------------


def test_a_boxed_in_agent_backs_off_in_the_simulator(goal_seeker):
    # Agent 0 faces agent 1, parked 0.55 m ahead on its own goal, and wants to go past it.
    # Without recovery it never moves backwards; with it, it stalls, reverses, and touches
    # nobody either way.
    starts = np.array([[0.0, 0.0, 0.0, 0.0], [0.55, 0.0, 0.0, 0.0]])
    goals = np.array([[2.5, 0.3], [0.55, 0.0]])
    scenario = Scenario("boxed", starts, goals, 10.0, 1.0, 0)
    for enabled in (False, True):
        sim = Simulator(scenario, policy=goal_seeker, recovery=RecoveryParams(enabled=enabled))
        backed, slowest = False, 0.0
        while not sim.finished:
            record = sim.step()
            backed |= bool(record.backing[0])
            slowest = min(slowest, float(record.states[0, 3]))
        assert sim.summary()["collisions"] == 0
        assert backed == enabled
        assert (slowest < -0.1) == enabled  # reversed at more than 0.1 m/s only when backing off


def test_agents_differ_in_patience_so_a_symmetric_jam_does_not_back_off_at_once():
    params = RecoveryParams(stall_time=2.0, patience_spread=0.5)
    rec = Recovery(np.zeros((3, 2)), params)
    first = {}
    for k in range(200):
        flags = rec.update(k * DT, np.zeros((3, 2)))
        for i in np.flatnonzero(flags):
            first.setdefault(int(i), round(k * DT, 2))
    # agent i waits 2 s * (1 + 0.5 * frac(i * golden ratio)): 2.0 s, 2.62 s, 2.24 s
    assert first == {0: 2.0, 1: 2.65, 2: 2.25}


def test_an_agent_watching_itself_behaves_as_its_row_of_everyone():
    """An agent process keeps Recovery for itself alone, with its id; it must back off at
    exactly the ticks the simulator's watch of all agents backs it off."""
    rng = np.random.default_rng(3)
    n, params = 5, RecoveryParams(stall_time=0.3, back_off_time=0.2)
    everyone = Recovery(np.zeros((n, 2)), params)
    alone = [Recovery(np.zeros((1, 2)), params, ids=np.array([i])) for i in range(n)]
    scalar = [OneRecovery(0.0, 0.0, params, agent_id=i) for i in range(n)]
    positions = np.zeros((n, 2))
    backed = 0
    for k in range(200):
        positions += rng.normal(0, 0.02, (n, 2)) * (k % 40 < 20)
        arrived = np.zeros(n, dtype=bool)
        together = everyone.update(k * 0.05, positions, arrived)
        for i in range(n):
            assert alone[i].update(k * 0.05, positions[i : i + 1], arrived[i : i + 1])[0] == together[i]
            assert scalar[i].update_one(k * 0.05, *positions[i], bool(arrived[i])) == together[i]
            _assert_the_row(scalar[i], everyone, i)
        backed += int(together.sum())
    assert backed > 0  # the walk stalls often enough for agents to back off


def _assert_the_row(one: OneRecovery, everyone: Recovery, i: int) -> None:
    """Every part of the watch of one agent, in floats, is row ``i`` of the watch of all, to the bit."""
    for name in ("anchor", "anchor_time", "until", "patience", "closest", "closest_time", "escaping",
                 "escape_until", "waypoint", "last_position", "travelled"):
        assert np.array_equal(getattr(one, name), getattr(everyone, name)[i]), name


# -- the orbit watch -------------------------------------------------------------------------


def test_the_turning_circle_test():
    r = BIKE.min_turn_radius
    from rlorca.recovery import inside_turning_circle

    assert inside_turning_circle(0.0, 0.0, 0.0, 0.0, 0.9 * r, r)  # beside, within a radius: inside left
    assert inside_turning_circle(0.0, 0.0, 0.0, 0.2, -r, r)  # inside the right circle
    assert not inside_turning_circle(0.0, 0.0, 0.0, 1.0, 0.0, r)  # straight ahead: reachable
    assert not inside_turning_circle(0.0, 0.0, 0.0, 0.0, 2.1 * r, r)  # beyond both circles
    # The same place seen from a turned frame.
    assert inside_turning_circle(1.0, 2.0, np.pi / 2, 1.0 - 0.9 * r, 2.0, r)


def _steer_at_goal_at_full_speed():
    """A hand-wired policy that steers at the side its goal is on and always speeds up: what
    orbits a goal inside the turning circle."""
    from rlorca.policy import Policy, layer_shapes

    layers = [np.zeros(shape) for shape in layer_shapes()]
    layers[0][1, 0] = 20.0  # local goal_y -> first hidden unit
    layers[2][0, 0] = 3.0
    layers[4][0, 0] = 3.0  # -> steering, saturated towards the goal's side
    layers[5][1] = 3.0  # -> acceleration: always forward
    return Policy(tuple(layers), np.array([1.5, 1.5, 1.0, 1.0, 5.0, 5.0, 1.0, 1.0]), 1.5)


def test_a_lone_agent_reaches_a_goal_inside_its_turning_circle():
    # Driving at top speed with the goal 0.5 m to its left, inside the left turning circle:
    # steering at it circles it for ever; the orbit watch gets it out.
    scenario = Scenario("one", np.array([[0.0, 0.0, 0.0, 1.0]]), np.array([[0.0, 0.5]]), 20.0, 1.0, 0)
    arrived = {}
    for escape in (False, True):
        sim = Simulator(scenario, policy=_steer_at_goal_at_full_speed(),
                        recovery=RecoveryParams(escape=escape))
        escaped = False
        while not sim.finished:
            sim.step()
            escaped |= bool(sim.recovery.escaping[0])
        arrived[escape] = (sim.metrics.arrival_times[0], escaped)
    assert arrived[False] == (None, False)  # the orbit, for the whole 20 s
    time_with, escaped = arrived[True]
    assert escaped and time_with is not None and time_with < 10.0


def test_an_agent_held_up_near_its_goal_is_not_sent_away():
    # Within orbit_range of its goal, not coming closer, but not driving either (held up by
    # its neighbours): no escape, however long.
    params = RecoveryParams(enabled=False)
    rec = Recovery(np.array([[0.0, 0.0]]), params)
    goal = np.array([[0.0, 0.4]])  # inside the left circle
    for k in range(400):
        rec.update(k * DT, np.array([[0.001 * (k % 2), 0.0]]), None, goal, np.zeros(1), BIKE.min_turn_radius)
        assert not rec.escaping[0]


def test_the_orbit_watch_of_one_agent_matches_its_row_of_everyone():
    """Random walks near goals: update_one and update agree on every escape, waypoint and
    back-off, to the last bit."""
    rng = np.random.default_rng(5)
    n, params = 6, RecoveryParams(stall_time=0.5, orbit_time=0.4, orbit_travel=0.3)
    positions = rng.uniform(-0.3, 0.3, (n, 2))
    goals = rng.uniform(-0.5, 0.5, (n, 2))
    everyone = Recovery(positions, params)
    scalar = [OneRecovery(*positions[i].tolist(), params, agent_id=i) for i in range(n)]
    headings = rng.uniform(-np.pi, np.pi, n)
    escapes = 0
    for k in range(400):
        # circle near the goals most of the time, with a dash away now and then
        headings += 0.15
        step = 0.05 * np.stack([np.cos(headings), np.sin(headings)], axis=1)
        positions = positions + step * (1.0 + 4.0 * (k % 97 < 5))
        arrived = np.zeros(n, dtype=bool)
        together = everyone.update(k * DT, positions, arrived, goals, headings, BIKE.min_turn_radius)
        seen = everyone.policy_goals(goals)
        for i in range(n):
            one = scalar[i].update_one(k * DT, *positions[i], False, goals[i], headings[i], BIKE.min_turn_radius)
            assert one == together[i]
            assert scalar[i].escaping == everyone.escaping[i]
            _assert_the_row(scalar[i], everyone, i)
            np.testing.assert_array_equal(scalar[i].policy_goal(goals[i]), seen[i])
        escapes += int(everyone.escaping.sum())
    assert escapes > 0


def test_bad_orbit_parameters_are_rejected():
    with pytest.raises(ValueError, match="orbit_time"):
        RecoveryParams(orbit_time=0.0)
    with pytest.raises(ValueError, match="escape_end"):
        RecoveryParams(escape_end=3.0, escape_distance=2.5)


# -- knots -----------------------------------------------------------------------------------


def test_the_knot_test_sees_only_a_neighbour_still_driving_just_in_front():
    from rlorca.recovery import knotted_by

    reach = RecoveryParams().knot_range
    # heading +x at the origin: one neighbour 0.56 m ahead, not arrived
    assert knotted_by(0.0, 0.0, 0.0, [[0.56, 0.0, 0.0, 0.0]], [False], reach)
    assert knotted_by(0.0, 0.0, 0.0, [[0.4, 0.5, 0.0, 0.0]], [False], reach)  # ahead and to the side
    assert not knotted_by(0.0, 0.0, 0.0, [[0.56, 0.0, 0.0, 0.0]], [True], reach)  # parked: the detour's
    assert not knotted_by(0.0, 0.0, 0.0, [[-0.56, 0.0, 0.0, 0.0]], [False], reach)  # behind
    assert not knotted_by(0.0, 0.0, 0.0, [[0.0, 0.56, 0.0, 0.0]], [False], reach)  # abreast
    assert not knotted_by(0.0, 0.0, 0.0, [[reach, 0.0, 0.0, 0.0]], [False], reach)  # not closer than reach
    assert not knotted_by(0.0, 0.0, 0.0, [], [], reach)
    # heading +y: the same neighbour (a little behind) is abreast, one at +y ahead
    assert not knotted_by(0.0, 0.0, np.pi / 2, [[0.56, -0.01, 0.0, 0.0]], [False], reach)
    assert knotted_by(0.0, 0.0, np.pi / 2, [[0.3, 0.56, 0.0, 0.0], [0.56, 0.0, 0.0, 0.0]], [False, False], reach)


def test_an_agent_stalled_nose_to_nose_with_one_still_driving_is_knotted_until_knot_time_after_its_back_off():
    # Agent 0 heads +x at the origin, agent 1 stands 0.56 m ahead (not arrived), agent 2
    # stands 3 m away with nobody near it: only 0 is knotted when the watch fires.
    params = RecoveryParams(stall_time=1.0, patience_spread=0.0, back_off_time=1.0, knot_time=2.0, knot_detour=True)
    positions = np.array([[0.0, 0.0], [0.56, 0.0], [3.0, 3.0]])
    headings = np.array([0.0, np.pi / 2, 0.0])  # agent 1 faces +y: nobody in front of it
    goals = positions + 5.0
    rec = Recovery(positions, params)
    knotted = []
    for k in range(int(round(5.0 / DT))):
        if k == int(round(1.5 / DT)):  # agent 1 drives off: when 0 stalls again (at 3 s), nobody knots it
            positions = positions + np.array([[0.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
        rec.update(k * DT, positions, np.zeros(3, dtype=bool), goals, headings, sensing=(10, 5.0))
        knotted.append(rec.knotted.copy())
    knotted = np.array(knotted)
    assert not knotted[:, 1:].any()
    first = int(np.argmax(knotted[:, 0]))
    assert first == int(round(1.0 / DT))  # the stall watch fires at 1 s
    assert knotted[first : first + int(round(3.0 / DT)), 0].all()  # back-off 1 s, then 2 s more
    assert not knotted[first + int(round(3.0 / DT)), 0]
    # an arrived agent is never knotted
    rec = Recovery(positions, params)
    for k in range(30):
        rec.update(k * DT, positions, np.array([True, False, False]), goals, headings, sensing=(10, 5.0))
        assert not rec.knotted[0]


def test_the_knot_watch_of_one_agent_matches_its_row_of_everyone():
    """An agent process watches itself from its view (update_one with the neighbours it
    sees); it must be knotted exactly when the simulator's watch of all agents knots it."""
    rng = np.random.default_rng(5)
    n, params = 8, RecoveryParams(stall_time=0.3, back_off_time=0.2, knot_time=0.5, knot_range=1.2, knot_detour=True)
    k_nearest, sensing_range = 3, 2.0
    positions = rng.uniform(0.0, 2.5, (n, 2))
    everyone = Recovery(positions, params)
    alone = [OneRecovery(*positions[i].tolist(), params, agent_id=i) for i in range(n)]
    knots = 0
    for k in range(300):
        positions = positions + rng.normal(0, 0.02, (n, 2)) * (k % 40 < 10)
        headings = rng.uniform(-np.pi, np.pi, n)
        arrived = rng.random(n) < 0.2
        goals = positions + 3.0
        everyone.update(k * 0.05, positions, arrived, goals, headings, sensing=(k_nearest, sensing_range))
        for i in range(n):
            def seen(i=i):
                others = [j for j in range(n) if j != i]
                d = [float(np.sum((positions[j] - positions[i]) ** 2)) for j in others]
                near = sorted(sorted(range(len(others)), key=lambda m: (d[m], m))[:k_nearest])
                near = [m for m in near if d[m] < sensing_range ** 2]
                return ([positions[others[m]].tolist() for m in near], [bool(arrived[others[m]]) for m in near],
                        [others[m] for m in near])
            alone[i].update_one(k * 0.05, *positions[i].tolist(), bool(arrived[i]), tuple(goals[i]),
                                float(headings[i]), seen=seen)
            assert alone[i].knotted == bool(everyone.knotted[i]), (k, i)
            if everyone.knotted[i]:  # and its knot: the same neighbours still driving
                assert alone[i].knot_members == everyone.knot_members[i], (k, i)
        knots += int(everyone.knotted.sum())
    assert knots > 0


def test_knotted_agents_head_on_go_round_each_other_in_the_simulator(goal_seeker):
    # Two agents nose to nose 0.6 m apart at rest, each with its goal beyond the other:
    # both stall, back off, are knotted, and their policy is shown a way round the other
    # (each the other's knot: it has not arrived).
    starts = np.array([[0.0, 0.0, 0.0, 0.0], [0.6, 0.0, np.pi, 0.0]])
    goals = np.array([[4.0, 0.0], [-3.4, 0.0]])
    scenario = Scenario("head-on", starts, goals, 8.0, 1.0, 0)
    moved = {True: 0, False: 0}
    for knot in (False, True):
        sim = Simulator(scenario, policy=goal_seeker, recovery=RecoveryParams(knot_detour=knot))
        while not sim.finished:
            sim.step()
            moved[knot] += int(np.any(np.abs(sim.policy_goals - sim.goals) > 1e-9))
            assert knot or not sim.recovery.knotted.any()
        assert sim.summary()["collisions"] == 0
    assert moved[False] == 0 and moved[True] > 0

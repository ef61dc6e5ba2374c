"""Who an agent is told about: everyone its decision can pick, before or after any
roll-forward an agent may make, and about K agents however large the swarm."""

from __future__ import annotations

import numpy as np

from rlorca.neighbours import nearest_within
from swarm.runtime.neighbourhood import Neighbourhoods


def _crowd(rng, n, side):
    positions = rng.uniform(0, side, (n, 2))
    velocities = rng.normal(0, 0.6, (n, 2))
    return positions, np.concatenate([positions, velocities], axis=1)


def test_in_lockstep_an_agent_is_told_of_its_k_nearest_within_range_and_no_one_else():
    """4 agents on a line, 1 m apart, K = 2, range 2.5 m: agent 0 hears of 1 and 2 (3 m is
    out of range), agent 1 of 0 and 2 (both 1 m: a tie, both kept) but not 3 (2 m)."""
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    public = np.concatenate([positions, np.zeros((4, 2))], axis=1)
    told = Neighbourhoods(2.5, 2).told(positions, public)
    assert [t.tolist() for t in told] == [[1, 2], [0, 2], [1, 3], [1, 2]]


def test_ties_at_the_kth_distance_are_all_told():
    """Four agents 1 m from agent 0 and K = 2: the decision picks the two lowest ids; the
    world sends all four (it does not know the order the agent breaks ties in)."""
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    public = np.concatenate([positions, np.zeros((5, 2))], axis=1)
    assert Neighbourhoods(5.0, 2).told(positions, public)[0].tolist() == [1, 2, 3, 4]


def _own_position(rng, position, speed, h, top, accel):
    """Where a roll-forward of ``h`` [s] may take an agent at ``speed`` now: anywhere up to
    its bound ``min(top h, speed h + accel h^2 / 2)`` away, often on the bound itself."""
    bound = min(top * h, abs(speed) * h + 0.5 * accel * h * h)
    angle = rng.uniform(0, 2 * np.pi)
    return position + np.array([np.cos(angle), np.sin(angle)]) * bound * (1.0 if rng.uniform() < 0.5 else rng.uniform())


def _brute_force_rolls(rng, positions, public, told, i, k, sensing, h, own_speed, top, accel):
    """The K nearest within range of agent i rolled forward by ``h``, from the view and from
    everyone, for a few places its own roll-forward may end."""
    for _ in range(3):
        own = _own_position(rng, positions[i], own_speed, h, top, accel)
        rolled = positions + public[:, 2:] * h
        others = np.delete(np.arange(len(positions)), i)
        everyone = others[nearest_within(own, rolled[others], k, sensing)]
        view = told[i]
        yield view[nearest_within(own, rolled[view], k, sensing)].tolist(), everyone.tolist()


def test_the_decision_picks_the_same_neighbours_from_the_view_as_from_everyone():
    """Random crowds, ranges, K and horizons: for each agent, rolled forward as an agent
    does (itself anywhere within max_speed x h, every neighbour along its velocity for h,
    h up to the horizon), the K nearest within range of the view's agents are those of the
    whole swarm, in the same order."""
    rng = np.random.default_rng(19)
    for trial in range(60):
        n = int(rng.integers(2, 120))
        positions, public = _crowd(rng, n, rng.uniform(2, 40))
        sensing, k = rng.uniform(1, 8), int(rng.integers(1, 12))
        horizon, top = (0.0, 0.0) if trial % 4 == 0 else (rng.uniform(0, 0.6), rng.uniform(0.2, 2.0))
        speeds = np.hypot(public[:, 2], public[:, 3])
        public[:, 2:] *= np.minimum(1.0, top / np.maximum(speeds, 1e-12))[:, None]  # |v| <= top
        told = Neighbourhoods(sensing, k, horizon, top).told(positions, public)
        for i in range(n):
            for _ in range(3):
                h = rng.uniform(0, horizon) if horizon else 0.0
                own = positions[i] + rng.uniform(-1, 1, 2) / np.sqrt(2) * top * h
                rolled = positions + public[:, 2:] * h
                others = np.delete(np.arange(n), i)
                everyone = others[nearest_within(own, rolled[others], k, sensing)]
                view = told[i]
                assert i not in view and np.all(np.diff(view) > 0)
                from_view = view[nearest_within(own, rolled[view], k, sensing)]
                assert from_view.tolist() == everyone.tolist(), (trial, i)


def test_each_agent_is_told_of_whoever_its_own_roll_forward_could_bring_among_its_k_nearest():
    """Per-agent horizons (the view's reach): rolled forward by anything up to its own
    horizon, each agent's decision picks the same neighbours from its view as from everyone;
    and a shorter horizon never tells an agent of more."""
    rng = np.random.default_rng(23)
    for trial in range(40):
        n = int(rng.integers(2, 120))
        positions, public = _crowd(rng, n, rng.uniform(2, 40))
        sensing, k, horizon, top = rng.uniform(1, 8), int(rng.integers(1, 12)), rng.uniform(0.1, 0.6), rng.uniform(0.2, 2)
        speeds = np.hypot(public[:, 2], public[:, 3])
        public[:, 2:] *= np.minimum(1.0, top / np.maximum(speeds, 1e-12))[:, None]
        hood = Neighbourhoods(sensing, k, horizon, top)
        horizons = rng.uniform(0, horizon, n)
        told, widest = hood.told(positions, public, horizons), hood.told(positions, public)
        for i in range(n):
            assert set(told[i].tolist()) <= set(widest[i].tolist())
            for _ in range(3):
                h = rng.uniform(0, horizons[i])
                own = positions[i] + rng.uniform(-1, 1, 2) / np.sqrt(2) * top * h
                rolled = positions + public[:, 2:] * h
                others = np.delete(np.arange(n), i)
                everyone = others[nearest_within(own, rolled[others], k, sensing)]
                view = told[i]
                assert view[nearest_within(own, rolled[view], k, sensing)].tolist() == everyone.tolist(), (trial, i)


def test_an_agent_told_its_own_speed_is_told_of_whoever_its_roll_forward_could_bring_in():
    """The agents' own speeds now and the robots' top acceleration bound how far each
    agent's roll-forward can take it: rolled forward by anything up to its horizon, from its
    speed, at most ``accel`` faster or slower (in many directions, on the bound and inside
    it), each agent's decision picks the same neighbours from its view as from everyone;
    the view holds no one the view without the speeds lacks, and slow agents are told of
    fewer."""
    rng = np.random.default_rng(29)
    smaller = 0
    for trial in range(60):
        n = int(rng.integers(2, 120))
        positions, public = _crowd(rng, n, rng.uniform(2, 40))
        sensing, k = rng.uniform(1, 8), int(rng.integers(1, 12))
        horizon, top, accel = rng.uniform(0.1, 0.6), rng.uniform(0.2, 2), rng.uniform(0.5, 8)
        speeds = np.hypot(public[:, 2], public[:, 3])
        public[:, 2:] *= np.minimum(1.0, top / np.maximum(speeds, 1e-12))[:, None]
        own_speeds = rng.uniform(-top, top, n) * (rng.uniform(size=n) < 0.8)
        hood = Neighbourhoods(sensing, k, horizon, top, accel)
        horizons = rng.uniform(0, horizon, n) if trial % 2 else None
        told = hood.told(positions, public, horizons, own_speeds)
        anyone = hood.told(positions, public, horizons)
        for i in range(n):
            assert set(told[i].tolist()) <= set(anyone[i].tolist())
            smaller += len(told[i]) < len(anyone[i])
            most = horizon if horizons is None else horizons[i]
            for h in (most, rng.uniform(0, most)):
                for from_view, everyone in _brute_force_rolls(rng, positions, public, told, i, k, sensing, h,
                                                              own_speeds[i], top, accel):
                    assert from_view == everyone, (trial, i)
    assert smaller > 100  # the speeds do tell fewer


def test_a_view_holds_about_k_agents_however_large_the_swarm():
    """At one agent per 4 m^2, a 5 m range and K = 10, agents at rest: the views of a swarm
    of 2000 hold no more agents than those of a swarm of 200 (the block of cells held ~50)."""
    rng = np.random.default_rng(1)
    sizes = {}
    for n in (200, 2000):
        positions, public = _crowd(rng, n, np.sqrt(4.0 * n))
        public[:, 2:] = 0.0
        told = Neighbourhoods(5.0, 10, 0.5, 1.0).told(positions, public)
        sizes[n] = np.mean([len(t) for t in told])
    assert 10 <= sizes[2000] <= 1.1 * sizes[200] and sizes[2000] < 30


def test_quick_answers_get_views_of_little_more_than_the_k_nearest():
    """Moving agents at one per 4 m^2: a horizon of 2 ticks (0.1 s) tells each agent of far
    fewer than the 0.5 s of the slowest answers, and of at least K."""
    rng = np.random.default_rng(3)
    positions, public = _crowd(rng, 400, 40.0)
    speeds = np.hypot(public[:, 2], public[:, 3])
    public[:, 2:] *= (0.9 / np.maximum(speeds, 1e-12))[:, None]  # everyone at 0.9 m/s
    hood = Neighbourhoods(5.0, 10, 0.5, 1.0)
    widest = np.mean([len(t) for t in hood.told(positions, public)])
    quick = np.mean([len(t) for t in hood.told(positions, public, np.full(400, 0.1))])
    assert 10 <= quick < 0.7 * widest, (quick, widest)


def test_views_pack_ids_and_rows_little_endian():
    positions = np.array([[0.5, 0.5], [1.0, 1.0], [12.0, 0.0]])
    public = np.arange(12.0).reshape(3, 4)
    public[:, :2] = positions
    views = Neighbourhoods(5.0, 10).views(positions, public, arrived=np.array([False, True, True]))
    assert np.frombuffer(views[0][0], dtype="<i4").tolist() == [1]
    assert np.array_equal(np.frombuffer(views[0][1], dtype="<f8").reshape(-1, 4), public[1:2])
    assert views[0][2] == b"\x01" and views[1][2] == b"\x00"  # agent 1 has arrived, agent 0 not
    assert views[2] == (b"", b"", b"")
    assert Neighbourhoods(5.0, 10).views(positions, public)[0][2] == b"\x00"  # no flags given: none arrived


def test_cells_hold_the_range_and_the_reach_of_a_roll_forward():
    hood = Neighbourhoods(2.0, 10, 0.5, 1.0)  # 2 m + 2 x 1 m/s x 0.5 s = 3 m
    assert hood.cells(np.array([[-0.1, 0.1], [5.9, -3.1]])).tolist() == [[-1, 0], [1, -2]]


def _told_one_cell_at_a_time(hood, positions, public, horizons=None, speeds=None):
    """The definition of swarm.runtime.neighbourhood, written out one occupied cell at a
    time (what the world ran before it chose for all agents at once), each agent for its
    own horizon and its own speed: a neighbour's way over the horizon sampled finely (the
    segment's nearest point found by a fine search, then to rounding by a projection)."""
    horizons = np.full(len(positions), hood.horizon) if horizons is None else horizons
    if speeds is None:
        own = hood.max_speed * horizons
    else:
        own = np.minimum(hood.max_speed * horizons, np.abs(speeds) * horizons + 0.5 * hood.max_accel * horizons**2)
    by_cell: dict = {}
    for i, cell in enumerate(map(tuple, hood.cells(positions).tolist())):
        by_cell.setdefault(cell, []).append(i)
    out = [None] * len(positions)
    for (cx, cy), members in by_cell.items():
        mine = np.array(members)
        block = np.array(sorted(j for dx in (-1, 0, 1) for dy in (-1, 0, 1) for j in by_cell.get((cx + dx, cy + dy), ())))
        start = positions[block][None, :, :] - positions[mine][:, None, :]  # (M, B, 2)
        way = public[block, 2:][None, :, :] * horizons[mine][:, None, None]
        end = start + way
        # nearest point of each way, by the projection written out in scalars
        run = np.einsum("mbi,mbi->mb", way, way)
        t = np.where(run > 0, np.clip(-np.einsum("mbi,mbi->mb", start, way) / np.where(run > 0, run, 1.0), 0, 1), 0.0)
        closest = np.linalg.norm(start + t[..., None] * way, axis=-1)
        samples = np.linspace(0, 1, 101)
        sampled = np.linalg.norm(start[..., None, :] + samples[:, None] * way[..., None, :], axis=-1).min(axis=-1)
        assert np.all(closest <= sampled + 1e-9)  # the projection is the way's nearest point
        farthest_end = np.maximum(np.linalg.norm(start, axis=-1), np.linalg.norm(end, axis=-1))
        valid = block[None, :] != mine[:, None]
        margin = own[mine][:, None]
        nearest = np.where(valid, closest - margin, np.inf)
        farthest = np.where(valid, farthest_end + margin, np.inf)
        bound = (np.partition(farthest, hood.k - 1, axis=1)[:, hood.k - 1:hood.k] if len(block) > hood.k
                 else np.full((len(mine), 1), np.inf))
        keep = (nearest < hood.sensing_range + 1e-6) & (nearest <= bound + 1e-6)
        for row, i in enumerate(members):
            out[i] = block[keep[row]]
    return out


def test_choosing_for_all_agents_at_once_equals_the_definition_one_cell_at_a_time():
    """Random crowds (sparse to packed, anywhere on the plane, agents sharing a position),
    ranges, K, horizons and speeds: the same ids, in the same order, for every agent; and
    views() packs exactly those."""
    rng = np.random.default_rng(7)
    for trial in range(80):
        n = int(rng.integers(1, 300))
        positions, public = _crowd(rng, n, rng.uniform(0.5, 60))
        positions += rng.uniform(-1e3, 1e3, 2)
        if trial % 5 == 0:
            positions[: n // 2] = positions[0]
        public[:, :2] = positions
        horizon, top = (0.0, 0.0) if trial % 3 == 0 else (rng.uniform(0, 0.6), rng.uniform(0.2, 2.0))
        hood = Neighbourhoods(rng.uniform(0.5, 8), int(rng.integers(1, 14)), horizon, top)
        horizons = None if trial % 2 else rng.uniform(0, horizon, n) * (rng.uniform(size=n) < 0.7)
        speeds = None if trial % 4 < 2 else rng.uniform(-top, top, n)
        if speeds is not None:
            hood = Neighbourhoods(hood.sensing_range, hood.k, horizon, top, rng.uniform(0.5, 8))
        told = hood.told(positions, public, horizons, speeds)
        expected = _told_one_cell_at_a_time(hood, positions, public, horizons, speeds)
        assert [t.tolist() for t in told] == [e.tolist() for e in expected], trial
        arrived = rng.uniform(size=n) < 0.3
        views = hood.views(positions, public, horizons, speeds, arrived=arrived)
        for (ids, rows, flags), e in zip(views, expected):
            assert np.frombuffer(ids, "<i4").tolist() == e.tolist()
            assert np.array_equal(np.frombuffer(rows, "<f8").reshape(-1, 4), public[e])
            assert np.frombuffer(flags, np.bool_).tolist() == arrived[e].tolist()


def test_the_prefilter_by_distance_changes_no_view():
    """The candidates dropped by their distance now (Neighbourhoods._choose's prefilter) are
    never told, and leaving them out of the K-th bound changes no view: the same ids in the
    same places with the prefilter as without, on random crowds (sparse and dense, on a
    lattice now and then for ties, standing or fast, some agents on one spot, candidates at
    the prefilter's own edge), random K, ranges, horizons, own speeds and accelerations."""
    rng = np.random.default_rng(31)
    for trial in range(300):
        n = int(rng.integers(1, 160))
        positions, public = _crowd(rng, n, rng.uniform(2, 60))
        if trial % 5 == 0:
            positions = np.round(positions)
            public[:, :2] = positions
        if trial % 7 == 0:
            public[:, 2:] = 0.0
        if trial % 3 == 0 and n > 3:  # two on one spot, one at the prefilter's edge of another
            positions[1], public[1, :2] = positions[0], positions[0]
        sensing, k = float(rng.uniform(0.5, 8)), int(rng.integers(1, 12))
        horizon, top = (0.0, 0.0) if trial % 4 == 0 else (float(rng.uniform(0, 0.6)), float(rng.uniform(0.2, 2.0)))
        hood = Neighbourhoods(sensing, k, horizon, top, float(rng.choice([np.inf, rng.uniform(0.5, 8)])))
        horizons = None if trial % 2 else rng.uniform(0, horizon, n) * (rng.uniform(size=n) < 0.8)
        speeds = None if trial % 3 == 1 else rng.uniform(-top, top, n)
        if trial % 3 == 0 and n > 3:
            h = hood.horizon if horizons is None else horizons[2]
            fastest = float(np.sqrt(np.max(np.sum(public[:, 2:] ** 2, axis=1))))
            edge = sensing + hood.own_reach(np.array([h]), None if speeds is None else speeds[2:3])[0] + fastest * h
            positions[3] = public[3, :2] = positions[2] + [edge + rng.choice([-2e-3, 0.0, 2e-3]), 0.0]
        fast = hood._choose(positions, public, horizons, speeds)
        slow = hood._choose(positions, public, horizons, speeds, prefilter=False)
        assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1]), trial

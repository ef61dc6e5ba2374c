"""rlorca/_kernel.c, the compiled decision, against the numpy reference decide_batch.

Random crowds with every field of DecisionParams, RecoveryParams and the robot model's
parameters perturbed, run for a few ticks so that agents stall and back off, arrive and
stand, and QPs run out of room; at every tick both decide on the same snapshot. For every
robot model, and for mixed fleets (the three models, each agent its own radius).
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import pytest

import rlorca.decision as decision
from rlorca import Simulator, load_policy
from rlorca.decision import DecisionParams, Method, decide, decide_batch, decide_crowd
from rlorca.dynamics import MODELS
from rlorca.dynamics.bicycle import BicycleParams
from rlorca.dynamics.fleet import Fleet
from rlorca.neighbours import neighbour_table
from rlorca.obstacles import ObstacleMap, Polygon
from rlorca.recovery import RecoveryParams
from rlorca.safety import Status
from rlorca.scenarios import Scenario

if decision.KERNEL_PROBLEM is not None and decision._kernel is None:
    pytest.skip("the compiled kernel is not built (pip install -e .)", allow_module_level=True)

CROWDS = {**{name: 15 for name in MODELS}, "bicycle": 25, "double-integrator": 22, "mix": 10}  # per robot model, and mixed fleets
TICKS = 6  # decisions compared per crowd, on consecutive snapshots
COVERED = {Method.RL_ORCA: {Status.FREE, Status.SOLVED, Status.RELAXED, Status.ARRIVED},
           Method.ORCA: {Status.FREE, Status.SOLVED, Status.RELAXED, Status.ARRIVED},
           Method.RL: {Status.UNFILTERED, Status.ARRIVED}}
"""What every robot model's crowds must have decided, method by method (the runtime's BRAKED
is not a decision; FALLBACK needs an empty box, tests/test_safety.py)."""


def test_the_built_kernel_matches_this_source():
    """A kernel that is built but out of date is an error, not a silent fallback."""
    assert decision.KERNEL_PROBLEM is None, decision.KERNEL_PROBLEM


def _perturbed(cls, rng, overrides=None):
    """``cls`` with every field moved from its default (bools flipped now and then, a
    choice among words drawn from its Literal's)."""
    values = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        default = f.default
        if isinstance(default, str):
            values[f.name] = str(rng.choice(typing.get_args(hints[f.name])))
        elif isinstance(default, bool):
            values[f.name] = bool(rng.uniform() < 0.85) if default else bool(rng.uniform() < 0.15)
        elif isinstance(default, int):
            values[f.name] = int(rng.integers(1, 2 * default + 1))
        else:
            values[f.name] = float(default * rng.uniform(0.5, 1.5))
    values.update(overrides or {})
    return cls(**values)


def _robot(name: str, rng):
    """A robot model ``name`` with perturbed parameters."""
    overrides = {"max_steer": float(rng.uniform(0.3, 0.7))} if name == "bicycle" else {}
    return _perturbed(MODELS[name], rng, overrides)


def _fleet(name: str, n: int, rng):
    """Every agent a perturbed ``name`` (one model, one radius), or for ``mix`` each a model
    of its own with its own radius in [0.15, 0.45] m."""
    if name != "mix":
        return _robot(name, rng)
    kinds = list(MODELS)
    models = [dataclasses.replace(_robot(kinds[int(rng.integers(len(kinds)))], rng),
                                  radius=float(rng.uniform(0.15, 0.45))) for _ in range(n)]
    return Fleet(models)


def random_run(seed: int, policy, model: str = "bicycle"):
    """A crowd of 2..30 agents in a square, with perturbed parameters throughout."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 31))
    side = float(np.sqrt(n) * rng.uniform(0.6, 2.0))  # from packed tight to sparse
    starts = np.zeros((n, 4))
    starts[:, :2] = rng.uniform(0, side, (n, 2))
    starts[:, 2] = rng.uniform(-np.pi, np.pi, n)
    starts[:, 3] = rng.uniform(0.0, 0.8, n)
    goals = rng.uniform(0, side, (n, 2))
    home = rng.uniform(size=n) < 0.15  # some start on their goal: they arrive at once and stand
    goals[home] = starts[home, :2]
    obstacles = random_obstacles(rng, side) if rng.uniform() < 0.5 else ()
    if obstacles:  # agents that start inside an obstacle, or its contact band, are left out
        gap = ObstacleMap(obstacles).signed_distances(starts[:, :2])
        keep = gap > rng.uniform(-0.05, 0.3)
        keep[:2] = True  # and a few start touching or overlapping it: contact lines
        starts, goals = starts[keep], goals[keep]
        n = len(starts)
    bike = _fleet(model, n, rng)
    params = _perturbed(DecisionParams, rng, {"steer_weight": float(rng.choice([1.0, rng.uniform(2, 12)])),
                                              "standing_responsibility": float(rng.uniform(0.3, 1.0)),
                                              "approach_decel": float(rng.choice([0.0, rng.uniform(0.5, 1.5)]))})
    escape_distance = float(rng.uniform(1.5, 3.5))
    recovery = _perturbed(RecoveryParams, rng, {"stall_time": float(rng.uniform(0.05, 0.2)),
                                                "back_off_time": float(rng.uniform(0.1, 0.4)),
                                                "escape_distance": escape_distance,
                                                "escape_end": escape_distance * float(rng.uniform(0.3, 0.8))})
    method = (Method.RL_ORCA, Method.RL_ORCA, Method.RL, Method.RL_ORCA, Method.ORCA)[seed % 5]  # each, every 5
    scenario = Scenario("random", starts, goals, max_time=60.0, spacing=1.0, seed=seed, obstacles=obstacles)
    return Simulator(scenario, policy=policy, method=method, bike=bike, params=params, recovery=recovery), rng


def random_obstacles(rng, side):
    """1-3 polygons in the square, convex or not (star-shaped around a random centre)."""
    polygons = []
    for _ in range(int(rng.integers(1, 4))):
        centre, size, n = rng.uniform(0, side, 2), rng.uniform(0.3, 1.5), int(rng.integers(3, 8))
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        gaps = np.diff(np.r_[angles, angles[0] + 2 * np.pi])
        if gaps.min() < 0.3 or gaps.max() >= np.pi:
            angles = np.linspace(0, 2 * np.pi, n, endpoint=False) + rng.uniform(0, 1)
        radii = size * rng.uniform(0.4, 1.0, n)
        polygons.append(Polygon(centre + radii[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])))
    return tuple(polygons)


def reference(sim, goals, arrived, backing, nudges=None):
    """decide_batch, model by model, each agent seeing everybody with their radii."""
    idx, mask = neighbour_table(sim.states[:, :2], sim.params.max_neighbours, sim.params.sensing_range)
    radii = sim.fleet.radii
    n, k = mask.shape
    width = k + (sim.obstacles.edge_count if sim.obstacles else 0)  # line slots: the obstacles' first
    actions, combined, status = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n, dtype=np.int8)
    violation, backed, line_mask = np.zeros(n), np.zeros(n, dtype=bool), np.zeros((n, width), dtype=bool)
    points, directions = np.zeros((n, width, 2)), np.zeros((n, width, 2))
    rows, rhs, obstacle_lines = np.zeros((n, width, 2)), np.zeros((n, width)), np.zeros(n, dtype=np.int64)
    for model, g in sim.fleet.groups:
        b = decide_batch(sim.states[g], sim.velocities[g], goals[g], sim.states[idx[g], :2], sim.velocities[idx[g]],
                         mask[g], arrived[g], backing[g], policy=sim.policy, method=sim.method, bike=model,
                         params=sim.params, dt=sim.dt, radii=radii[g], nbr_radii=radii[idx[g]],
                         obstacles=sim.obstacles or None, nudges=None if nudges is None else nudges[g])
        actions[g], combined[g], status[g], violation[g], backed[g] = b.actions, b.combined, b.status, b.violation, \
            b.backing
        line_mask[g], points[g], directions[g], rows[g], rhs[g] = b.line_mask, b.lines.points, b.lines.directions, \
            b.rows, b.rhs
        obstacle_lines[g] = b.obstacle_lines
    batch = decision.DecisionBatch(actions, combined, status, violation, decision.Lines(points, directions),
                                   line_mask, backed, rows, rhs, obstacle_lines=obstacle_lines)
    return batch, np.where(mask, idx, -1)


def assert_same(fast, ref, ref_nbrs, method, arrived):
    np.testing.assert_array_equal(fast.neighbours, ref_nbrs)
    np.testing.assert_array_equal(fast.obstacle_lines, ref.obstacle_lines)
    np.testing.assert_array_equal(fast.status, ref.status)
    np.testing.assert_array_equal(fast.backing, ref.backing)
    np.testing.assert_allclose(fast.actions, ref.actions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.combined, ref.combined, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.violation, ref.violation, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.line_mask, ref.line_mask)
    m = ref.line_mask
    np.testing.assert_allclose(fast.lines.points[m], ref.lines.points[m], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.lines.directions[m], ref.lines.directions[m], rtol=0, atol=1e-9)
    if method is Method.RL_ORCA:
        rows = m & ~arrived[:, None]
        np.testing.assert_allclose(fast.rows[rows], ref.rows[rows], rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.rhs[rows], ref.rhs[rows], rtol=0, atol=1e-9)


@pytest.mark.parametrize("model", list(CROWDS))
def test_the_compiled_decision_equals_the_reference_on_random_crowds(make_policy, model):
    seen = {method: set() for method in Method}
    backed = obstacle_lines = contact_lines = walls_kept = guarded = 0
    for seed in range(CROWDS[model]):
        sim, rng = random_run(seed, make_policy(seed % 7) if seed % 3 else load_policy(), model)
        for _ in range(TICKS):
            backing = sim.recovery.update(sim.time, sim.states[:, :2], sim.metrics.arrived, sim.goals,
                                          sim.states[:, 2], sim.fleet.min_turn_radii)
            goals = sim.recovery.policy_goals(sim.goals)
            arrived = sim.metrics.arrived | (rng.uniform(size=len(goals)) < 0.05)  # and a few more
            backing = backing | (rng.uniform(size=len(goals)) < 0.1)
            nudges = rng.uniform(-1.0, 1.0, len(goals)) if rng.uniform() < 0.7 else None  # rlorca.nudge's numbers
            fast = decide_crowd(sim.states, sim.velocities, goals, arrived, backing, policy=sim.policy,
                                method=sim.method, bike=sim.bike, params=sim.params, dt=sim.dt,
                                obstacles=sim.obstacles or None, nudges=nudges)
            ref, ref_nbrs = reference(sim, goals, arrived, backing, nudges)
            try:
                assert_same(fast, ref, ref_nbrs, sim.method, arrived)
            except AssertionError as exc:
                raise AssertionError(f"crowd {seed}, tick {sim.tick}: {exc}") from None
            seen[sim.method] |= {Status(int(s)) for s in fast.status}
            backed += int(fast.backing.sum())
            if sim.params.stopping_guard and sim.method is Method.RL_ORCA:  # the agents it braked
                free = decide_crowd(sim.states, sim.velocities, goals, arrived, backing, policy=sim.policy,
                                    method=sim.method, bike=sim.bike, params=dataclasses.replace(sim.params, stopping_guard=False),
                                    dt=sim.dt, obstacles=sim.obstacles or None, nudges=nudges)
                guarded += int(np.sum(np.any(free.actions != fast.actions, axis=1)))
            obstacle_lines += int(fast.obstacle_lines.sum())
            # relaxed QPs with obstacle rows and neighbours' rows: the walls kept whole, the rest relaxed
            walls_kept += int(np.sum((fast.status == Status.RELAXED) & (fast.obstacle_lines > 0)
                                     & (fast.line_mask.sum(axis=1) > fast.obstacle_lines)))
            if sim.obstacles:  # agents inside their margin of a wall: contact lines, pushed out
                inside = sim.obstacles.signed_distances(sim.states[:, :2]) < sim.fleet.radii + sim.params.safety_margin
                contact_lines += int(np.sum(inside & (fast.obstacle_lines > 0)))
            sim.advance(fast.actions, fast.combined, fast.status, fast.backing)
    assert all(COVERED[m] <= seen[m] for m in Method), seen  # every status of every method, incl. relaxed QPs
    assert backed > 0
    assert obstacle_lines > 100 and contact_lines > 0, (obstacle_lines, contact_lines)
    assert walls_kept > 0
    assert guarded > 0  # DecisionParams.stopping_guard braked some


@pytest.mark.parametrize("model", ["bicycle", "mix"])
@pytest.mark.parametrize("method", list(Method))
def test_one_agent_alone_gets_the_bits_of_the_crowd(make_policy, method, model):
    """An agent process decides for itself alone, on its neighbours by id (with their
    radii); the simulator for everyone at once: the same bits, so lockstep runs equal
    ``swarm eval``."""
    policy = make_policy(3)
    for seed in range(20):
        sim, rng = random_run(1000 + seed, policy, model)
        sim.method = method
        arrived = rng.uniform(size=len(sim.states)) < 0.2
        backing = rng.uniform(size=len(sim.states)) < 0.3
        nudges = rng.uniform(-1.0, 1.0, len(sim.states))
        obstacles = sim.obstacles or None
        crowd = decide_crowd(sim.states, sim.velocities, sim.goals, arrived, backing, policy=policy, method=method,
                             bike=sim.bike, params=sim.params, dt=sim.dt, obstacles=obstacles, nudges=nudges)
        for i in range(len(sim.states)):
            others = np.delete(np.arange(len(sim.states)), i)  # the view: everybody else, by id
            one = decide(sim.states[i], sim.velocities[i], sim.goals[i], sim.states[others, :2],
                         sim.velocities[others], bool(arrived[i]), bool(backing[i]), policy=policy, method=method,
                         bike=sim.fleet.models[i], params=sim.params, dt=sim.dt, nbr_radii=sim.fleet.radii[others],
                         obstacles=obstacles, nudge=float(nudges[i]))
            assert np.array_equal(one.action, crowd.actions[i]) and int(one.status) == crowd.status[i]
            assert np.array_equal(one.combined, crowd.combined[i])
            np.testing.assert_array_equal(others[one.neighbours], crowd.neighbours[i][crowd.neighbours[i] >= 0])


def test_without_the_kernel_the_reference_decides_and_says_so_once(monkeypatch, capsys, make_policy):
    policy = make_policy(0)
    sim, _ = random_run(7, policy)
    sim.method = Method.RL_ORCA
    fast = decide_crowd(sim.states, sim.velocities, sim.goals, policy=policy, bike=sim.bike, params=sim.params)
    monkeypatch.setattr(decision, "_kernel", None)
    monkeypatch.setattr(decision, "KERNEL_PROBLEM", "it is not built")
    monkeypatch.setattr(decision, "_warned", False)
    slow = [decide_crowd(sim.states, sim.velocities, sim.goals, policy=policy, bike=sim.bike, params=sim.params)
            for _ in range(2)]
    one = decide(sim.states[0], sim.velocities[0], sim.goals[0], sim.states[1:, :2], sim.velocities[1:],
                 policy=policy, bike=sim.bike, params=sim.params)
    err = capsys.readouterr().err
    assert err.count("numpy reference") == 1 and "not built" in err
    np.testing.assert_allclose(slow[0].actions, fast.actions, atol=1e-9)
    np.testing.assert_allclose(one.action, fast.actions[0], atol=1e-9)


def test_the_kernel_rejects_what_it_does_not_know(make_policy):
    from rlorca import _kernel

    params = dict(decision._kernel_params(DecisionParams(), BicycleParams(), 5.0, 0.05, Method.RL_ORCA))
    state = np.zeros((1, 4))
    out = {name: np.empty((1, fixed + (per_k + per_line) * 10), dtype=np.dtype(code))
           for name, code, fixed, per_k, per_line in _kernel.OUTPUTS}
    policy = make_policy(0)
    net = (policy._widths, policy._theta, policy.inv_scale)
    args = dict(policy=net, others_pos=np.zeros((0, 2)), others_vel=np.zeros((0, 2)), others_radius=np.zeros(0),
                **decision._obstacle_buffers(None),
                states=state, velocities=np.zeros((1, 2)), goals=np.ones((1, 2)), arrived=np.zeros(1, bool),
                backing=np.zeros(1, bool), nudges=np.zeros(1), radius=np.full(1, 0.25), skip=np.full(1, -1), **out)
    _kernel.decide(params=params, **args)  # as it should be
    with pytest.raises(KeyError, match="does not know"):
        _kernel.decide(params={**params, "typo_range": 1.0}, **args)
    missing = dict(params)
    del missing["alpha"]
    with pytest.raises(KeyError, match="alpha"):
        _kernel.decide(params=missing, **args)
    with pytest.raises(ValueError, match="model"):
        _kernel.decide(params={**params, "model": 7.0}, **args)
    with pytest.raises(ValueError, match="skip"):
        _kernel.decide(params=params, **{**args, "skip": np.full(1, 3)})
    with pytest.raises(ValueError, match="states"):
        _kernel.decide(params=params, **{**args, "states": np.zeros((1, 3))})
    with pytest.raises(ValueError, match="policy"):
        _kernel.decide(params=params, **{**args, "policy": (policy._widths, policy._theta[:-1], policy.inv_scale)})
    with pytest.raises(TypeError):
        _kernel.decide(params=params, **{k: v for k, v in args.items() if k != "rhs"})
    square = ObstacleMap.of([[[-1, -1], [1, -1], [1, 1], [-1, 1]]])
    with pytest.raises(ValueError, match="lines holds"):  # line slots sized without the map's 4 edges
        _kernel.decide(params=params, **{**args, **decision._obstacle_buffers(square)})
    with pytest.raises(ValueError, match="do not describe one map"):
        _kernel.decide(params=params, **{**args, **decision._obstacle_buffers(square), "obst_convex": np.ones(3, bool)})
    bent = {**decision._obstacle_buffers(square), "obst_next": np.array([1, 2, 3, 7])}
    with pytest.raises(ValueError, match="outside the map"):
        _kernel.decide(params=params, **{**args, **bent})


def _batch_of_one(i, sim, arrived, backing, nudges, method, obstacles):
    """Agent ``i``'s decision as a batch of one through _decide_compiled, every field as
    decide() returns it."""
    others = np.delete(np.arange(len(sim.states)), i)
    model = sim.fleet.models[i]
    batch = decision._decide_compiled(
        sim.states[i:i + 1], sim.velocities[i:i + 1], sim.goals[i:i + 1], arrived[i:i + 1], backing[i:i + 1],
        nudges[i:i + 1], np.array([model.radius]), np.array([-1]), sim.states[others, :2], sim.velocities[others],
        sim.fleet.radii[others], policy=decision.policy_for(sim.policy, model), method=method, bike=model,
        params=sim.params, dt=sim.dt, obstacles=obstacles)
    chosen = batch.neighbours[0][batch.neighbours[0] >= 0]
    m = int(batch.obstacle_lines[0])
    used = m + len(chosen) if method is not Method.RL else 0
    return (batch.actions[0], batch.combined[0], int(batch.status[0]), float(batch.violation[0]),
            batch.lines.points[0, :used], batch.lines.directions[0, :used], chosen, bool(batch.backing[0]),
            batch.rows[0, :used], batch.rhs[0, :used], m)


@pytest.mark.parametrize("model", ["bicycle", "mix"])
def test_the_single_agent_path_gives_every_field_of_a_batch_of_one(make_policy, model):
    """decide() keeps one agent's buffers from call to call (rlorca.decision._OneAgent):
    every field equal, bit for bit, to the batch of one of _decide_compiled, for every method,
    with obstacles and soft QPs among them; and a decision returned earlier is not changed
    by the calls after it."""
    relaxed = 0
    for seed in range(40):
        sim, rng = random_run(2000 + seed, make_policy(seed % 5) if seed % 2 else load_policy(), model)
        method = list(Method)[seed % 3]
        n = len(sim.states)
        arrived, backing = rng.uniform(size=n) < 0.2, rng.uniform(size=n) < 0.3
        nudges = rng.uniform(-1.0, 1.0, n)
        obstacles = sim.obstacles or None
        kept = []
        for i in range(n):
            others = np.delete(np.arange(n), i)
            one = decide(sim.states[i], sim.velocities[i], sim.goals[i], sim.states[others, :2], sim.velocities[others],
                         bool(arrived[i]), bool(backing[i]), policy=sim.policy, method=method,
                         bike=sim.fleet.models[i], params=sim.params, dt=sim.dt, nbr_radii=sim.fleet.radii[others],
                         obstacles=obstacles, nudge=float(nudges[i]))
            expected = _batch_of_one(i, sim, arrived, backing, nudges, method, obstacles)
            got = (one.action, one.combined, int(one.status), one.violation, one.lines.points, one.lines.directions,
                   one.neighbours, one.backing, one.rows, one.rhs, one.obstacle_lines)
            for name, a, b in zip(("action", "combined", "status", "violation", "points", "directions",
                                   "neighbours", "backing", "rows", "rhs", "obstacle_lines"), got, expected):
                assert np.array_equal(a, b) and np.shape(a) == np.shape(b), (seed, i, name, a, b)
            relaxed += one.status == Status.RELAXED
            kept.append((one, [np.copy(x) for x in got]))
        for one, copies in kept:  # nothing returned was overwritten by a later call
            for a, b in zip((one.action, one.combined, one.lines.points, one.rows, one.rhs, one.neighbours), 
                            (copies[0], copies[1], copies[4], copies[8], copies[9], copies[6])):
                assert np.array_equal(a, b)
    assert relaxed > 0


def test_the_kernel_chooses_the_neighbours_of_the_definition_on_dense_and_sparse_crowds():
    """The kernel's grid is a table of cells where the crowd is dense and a sorted list where
    it is sparse (clusters far apart): either way the neighbours of rlorca.neighbours, ties
    (a lattice: many at the same distance) by index."""
    rng = np.random.default_rng(4)
    dense = rng.uniform(0.0, 20.0, (300, 2))
    sparse = np.vstack([c + rng.uniform(-3.0, 3.0, (40, 2)) for c in ([0.0, 0.0], [900.0, 50.0], [-400.0, 1200.0])])
    lattice = np.array([[x, y] for x in range(0, 30, 2) for y in range(0, 30, 2)], dtype=float)  # ties everywhere
    for positions in (dense, sparse, lattice):
        states = np.column_stack([positions, rng.uniform(-np.pi, np.pi, len(positions)), np.zeros(len(positions))])
        batch = decide_crowd(states, np.zeros((len(states), 2)), positions + 1.0, policy=None, method=Method.ORCA)
        idx, mask = neighbour_table(positions, DecisionParams().max_neighbours, DecisionParams().sensing_range)
        np.testing.assert_array_equal(batch.neighbours, np.where(mask, idx, -1))

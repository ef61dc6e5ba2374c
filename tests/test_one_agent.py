"""The compiled decision of one agent (rlorca._kernel.OneAgent, rlorca/_one_agent.h), what an
agent process decides with, against its references, bit for bit:

- fresh data: the batch entry (``_kernel.decide`` through ``_decide_compiled``) for a batch of
  one, every field, on random crowds with perturbed parameters, every robot model and mixed
  fleets, every method, with and without static obstacles, goals moved by detours round parked
  agents among them;
- old data (realtime): the agent's own roll-forward over its pending actions (each model's
  ``step_one``, :func:`rlorca.dynamics.roll_forward`) and the neighbours' stale margins
  (:func:`rlorca.decision.stale_margins`), each on its own and inside the decision;
- each model's ``step_one`` against its numpy ``step``, to rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

import rlorca.decision as decision
from rlorca import load_policy
from rlorca.decision import Method, decide, stale_margins
from rlorca.detour import detour_goals
from rlorca.dynamics import MODELS, roll_forward
from rlorca.safety import Status

from tests.test_kernel import _batch_of_one, _robot, random_run

if decision._kernel is None or decision.KERNEL_PROBLEM is not None:
    pytest.skip("the compiled kernel is not built (pip install -e .)", allow_module_level=True)

from rlorca import _kernel

FIELDS = ("action", "combined", "status", "violation", "points", "directions", "neighbours", "backing", "rows",
          "rhs", "obstacle_lines")


def _fields(one) -> tuple:
    return (one.action, one.combined, int(one.status), one.violation, one.lines.points, one.lines.directions,
            one.neighbours, one.backing, one.rows, one.rhs, one.obstacle_lines)


def _assert_same(got, expected, where) -> None:
    for name, a, b in zip(FIELDS, got, expected):
        assert np.shape(a) == np.shape(b) and np.array_equal(a, b), (where, name, a, b)


@pytest.mark.parametrize("model", [*MODELS, "mix"])
def test_one_agent_gives_the_bits_of_the_batch_entry(make_policy, model):
    """Every field of decide() (the OneAgent entry) equal to the batch of one of the batch
    entry, on random crowds and parameters, every method, half of them with obstacles, the
    goals of the agents not parked moved round the parked ones (rlorca.detour) in half."""
    relaxed = detoured = with_map = 0
    for seed in range(24):
        sim, rng = random_run(3000 + seed, make_policy(seed % 5) if seed % 2 else load_policy(), model)
        method = list(Method)[seed % 3]
        n = len(sim.states)
        arrived, backing = rng.uniform(size=n) < 0.25, rng.uniform(size=n) < 0.3
        nudges = rng.uniform(-1.0, 1.0, n)
        obstacles = sim.obstacles or None
        with_map += obstacles is not None
        if seed % 2:  # round the parked ones, as the simulator does
            p = sim.params
            goals = detour_goals(sim.states[:, :2], sim.goals, sim.fleet.radii, sim.velocities, ~(arrived | backing),
                                 p.max_neighbours, p.sensing_range, p.standing_speed, p.safety_margin, arrived)
            detoured += int(np.sum(np.any(goals != sim.goals, axis=1)))
            sim.goals = goals
        for i in range(n):
            others = np.delete(np.arange(n), i)
            one = decide(sim.states[i], sim.velocities[i], sim.goals[i], sim.states[others, :2], sim.velocities[others],
                         bool(arrived[i]), bool(backing[i]), policy=sim.policy, method=method,
                         bike=sim.fleet.models[i], params=sim.params, dt=sim.dt, nbr_radii=sim.fleet.radii[others],
                         obstacles=obstacles, nudge=float(nudges[i]))
            _assert_same(_fields(one), _batch_of_one(i, sim, arrived, backing, nudges, method, obstacles), (seed, i))
            relaxed += one.status == Status.RELAXED
    assert relaxed > 0 and detoured > 0 and with_map > 0, (relaxed, detoured, with_map)


@pytest.mark.parametrize("name", list(MODELS))
def test_each_models_step_in_floats_is_its_array_step(name):
    """step_one (the roll-forward's) against step, on random robots, states and actions:
    speeds beyond the bounds, actions clipped, ramps that reach a bound within the step, no
    turn (the sinc's limit), robots at rest."""
    rng = np.random.default_rng(23)
    for case in range(400):
        robot = _robot(name, rng)
        state = np.array([*rng.uniform(-50, 50, 2), rng.uniform(-4, 4), rng.uniform(-1.5, 1.5) * robot.max_speed])
        action = rng.uniform(-1.5, 1.5, 2) * robot.action_scale
        if case % 5 == 0:
            action[0] = 0.0
        if case % 7 == 0:
            state[3] = 0.0
        dt = float(rng.choice([0.05, rng.uniform(0.01, 0.2)]))
        want_state, want_vel = robot.step(state[None], action[None], dt)
        got_state, got_vel = robot.step_one(tuple(state.tolist()), tuple(action.tolist()), dt)
        np.testing.assert_allclose(got_state, want_state[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got_vel, want_vel[0], rtol=1e-12, atol=1e-11)


@pytest.mark.parametrize("name", list(MODELS))
def test_the_compiled_roll_forward_is_the_references_to_the_bit(name):
    """rlorca/_one_agent.h's steps against rlorca.dynamics.roll_forward (each model's
    step_one, Python floats), over 0 to 10 pending actions of random robots, bit for bit."""
    rng = np.random.default_rng(29)
    for case in range(300):
        robot = _robot(name, rng)
        dt = float(rng.choice([0.05, rng.uniform(0.01, 0.2)]))
        params = decision._kernel_params(decision.DecisionParams(), robot, 1.0, dt, Method.RL_ORCA)
        state = [*rng.uniform(-50, 50, 2).tolist(), float(rng.uniform(-4, 4)),
                 float(rng.uniform(-1.5, 1.5) * robot.max_speed)]
        velocity = rng.normal(size=2).tolist()
        pending = [tuple((rng.uniform(-1.5, 1.5, 2) * robot.action_scale).tolist()) for _ in range(case % 11)]
        if case % 4 == 0 and pending:
            pending[0] = (0.0, 0.0)
        want = roll_forward(robot, state, velocity, pending, dt)
        got = _kernel.roll_forward(params, state, velocity, pending)
        assert tuple(map(tuple, want)) == got, (case, want, got)


def test_the_compiled_stale_margins_are_the_references_to_the_bit():
    """rlorca/_one_agent.h's stale_margins against rlorca.decision.stale_margins: random
    neighbours, some on top of the agent, some standing, the agent at rest now and then."""
    rng = np.random.default_rng(31)
    grown = 0
    for case in range(500):
        m = int(rng.integers(0, 40))
        position, velocity = rng.uniform(-3, 3, 2), rng.normal(size=2) * (case % 6 != 0)
        others, their_velocities = rng.uniform(-5, 5, (m, 2)), rng.normal(size=(m, 2))
        if m > 2:
            others[0] = position
            their_velocities[1] = 0.0
        age = float(rng.uniform(0.0, 0.5))
        want = stale_margins(position, velocity, others, their_velocities, age)
        got = _kernel.stale_margins(position, velocity, others, their_velocities, age)
        assert np.array_equal(want, got), case
        grown += int(np.sum(want > 0))
    assert grown > 0


@pytest.mark.parametrize("model", [*MODELS, "mix"])
def test_a_decision_on_old_data_is_the_one_on_the_data_the_references_prepare(make_policy, model):
    """decide() with ``pending`` and ``age`` (the agent's own state rolled forward, its
    neighbours moved on, their discs grown, all inside the compiled decision) equals decide()
    on the snapshot the references prepare (roll_forward, p + v age, stale_margins), every
    field, bit for bit; and the reference decision (no kernel) takes the same inputs."""
    grown = 0
    for seed in range(16):
        sim, rng = random_run(4000 + seed, make_policy(seed % 5) if seed % 2 else load_policy(), model)
        method = list(Method)[seed % 3]
        n = len(sim.states)
        arrived, backing = rng.uniform(size=n) < 0.15, rng.uniform(size=n) < 0.3
        obstacles = sim.obstacles or None
        for i in range(n):
            robot, others = sim.fleet.models[i], np.delete(np.arange(n), i)
            lead = int(rng.integers(1, 11))
            pending = [tuple((rng.uniform(-1.0, 1.0, 2) * robot.action_scale).tolist()) for _ in range(lead)]
            age = lead * sim.dt
            rows = np.concatenate([sim.states[others, :2], sim.velocities[others]], axis=1)  # a view's rows
            radii = sim.fleet.radii[others] if seed % 2 else None
            common = dict(policy=sim.policy, method=method, bike=robot, params=sim.params, dt=sim.dt,
                          obstacles=obstacles, nudge=float(rng.uniform(-1, 1)))
            flags = bool(arrived[i]), bool(backing[i])
            got = decide(sim.states[i], sim.velocities[i], sim.goals[i], rows, None, *flags, nbr_radii=radii,
                         pending=pending, age=age, **common)
            state, velocity = roll_forward(robot, sim.states[i].tolist(), sim.velocities[i].tolist(), pending, sim.dt)
            nbr_pos, nbr_vel = rows[:, :2] + rows[:, 2:] * age, rows[:, 2:]
            margins = stale_margins(state[:2], velocity, nbr_pos, nbr_vel, age)
            grown += int(np.sum(margins > 0))
            own = np.full(len(others), robot.radius) if radii is None else radii
            want = decide(np.array(state), np.array(velocity), sim.goals[i], nbr_pos, nbr_vel, *flags,
                          nbr_radii=own + margins, **common)
            _assert_same(_fields(got), _fields(want), (seed, i))
            if i == 0:  # the numpy reference takes pending and age alike (to its 1e-9)
                with decision.reference_decision():
                    ref = decide(sim.states[i], sim.velocities[i], sim.goals[i], rows, None, *flags, nbr_radii=radii,
                                 pending=pending, age=age, **common)
                np.testing.assert_allclose(ref.action, got.action, rtol=0, atol=1e-9)
                assert int(ref.status) == int(got.status)
    assert grown > 0


def test_one_agent_refuses_what_it_cannot_read(make_policy):
    """The tick's arguments are checked: shapes and types named in the message."""
    policy = make_policy(0)
    one = decision._one_agent(policy, Method.RL_ORCA, MODELS["bicycle"](), decision.DecisionParams(), 0.05, None)
    kernel = one.kernel
    state, nothing = np.zeros(4), np.zeros((0, 2))
    assert kernel.decide(state, np.zeros(2), np.ones(2), nothing, nothing, None, False, False, 0.0)[:3] == \
        (int(Status.FREE), 0, 0)
    with pytest.raises(ValueError, match="state"):
        kernel.decide(np.zeros(3), np.zeros(2), np.ones(2), nothing, nothing, None, False, False, 0.0)
    with pytest.raises(ValueError, match="others_vel"):
        kernel.decide(state, np.zeros(2), np.ones(2), np.zeros((2, 2)), np.zeros((3, 2)), None, False, False, 0.0)
    with pytest.raises(ValueError, match="others"):
        kernel.decide(state, np.zeros(2), np.ones(2), np.zeros((2, 3)), None, None, False, False, 0.0)
    with pytest.raises(ValueError, match="others_radius"):
        kernel.decide(state, np.zeros(2), np.ones(2), nothing, nothing, np.zeros(2), False, False, 0.0)
    with pytest.raises(ValueError, match="pending action"):
        kernel.decide(state, np.zeros(2), np.ones(2), nothing, nothing, None, False, False, 0.0, [(1.0,)], 0.1)
    with pytest.raises(TypeError, match="9 or 11"):
        kernel.decide(state)
    with pytest.raises(ValueError, match="state"):  # int arrays are not float64: decide() converts, the entry refuses
        kernel.decide(np.zeros(4, dtype=np.int64), np.zeros(2), np.ones(2), nothing, nothing, None, False, False, 0.0)
    one_int = decide(np.zeros(4, dtype=np.int64), [0, 0], (1, 1), [[3, 0]], [[0, 0]], policy=policy)
    one_float = decide(np.zeros(4), np.zeros(2), np.ones(2), np.array([[3.0, 0.0]]), np.zeros((1, 2)), policy=policy)
    assert np.array_equal(one_int.action, one_float.action)
    with pytest.raises(TypeError, match="not made"):  # never made, or its making failed: refused, not a crash
        _kernel.OneAgent.__new__(_kernel.OneAgent).decide(state, np.zeros(2), np.ones(2), nothing, nothing, None,
                                                          False, False, 0.0)
    with pytest.raises(ValueError, match="do not describe one map"):
        _kernel.OneAgent(params=decision._kernel_params(decision.DecisionParams(), MODELS["bicycle"](), 1.0, 0.05,
                                                        Method.ORCA), policy=None, radius=0.25,
                         **{**decision._obstacle_buffers(None), "obst_convex": np.ones(1, bool)}, **one.out)

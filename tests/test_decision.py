"""One agent's decision: batch against single, the methods' promises, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca.dynamics import bicycle
from rlorca.dynamics.bicycle import DT, BicycleParams
from rlorca.decision import DecisionParams, Method, decide, decide_batch
from rlorca.neighbours import neighbour_table
from rlorca.safety import Status

SOLVER_TOL = 1e-9  # [rad, m/s^2] one agent (compiled) against a batch (the reference): both solve the QP exactly

BIKE = BicycleParams()
PARAMS = DecisionParams(sensing_range=3.0, max_neighbours=4, safety_margin=0.05, standing_time_horizon=2.0)  # small, so slots run out; margin pinned so the crowds keep active constraints
METHODS = [m.value for m in Method]


def crowd(seed, n=14):
    """A random crowd, partly packed tight, some agents arrived."""
    rng = np.random.default_rng(seed)
    positions = np.vstack([rng.uniform(-3, 3, (n - 4, 2)), rng.normal(scale=0.3, size=(4, 2))])
    states = np.column_stack([positions, rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n)])
    velocities = bicycle.heading_velocity(states) + rng.normal(scale=0.1, size=(n, 2))
    goals = rng.uniform(-6, 6, (n, 2))
    arrived = rng.uniform(size=n) < 0.15
    return states, velocities, goals, arrived


def batch_from_table(states, velocities, goals, arrived, params=PARAMS, **kwargs):
    positions = states[:, :2]
    idx, mask = neighbour_table(positions, params.max_neighbours, params.sensing_range)
    return decide_batch(states, velocities, goals, positions[idx], velocities[idx], mask, arrived,
                        params=params, **kwargs), idx, mask


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_equals_one_agent_at_a_time(method, seed, make_policy):
    policy = make_policy(seed)
    states, velocities, goals, arrived = crowd(seed)
    batch, idx, mask = batch_from_table(states, velocities, goals, arrived, policy=policy, method=method)
    n = len(states)
    statuses = set()
    for i in range(n):
        others = np.delete(np.arange(n), i)
        one = decide(states[i], velocities[i], goals[i], states[others, :2], velocities[others], bool(arrived[i]),
                     policy=policy, method=method, params=PARAMS)
        np.testing.assert_array_equal(others[one.neighbours], idx[i][mask[i]], err_msg=f"agent {i}")
        np.testing.assert_allclose(one.action, batch.actions[i], rtol=0, atol=SOLVER_TOL, err_msg=f"agent {i}")
        np.testing.assert_allclose(one.combined, batch.combined[i], rtol=0, atol=1e-12, err_msg=f"agent {i}")
        assert one.status == batch.status[i], f"agent {i}"
        assert one.violation == pytest.approx(batch.violation[i], abs=1e-9)
        if method != "rl":
            np.testing.assert_allclose(one.lines.points, batch.lines.points[i][mask[i]], atol=1e-12)
        statuses.add(Status(int(one.status)))
    assert Status.ARRIVED in statuses
    if method != "rl":
        assert statuses & {Status.SOLVED, Status.RELAXED}, f"no constraint was ever active: {statuses}"


def test_arrived_agents_brake_with_straight_wheels(make_policy):
    states = np.array([[0.0, 0.0, 0.3, 1.0], [5.0, 0.0, 0.0, 0.02], [-5.0, 0.0, 0.0, 0.0]])
    for method in METHODS:
        batch, _, _ = batch_from_table(states, bicycle.heading_velocity(states), states[:, :2],
                                       np.ones(3, dtype=bool), policy=make_policy(0), method=method)
        park = DecisionParams().park_decel  # from 1 m/s: park_decel; from 0.02 m/s: to rest in one step
        np.testing.assert_allclose(batch.actions, [[0.0, -park], [0.0, -0.4], [0.0, 0.0]], atol=1e-12)
        np.testing.assert_array_equal(batch.status, Status.ARRIVED)


@pytest.mark.parametrize("distance", [0.05, 0.2, 0.4, 3.0])
def test_near_its_goal_an_agent_drives_no_faster_than_it_could_stop_there(make_policy, distance):
    # Heading straight at its goal at top speed: the action box holds the next speed to
    # sqrt(2 approach_decel d) (as far as max_accel allows), in every implementation.
    params = DecisionParams()
    state = np.array([0.0, 0.0, 0.0, 1.0])
    goal = np.array([distance, 0.0])
    top = min(BIKE.max_speed, np.sqrt(2.0 * params.approach_decel * distance))
    allowed = max(top, 1.0 - BIKE.max_accel * DT)  # the hardest braking there is
    one = decide(state, np.array([1.0, 0.0]), goal, np.zeros((0, 2)), np.zeros((0, 2)), policy=make_policy(1))
    batch = decide_batch(state[None], np.array([[1.0, 0.0]]), goal[None], np.zeros((1, 1, 2)), np.zeros((1, 1, 2)),
                         np.zeros((1, 1), dtype=bool), policy=make_policy(1))
    for accel in (one.action[1], batch.actions[0, 1]):
        assert 1.0 + accel * DT <= allowed + 1e-12
    np.testing.assert_allclose(one.action, batch.actions[0], atol=1e-9)


def test_rl_has_no_constraints(make_policy):
    states, velocities, goals, _ = crowd(3)
    batch, _, _ = batch_from_table(states, velocities, goals, None, policy=make_policy(3), method="rl")
    assert not batch.line_mask.any()
    np.testing.assert_array_equal(batch.status, Status.UNFILTERED)
    lo, hi = bicycle.accel_bounds(states, BIKE)
    expected = np.column_stack([batch.combined[:, 0], np.clip(batch.combined[:, 1], lo, hi)])
    np.testing.assert_allclose(batch.actions, expected, atol=1e-12)


def test_rl_orca_meets_the_linearised_constraints_when_feasible(make_policy):
    solved = 0  # over all four crowds: each must be checked, and some QP must have moved an action
    for seed in range(4):
        states, velocities, goals, _ = crowd(10 + seed, n=20)
        batch, _, mask = batch_from_table(states, velocities, goals, None, policy=make_policy(seed), method="rl-orca")
        lo, hi = bicycle.accel_bounds(states, BIKE)
        for i in range(len(states)):
            if batch.status[i] not in (Status.FREE, Status.SOLVED):
                assert batch.status[i] == Status.RELAXED and batch.violation[i] > 0
                continue
            solved += batch.status[i] == Status.SOLVED
            # The linearisation point is the combined action clipped to the box (eq. (linear)).
            point = np.array([batch.combined[i, 0], np.clip(batch.combined[i, 1], lo[i], hi[i])])
            jac, offset = bicycle.velocity_jacobian(states[i], point, BIKE)
            predicted = jac @ batch.actions[i] + offset
            slack = np.einsum("ki,ki->k", batch.lines.normals[i], predicted - batch.lines.points[i])
            assert np.all(slack[mask[i]] >= -1e-6), f"agent {i}: {slack[mask[i]]}"
            assert lo[i] - 1e-9 <= batch.actions[i, 1] <= hi[i] + 1e-9
            assert abs(batch.actions[i, 0]) <= BIKE.max_steer + 1e-9
    assert solved >= 1


def test_orca_without_neighbours_drives_at_the_goal():
    # Heading +x at 0.5 m/s, goal 10 m ahead: preferred velocity (1, 0), straight wheels,
    # full acceleration (the 10 m/s^2 needed to reach 1 m/s in one step is clipped to 2).
    one = decide(np.array([0.0, 0.0, 0.0, 0.5]), np.array([0.5, 0.0]), np.array([10.0, 0.0]),
                 np.zeros((0, 2)), np.zeros((0, 2)), policy=None, method="orca")
    np.testing.assert_allclose(one.action, [0.0, 2.0], atol=1e-12)
    assert one.status is Status.FREE and len(one.lines.points) == 0


DEGENERATE = {
    "coincident": (np.array([[0.0, 0.0, 0.0, 0.5], [0.0, 0.0, 0.0, 0.5]]), np.array([[1.0, 1.0], [1.0, 1.0]])),
    "standing-overlap": (np.array([[0.0, 0.0, 0.0, 0.0], [0.1, 0.0, np.pi, 0.0], [0.0, 0.1, 1.0, 0.0]]),
                         np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0]])),
    "at-goal": (np.array([[1.0, 1.0, 0.0, 0.0], [3.0, 1.0, 0.0, 0.0]]), np.array([[1.0, 1.0], [3.0, 1.0]])),
    "alone": (np.array([[0.0, 0.0, 0.0, 0.0]]), np.array([[0.0, 0.0]])),
}


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", DEGENERATE)
def test_degenerate_input_never_gives_nan(method, case, make_policy):
    states, goals = DEGENERATE[case]
    velocities = np.zeros((len(states), 2))
    batch, _, _ = batch_from_table(states, velocities, goals, None, policy=make_policy(0), method=method)
    assert np.all(np.isfinite(batch.actions)) and np.all(np.isfinite(batch.combined))
    assert np.all(np.isfinite(batch.violation))
    one = decide(states[0], velocities[0], goals[0], states[1:, :2], velocities[1:],
                 policy=make_policy(0), method=method)
    assert np.all(np.isfinite(one.action))


def test_bad_method_and_parameters_are_rejected():
    with pytest.raises(ValueError, match="rl-orca, rl, orca"):
        Method.parse("orca2")
    with pytest.raises(ValueError, match="max_neighbours"):
        DecisionParams(max_neighbours=0)
    with pytest.raises(ValueError, match="time_horizon"):
        DecisionParams(time_horizon=0.0)


def test_the_steering_weight_is_off_while_backing_and_next_to_a_standing_neighbour():
    from rlorca.decision import qp_steer_weights

    params = DecisionParams(steer_weight=8.0, steer_weight_range=1.0)

    def qp_steer_weight(nbr_p, nbr_v, backing, params):  # one agent at the origin
        nbr_p, nbr_v = np.array(nbr_p, dtype=float).reshape(1, -1, 2), np.array(nbr_v, dtype=float).reshape(1, -1, 2)
        still = np.einsum("nki,nki->nk", nbr_v, nbr_v) < params.standing_speed ** 2
        return qp_steer_weights(np.zeros((1, 2)), nbr_p, still, np.ones(still.shape, bool), np.array([backing]),
                                params)[0]

    moving, standing = (0.6, 0.0), (0.01, 0.0)
    assert qp_steer_weight([(0.8, 0.0)], [moving], False, params) == 8.0  # a moving one, near
    assert qp_steer_weight([(0.8, 0.0)], [standing], False, params) == 1.0  # a standing one, near
    assert qp_steer_weight([(1.2, 0.0)], [standing], False, params) == 8.0  # standing, beyond range
    assert qp_steer_weight([(0.8, 0.0)], [moving], True, params) == 1.0  # backing off
    assert qp_steer_weight([], [], False, params) == 8.0
    assert qp_steer_weight([(0.8, 0.0)], [moving], False, DecisionParams(steer_weight=1.0)) == 1.0
    positions = np.zeros((4, 2))
    nbr = np.array([[[0.8, 0.0]], [[0.8, 0.0]], [[1.2, 0.0]], [[0.8, 0.0]]])
    still = np.array([[False], [True], [True], [False]])
    weights = qp_steer_weights(positions, nbr, still, np.ones((4, 1), bool), np.array([False, False, False, True]),
                               params)
    np.testing.assert_array_equal(weights, [8.0, 1.0, 8.0, 1.0])
    # a standing neighbour outside the mask does not count
    assert qp_steer_weights(positions[:1], nbr[1:2], still[1:2], np.zeros((1, 1), bool), np.array([False]),
                            params)[0] == 8.0
    for bad in (0.0, -2.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="steer_weight"):
            DecisionParams(steer_weight=bad)
    with pytest.raises(ValueError, match="steer_weight_range"):
        DecisionParams(steer_weight_range=-1.0)


def test_a_heavier_steering_weight_never_gives_up_more_steering(make_policy):
    # For min w a^2 + b^2 over a convex set, |a| at the optimum does not grow with w: the QP
    # with steer_weight 8 stays at least as near the combined steering as the plain one,
    # and pays for it in acceleration. Every agent of ten crowds, one at a time and as a batch.
    plain = DecisionParams(**dict(PARAMS.__dict__, steer_weight=1.0))
    heavy = DecisionParams(**dict(PARAMS.__dict__, steer_weight=8.0, steer_weight_range=0.0))
    scale = BIKE.action_scale
    compared = kept = 0
    for seed in range(10):
        policy = make_policy(seed)
        states, velocities, goals, arrived = crowd(seed)
        batch, _, _ = batch_from_table(states, velocities, goals, arrived, params=heavy, policy=policy)
        for i in range(len(states)):
            others = (np.delete(states[:, :2], i, 0), np.delete(velocities, i, 0))
            p = decide(states[i], velocities[i], goals[i], *others, bool(arrived[i]), policy=policy, params=plain)
            q = decide(states[i], velocities[i], goals[i], *others, bool(arrived[i]), policy=policy, params=heavy)
            np.testing.assert_allclose(q.action, batch.actions[i], atol=SOLVER_TOL, err_msg=f"crowd {seed}, agent {i}")
            if p.status != Status.SOLVED or q.status != Status.SOLVED:
                continue
            aim = p.combined / scale  # the QP's target (nobody backs off here), the same for both
            off_plain, off_heavy = abs(p.action[0] / scale[0] - aim[0]), abs(q.action[0] / scale[0] - aim[0])
            assert off_heavy <= off_plain + 1e-4, f"crowd {seed}, agent {i}"
            compared += 1
            kept += off_heavy < off_plain - 1e-3
    assert compared >= 10 and kept >= 3, (compared, kept)


@pytest.mark.parametrize("compiled", [False, True], ids=["reference", "compiled"])
def test_with_no_room_no_agent_does_worse_than_braking_for_any_neighbour(make_policy, compiled):
    # With no_worse_than_braking: packed crowds (0.25 m between centres and more), half of
    # them backing off: wherever the half-planes leave no room (status relaxed), each
    # neighbour's half-plane in action
    # space is violated by the action at most as much as by braking hard (brake_action).
    from contextlib import nullcontext

    from rlorca.decision import brake_action, decide_crowd, reference_decision

    relaxed = 0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        n = 12
        states = np.column_stack([rng.uniform(0, 1.2, (n, 2)), rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n)])
        velocities = bicycle.heading_velocity(states)
        goals = rng.uniform(-4, 4, (n, 2))
        backing = rng.uniform(size=n) < 0.5
        params = DecisionParams(**dict(PARAMS.__dict__, no_worse_than_braking=True))
        with nullcontext() if compiled else reference_decision():
            batch = decide_crowd(states, velocities, goals, None, backing, policy=make_policy(seed), params=params)
        lo, hi = decision_box(states, goals, backing)
        brake = brake_action(states, lo, hi, BIKE, DT)
        for i in np.flatnonzero(batch.status == Status.RELAXED):
            relaxed += 1
            rows, rhs = batch.rows[i][batch.line_mask[i]], batch.rhs[i][batch.line_mask[i]]
            mine = rhs - rows @ (batch.actions[i] / BIKE.action_scale)
            braking = np.maximum(rhs - rows @ brake[i], 0.0)
            assert np.all(mine <= braking + 1e-9), f"crowd {seed}, agent {i}"
    assert relaxed >= 10, relaxed


@pytest.mark.parametrize("compiled", [False, True], ids=["reference", "compiled"])
def test_in_packed_crowds_every_agent_keeps_the_stopping_rule_or_brakes(make_policy, compiled):
    # DecisionParams.stopping_guard on packed crowds (0.25 m between centres and more, half of
    # them backing off), where many QPs leave no room (status relaxed): every agent that
    # decides with the QP, relaxed or not, takes an action that keeps the rule for all its
    # neighbours (stopping_path_blocked), or brakes as hard as it can (brake_action).
    from contextlib import nullcontext

    from rlorca.decision import brake_action, decide_crowd, reference_decision, stopping_path_blocked

    relaxed = braked = 0
    params = DecisionParams(**dict(PARAMS.__dict__, stopping_guard=True))
    for seed in range(12):
        rng = np.random.default_rng(seed)
        n = 12
        states = np.column_stack([rng.uniform(0, 1.2, (n, 2)), rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n)])
        velocities = bicycle.heading_velocity(states)
        goals = rng.uniform(-4, 4, (n, 2))
        backing = rng.uniform(size=n) < 0.5
        with nullcontext() if compiled else reference_decision():
            batch = decide_crowd(states, velocities, goals, None, backing, policy=make_policy(seed), params=params)
        lo, hi = decision_box(states, goals, backing)
        brake = brake_action(states, lo, hi, BIKE, DT) * BIKE.action_scale
        nbrs, real = np.maximum(batch.neighbours, 0), batch.neighbours >= 0
        keeps = ~stopping_path_blocked(states, batch.actions, states[nbrs, :2], velocities[nbrs], real,
                                       np.full(n, BIKE.radius), np.full(real.shape, BIKE.radius), BIKE, DT,
                                       params.safety_margin)
        brakes = np.all(np.abs(batch.actions - brake) <= 1e-12, axis=1)
        assert np.all(keeps | brakes), f"crowd {seed}: {np.flatnonzero(~(keeps | brakes))}"
        relaxed += int(np.sum(batch.status == Status.RELAXED))
        braked += int(np.sum(brakes & ~keeps))
    assert relaxed >= 10 and braked >= 10, (relaxed, braked)


def decision_box(states, goals, backing):
    from rlorca.decision import action_box

    return action_box(states, goals, np.zeros(len(states), bool), backing, BIKE, PARAMS, DT)


def test_the_stale_margin_is_what_a_neighbour_ahead_could_take_from_the_gap_by_stopping():
    from rlorca.decision import stale_margins

    v = np.array([0.8, 0.0])
    nbrs = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 2.0], [1.0, 1.0], [0.0, 0.0]])
    w = np.array([[0.8, 0.0], [0.5, 0.0], [1.0, 0.0], [0.0, 0.0], [0.8, 0.0], [0.8, 0.0], [0.8, 0.0], [0.8, 0.0]])
    # ahead and driving on alike, slower, faster; ahead and standing; behind; beside; at 45°; on top
    np.testing.assert_allclose(stale_margins([0.0, 0.0], v, nbrs, w, 0.25),
                               [0.2, 0.125, 0.2, 0.0, 0.0, 0.0, 0.2 / np.sqrt(2.0), 0.0], atol=1e-15)
    coming = stale_margins([0.0, 0.0], v, [[1.0, 0.0]], [[-0.8, 0.0]], 0.25)  # head on: stopping opens the gap
    np.testing.assert_array_equal(coming, [0.0])
    np.testing.assert_array_equal(stale_margins([0.0, 0.0], v, nbrs, w, 0.0), np.zeros(8))  # lockstep: none
    assert stale_margins([0.0, 0.0], v, np.zeros((0, 2)), np.zeros((0, 2)), 0.3).shape == (0,)


@pytest.mark.parametrize("speed, decel, age", [(1.0, 2.0, 0.25), (0.6, 2.0, 0.2), (0.5, 1.0, 0.1), (1.0, 4.0, 0.05)])
def test_it_is_what_a_leader_braking_to_a_stop_takes_from_the_gap_before_the_follower_knows(speed, decel, age):
    # The reason for the margin, in one dimension: a leader and its follower both at `speed`;
    # the leader brakes to a stop at `decel` from t = 0, the follower learns of it `age`
    # later and brakes alike. Stepped finely, the gap ends smaller than at the start by the
    # margin the follower's decision adds for data of that age.
    from rlorca.decision import stale_margins

    dt = 1e-5
    gap, v_lead, v_follow, t = 0.0, speed, speed, 0.0
    while v_follow > 0.0:
        v_lead_next = max(v_lead - decel * dt, 0.0)
        v_follow_next = max(v_follow - decel * dt, 0.0) if t >= age else v_follow
        gap += 0.5 * ((v_lead + v_lead_next) - (v_follow + v_follow_next)) * dt
        v_lead, v_follow, t = v_lead_next, v_follow_next, t + dt
    margin = stale_margins([0.0, 0.0], [speed, 0.0], [[1.0, 0.0]], [[speed, 0.0]], age)[0]
    assert -gap == pytest.approx(margin, abs=1e-4)


def test_the_stopping_guard_brakes_where_both_stopping_paths_do_not_fit_in_the_way():
    """DecisionParams.stopping_guard's rule by hand, dt 0.05 s, max_accel 2 m/s^2, radii 0.25
    m, margin 0.03 m: a bicycle at 1 m/s straight along +x (action: hold speed, straight
    wheels) has the stopping path 0.05 + 1.05^2 / 4 = 0.325625 m. A neighbour standing ahead
    could come 0.05^2 + 0.1 |0.1| / 4 = 0.005 m: blocked at 0.85 m (free way 0.32 m), not at
    0.9 m (0.37 m). One that drives off at 1 m/s (c = -1, c' = -0.9) could come no nearer than
    -0.05 + 0.0025 - 0.2025 = -0.25 m: blocked at 0.6 m (free 0.07 m), not at 0.9 m. One that
    drives at the agent at 1 m/s: 0.05 + 0.0025 + 0.3025 = 0.355 m, blocked at 1.2 m (free
    0.67 m), not at 1.3 m. 0.3 m to the side, standing: the discs touch 0.424 m on, blocked at
    0.75 m, not at 0.8 m. Beside the line, behind it, or with the agent at rest: never."""
    from rlorca.decision import stopping_path_blocked
    from rlorca.dynamics.bicycle import BicycleParams

    bike = BicycleParams()
    states = np.array([[0.0, 0.0, 0.0, 1.0]])
    hold = np.array([[0.0, 0.0]])
    radii, nbr_radii, mask = np.array([0.25]), np.array([[0.25]]), np.array([[True]])
    cases = [([0.85, 0.0], [0.0, 0.0], True), ([0.9, 0.0], [0.0, 0.0], False),
             ([0.6, 0.0], [1.0, 0.0], True), ([0.9, 0.0], [1.0, 0.0], False),
             ([1.2, 0.0], [-1.0, 0.0], True), ([1.3, 0.0], [-1.0, 0.0], False),
             ([0.75, 0.3], [0.0, 0.0], True), ([0.8, 0.3], [0.0, 0.0], False),
             ([0.9, 0.6], [0.0, 0.0], False), ([-0.9, 0.0], [-1.0, 0.0], False)]
    for where, velocity, blocked in cases:
        got = stopping_path_blocked(states, hold, np.array([[where]]), np.array([[velocity]]), mask, radii,
                                    nbr_radii, bike, 0.05, margin=0.03)
        assert bool(got[0]) is blocked, (where, velocity)
    assert not stopping_path_blocked(np.array([[0.0, 0.0, 0.0, 0.0]]), hold, np.array([[[0.6, 0.0]]]),
                                     np.zeros((1, 1, 2)), mask, radii, nbr_radii, bike, 0.05, margin=0.03)[0]


@pytest.mark.parametrize("seed", range(4))
def test_whatever_the_neighbour_does_in_the_step_both_braking_after_it_stop_apart(seed):
    """The guarantee behind the rule, stepped: an agent and a neighbour on one line at random
    speeds and gaps; whenever the agent's action passes the rule, the neighbour takes any
    action for that step (full throttle at the agent, braking, anything between), then both
    brake as hard as they can: they never touch (discs grown by the margin kept apart to
    rounding of the model's steps)."""
    from rlorca.decision import stopping_path_blocked

    rng = np.random.default_rng(seed)
    margin, dt, checked = 0.03, DT, 0
    for _ in range(400):
        v_i, v_j = rng.uniform(0.0, BIKE.max_speed), rng.uniform(0.0, BIKE.max_speed)
        gap = rng.uniform(0.0, 1.5)
        coming = rng.uniform() < 0.5  # the neighbour faces the agent, or drives away in front of it
        x_j = 2 * BIKE.radius + margin + gap
        me = np.array([[0.0, 0.0, 0.0, v_i]])
        them = np.array([[x_j, 0.0, np.pi if coming else 0.0, v_j]])
        action = np.array([[0.0, rng.uniform(-1.0, 1.0) * BIKE.max_accel]])
        w_j = bicycle.heading_velocity(them)
        if stopping_path_blocked(me, action, them[None, :, :2], w_j[None], np.ones((1, 1), bool),
                                 np.array([BIKE.radius]), np.array([[BIKE.radius]]), BIKE, dt, margin)[0]:
            continue
        checked += 1
        theirs = np.array([[0.0, rng.uniform(-1.0, 1.0) * BIKE.max_accel]])
        both = np.concatenate([me, them])
        closest = np.inf
        for tick in range(200):
            acts = np.concatenate([action, theirs]) if tick == 0 else np.stack(
                [np.zeros(2), -np.sign(both[:, 3]) * np.minimum(np.abs(both[:, 3]) / dt, BIKE.max_accel)], axis=1)
            both, _ = bicycle.step(both, acts, BIKE, dt)
            closest = min(closest, float(abs(both[1, 0] - both[0, 0])))
        assert closest >= 2 * BIKE.radius + margin - 1e-9, (v_i, v_j, gap, coming, action, theirs)
    assert checked > 100, checked


def test_with_the_stopping_guard_two_agents_head_on_without_constraints_never_touch():
    """The guarantee of DecisionParams.stopping_guard's rule: two agents that drive head-on at
    each other at full throttle, nothing but the rule between them (no half-planes), stop
    short of each other, their discs grown by the margin apart (without it they meet)."""
    from dataclasses import replace as _replace

    from rlorca import Simulator, load_policy, make_scenario

    scenario = make_scenario("swap", 2)
    params = _replace(DecisionParams(), stopping_guard=True)
    sim = Simulator(scenario, policy=load_policy(), params=params)
    closest = np.inf
    for _ in range(200):
        decision = sim.decide()
        from rlorca.decision import brake_action, stopping_path_blocked

        to_goal = sim.goals - sim.states[:, :2]
        heading_error = np.arctan2(to_goal[:, 1], to_goal[:, 0]) - sim.states[:, 2]
        actions = np.stack([np.clip(np.arctan2(np.sin(heading_error), np.cos(heading_error)), -0.5, 0.5),
                            np.full(2, 2.0)], axis=1)
        others = sim.states[::-1, None, :2]
        blocked = stopping_path_blocked(sim.states, actions, others, sim.velocities[::-1, None],
                                        np.ones((2, 1), dtype=bool), sim.fleet.radii, sim.fleet.radii[::-1, None],
                                        sim.bike, sim.dt, params.safety_margin)
        lo, hi = sim.bike.action_box(sim.states, sim.dt, np.zeros(2), np.full(2, sim.bike.max_speed))
        brake = brake_action(sim.states, lo, hi, sim.bike, sim.dt) * sim.bike.action_scale
        actions = np.where(blocked[:, None], brake, actions)
        sim.advance(actions, actions, decision.status, decision.backing)
        closest = min(closest, float(np.linalg.norm(sim.states[0, :2] - sim.states[1, :2])))
    # they close in to a hair of the margin (tick by tick, what is left shrinks) and never overlap
    keep = 2 * sim.bike.radius + params.safety_margin
    assert keep - 1e-9 < closest < keep + 0.01


@pytest.mark.parametrize("compiled", [False, True], ids=["reference", "compiled"])
def test_an_arrived_agent_brakes_hard_where_its_soft_park_would_not_fit_in_the_way(make_policy, compiled):
    """The park brake goes through the stopping guard, by hand (dt 0.05 s, max_accel 2 m/s^2,
    radii 0.25 m, margin 0.03 m): an arrived bicycle at 0.42 m/s along +x parking at
    park_decel 1 m/s^2 has the step's mean speed 0.395 m/s and the stopping path 0.395 * 0.05
    + 0.445^2 / 4 = 0.06925625 m; a neighbour standing ahead could come 0.005 m. So the soft
    stop is blocked with the neighbour 0.6 m ahead (free way 0.07 m < 0.07425625 m) and the
    agent brakes at max_accel (-2 m/s^2); at 0.61 m (free 0.08 m) it parks at -1 m/s^2. With
    the guard off, or for ``orca`` (no guard there), it parks at -1 m/s^2 either way."""
    from contextlib import nullcontext
    from dataclasses import replace as _replace

    from rlorca.decision import reference_decision

    params = _replace(DecisionParams(), safety_margin=0.03, stopping_guard=True)
    state, velocity, goal = np.array([0.0, 0.0, 0.0, 0.42]), np.array([0.42, 0.0]), np.array([-0.1, 0.1])
    cases = [(0.60, params, "rl-orca", -2.0), (0.61, params, "rl-orca", -1.0),
             (0.60, _replace(params, stopping_guard=False), "rl-orca", -1.0), (0.60, params, "orca", -1.0)]
    for ahead, p, method, accel in cases:
        with nullcontext() if compiled else reference_decision():
            d = decide(state, velocity, goal, np.array([[ahead, 0.0]]), np.zeros((1, 2)), True,
                       policy=make_policy(0), method=method, params=p)
        assert d.status == Status.ARRIVED
        np.testing.assert_allclose(d.action, [0.0, accel], rtol=0, atol=1e-12, err_msg=f"{ahead} {method}")
        np.testing.assert_allclose(d.combined, [0.0, -1.0], rtol=0, atol=1e-12)  # the park brake, before the guard


@pytest.mark.parametrize("compiled", [False, True], ids=["reference", "compiled"])
def test_an_agent_arriving_fast_beside_a_standing_one_stops_short_of_it(make_policy, compiled):
    """The tuning set's contact (random 60 at 3 diameters, seed 103, with the knots' detour:
    an agent that had just arrived parked at park_decel from 0.42 m/s into one standing
    beside its goal, 9 mm), in small: an arrived agent at 0.42 m/s, a neighbour standing
    0.58 m ahead (centres), stepped until it stands. Parking at 1 m/s^2 it travels 0.0885 m
    (eight steps at -1, one at -0.4), past the 0.08 m to contact: 8.5 mm into the other.
    Guarded, it brakes at max_accel (four steps at -2, one at -0.4), travels 0.0445 m and
    stands 0.0355 m clear, outside the 0.03 m margin."""
    from contextlib import nullcontext
    from dataclasses import replace as _replace

    from rlorca.decision import reference_decision

    params = _replace(DecisionParams(), safety_margin=0.03, stopping_guard=True)
    for guarded in (True, False):
        p = params if guarded else _replace(params, stopping_guard=False)
        state, neighbour, goal = np.array([0.0, 0.0, 0.0, 0.42]), np.array([0.58, 0.0]), np.array([-0.1, 0.1])
        velocity = np.array([0.42, 0.0])
        for _ in range(40):
            with nullcontext() if compiled else reference_decision():
                d = decide(state, velocity, goal, neighbour[None], np.zeros((1, 2)), True,
                           policy=make_policy(0), params=p)
            before = state[:2].copy()
            state = bicycle.step(state[None], d.action[None], BIKE, DT)[0][0]
            velocity = (state[:2] - before) / DT
        gap = float(np.linalg.norm(neighbour - state[:2])) - 2 * BIKE.radius
        assert state[3] == 0.0
        assert gap == pytest.approx(0.0355 if guarded else -0.0085, abs=1e-9)  # unguarded, the soft park touches

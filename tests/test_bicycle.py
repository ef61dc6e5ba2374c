"""The kinematic bicycle: answers checkable by hand, and the Jacobian against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.dynamics import bicycle
from rlorca.dynamics.bicycle import DT, BicycleParams

BIKE = BicycleParams()  # l_f = l_r = 0.15 m, max_speed 1 m/s, max_accel 2 m/s^2, max_steer 0.5 rad
FORWARD = BicycleParams(min_speed=0.0)  # a robot that cannot reverse


def drive(state, action, steps, params=BIKE, dt=DT):
    """Apply the same action for ``steps`` steps; return every state, (steps + 1, 4)."""
    states = [np.asarray(state, dtype=float)]
    for _ in range(steps):
        states.append(bicycle.step(states[-1], np.asarray(action, dtype=float), params, dt)[0])
    return np.array(states)


# -- straight runs ---------------------------------------------------------------------------


def test_one_metre_per_second_for_two_seconds_covers_two_metres():
    path = drive([0.0, 0.0, 0.0, 1.0], [0.0, 0.0], steps=40)  # 40 * 0.05 s = 2 s
    np.testing.assert_allclose(path[-1], [2.0, 0.0, 0.0, 1.0], rtol=0, atol=1e-12)


def test_straight_run_follows_the_heading():
    psi = 2.0  # [rad]
    path = drive([1.0, -1.0, psi, 0.5], [0.0, 0.0], steps=20)  # 0.5 m/s for 1 s
    np.testing.assert_allclose(path[-1, :2], [1.0 + 0.5 * math.cos(psi), -1.0 + 0.5 * math.sin(psi)], atol=1e-12)
    assert path[-1, 2] == psi


def test_step_returns_the_mean_velocity_of_the_step():
    state = np.array([0.3, 0.4, 0.7, 0.6])
    nxt, vel = bicycle.step(state, np.array([0.2, 1.0]), BIKE)
    np.testing.assert_allclose(vel, (nxt[:2] - state[:2]) / DT, rtol=0, atol=1e-13)


# -- constant-radius turns -------------------------------------------------------------------


@pytest.mark.parametrize("steer", [0.5, 0.3, -0.2, 1e-4])
def test_constant_radius_turn_stays_on_its_circle(steer):
    v, psi0 = 0.8, 0.4
    beta = math.atan(BIKE.l_r / (BIKE.l_f + BIKE.l_r) * math.tan(steer))
    radius = BIKE.l_r / math.sin(beta)  # signed: negative turns clockwise
    # The centre of the circle is `radius` to the left of the direction of travel psi + beta.
    centre = radius * np.array([-math.sin(psi0 + beta), math.cos(psi0 + beta)])
    steps = 200  # 10 s, several laps at the tight settings
    path = drive([0.0, 0.0, psi0, v], [steer, 0.0], steps)
    off_circle = np.abs(np.linalg.norm(path[:, :2] - centre, axis=1) - abs(radius))
    assert off_circle.max() < 1e-12 * max(1.0, abs(radius))
    t = steps * DT
    assert path[-1, 2] == pytest.approx(psi0 + v * t * math.sin(beta) / BIKE.l_r, abs=1e-11)
    np.testing.assert_allclose(path[:, 3], v, rtol=0, atol=0)


def test_turn_stays_on_its_circle_while_the_speed_changes():
    """Under a held steering angle the path is the same circle whatever the speed profile;
    the heading advances by (distance travelled) sin(beta) / l_r."""
    steer = 0.35
    beta = math.atan(0.5 * math.tan(steer))
    radius = BIKE.l_r / math.sin(beta)
    centre = radius * np.array([-math.sin(beta), math.cos(beta)])
    path = drive([0.0, 0.0, 0.0, 0.0], [steer, 1.0], steps=30)  # 0 -> 1 m/s in 1 s, then cruise
    off_circle = np.abs(np.linalg.norm(path[:, :2] - centre, axis=1) - radius)
    assert off_circle.max() < 1e-12
    distance = 0.5 * 1.0 * 1.0**2 + 1.0 * 0.5  # ramp for 1 s, then 0.5 s at 1 m/s
    assert path[-1, 2] == pytest.approx(distance * math.sin(beta) / BIKE.l_r, abs=1e-12)


# -- speed limits and braking ----------------------------------------------------------------


def test_speed_stays_within_zero_and_max_speed():
    at_top = drive([0.0, 0.0, 0.0, 1.0], [0.0, 2.0], steps=5)
    np.testing.assert_array_equal(at_top[:, 3], 1.0)
    np.testing.assert_allclose(at_top[-1, 0], 5 * DT, atol=1e-15)
    standing = drive([0.0, 0.0, 0.0, 0.0], [0.3, -2.0], steps=5, params=FORWARD)
    np.testing.assert_array_equal(standing, np.zeros((6, 4)))  # no reversing, no turning


def test_reversing_down_to_min_speed_backs_along_the_arc():
    # From rest at -2 m/s^2: -0.1 m/s after a step, -0.3 m/s (min_speed) from the third on.
    path = drive([0.0, 0.0, 0.0, 0.0], [0.0, -2.0], steps=20)
    np.testing.assert_allclose(path[1:4, 3], [-0.1, -0.2, -0.3], atol=1e-15)
    np.testing.assert_array_equal(path[4:, 3], -0.3)
    # 0.15 s ramping to -0.3 m/s (0.0225 m), then 0.85 s at -0.3 m/s: 0.2775 m backwards.
    assert path[-1, 0] == pytest.approx(-(0.5 * 0.3 * 0.15 + 0.3 * 0.85), abs=1e-12)
    # Steering left while reversing turns the heading right, on the same circle.
    turn = drive([0.0, 0.0, 0.0, -0.3], [0.3, 0.0], steps=20)
    beta = math.atan(0.5 * math.tan(0.3))
    assert turn[-1, 2] == pytest.approx(-0.3 * 1.0 * math.sin(beta) / 0.15, abs=1e-12)
    radius = 0.15 / math.sin(beta)
    centre = np.array([-radius * math.sin(beta), radius * math.cos(beta)])  # left of the velocity
    np.testing.assert_allclose(np.linalg.norm(turn[:, :2] - centre, axis=1), radius, atol=1e-12)


def test_reaching_top_speed_within_a_step():
    # 0.97 m/s at 2 m/s^2 reaches 1 m/s after 0.015 s, then cruises for 0.035 s.
    nxt, _ = bicycle.step(np.array([0.0, 0.0, 0.0, 0.97]), np.array([0.0, 2.0]), BIKE)
    assert nxt[0] == pytest.approx(0.5 * (0.97 + 1.0) * 0.015 + 1.0 * 0.035, abs=1e-15)
    assert nxt[3] == 1.0


@pytest.mark.parametrize("v, a", [(0.73, 2.0), (1.0, 2.0), (0.5, 0.7)])
def test_braking_stops_after_v_squared_over_two_a(v, a):
    path = drive([0.0, 0.0, 0.0, v], [0.0, -a], steps=40, params=FORWARD)
    assert path[-1, 0] == pytest.approx(v**2 / (2 * a), abs=1e-12)
    assert path[-1, 3] == 0.0
    stop_tick = math.ceil(v / a / DT - 1e-9)
    assert np.all(path[stop_tick:, 3] < 1e-12)  # 10 steps of -0.1 m/s leave 1e-16 of rounding
    assert np.all(path[stop_tick + 1 :, 3] == 0.0)
    assert np.all(path[:stop_tick, 3] > 0.0)


def test_actions_beyond_the_limits_are_clipped():
    state = np.array([0.0, 0.0, 0.0, 0.5])
    wild, _ = bicycle.step(state, np.array([10.0, 100.0]), BIKE)
    limit, _ = bicycle.step(state, np.array([BIKE.max_steer, BIKE.max_accel]), BIKE)
    np.testing.assert_array_equal(wild, limit)


def test_batched_step_equals_one_agent_at_a_time():
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.normal(size=(50, 2)), rng.uniform(-4, 4, 50), rng.uniform(0, 1, 50)])
    actions = np.column_stack([rng.uniform(-0.6, 0.6, 50), rng.uniform(-3, 3, 50)])
    nxt, vel = bicycle.step(states, actions, BIKE)
    for i in range(50):
        one_state, one_vel = bicycle.step(states[i], actions[i], BIKE)
        np.testing.assert_array_equal(nxt[i], one_state)
        np.testing.assert_array_equal(vel[i], one_vel)


def test_heading_velocity():
    np.testing.assert_allclose(bicycle.heading_velocity([1.0, 2.0, math.pi / 2, 0.5]), [0.0, 0.5], atol=1e-16)


# -- accel_bounds ----------------------------------------------------------------------------


def test_accel_bounds_keep_the_speed_in_range():
    speeds = np.array([0.0, 0.01, 0.05, 0.5, 0.95, 0.99, 1.0])
    states = np.column_stack([np.zeros((len(speeds), 3)), speeds])
    lo, hi = bicycle.accel_bounds(states, BIKE)
    assert np.all(lo <= hi)
    assert np.all(lo >= -BIKE.max_accel) and np.all(hi <= BIKE.max_accel)
    np.testing.assert_allclose(lo, [0.0, -0.2, -1.0, -2.0, -2.0, -2.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(hi, [2.0, 2.0, 2.0, 2.0, 1.0, 0.2, 0.0], atol=1e-12)
    for a in (lo, hi, 0.5 * (lo + hi)):
        end = speeds + a * DT
        assert np.all(end >= -1e-12) and np.all(end <= BIKE.max_speed + 1e-12)


# -- velocity_jacobian -----------------------------------------------------------------------


def finite_difference_jacobian(state, action, h=1e-6):
    """Central differences of the mean velocity that :func:`bicycle.step` returns."""
    cols = []
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        plus = bicycle.step(state, action + e, BIKE)[1]
        minus = bicycle.step(state, action - e, BIKE)[1]
        cols.append((plus - minus) / (2 * h))
    return np.stack(cols, axis=-1)


def random_inside(rng, n):
    """States and actions away from every clipping boundary."""
    margin = 0.05
    speeds = rng.uniform(0.1, 0.9, n)
    states = np.column_stack([rng.normal(size=(n, 2)), rng.uniform(-np.pi, np.pi, n), speeds])
    steer = rng.uniform(-BIKE.max_steer + margin, BIKE.max_steer - margin, n)
    lo, hi = bicycle.accel_bounds(states, BIKE)
    accel = rng.uniform(lo + margin, hi - margin)
    return states, np.column_stack([steer, accel])


def random_boundary(rng, n):
    """Speed ramps that end exactly at 0 or at max_speed, that saturate within the step, and
    straight wheels (where sin(h)/h needs its series)."""
    states, actions = random_inside(rng, n)
    v = states[:, 3]
    kind = np.arange(n) % 5
    states[kind == 0, 3] = rng.uniform(0.91, 0.99, np.sum(kind == 0))  # (1 - v) / dt < max_accel
    states[kind == 1, 3] = rng.uniform(0.01, 0.09, np.sum(kind == 1))
    v = states[:, 3]
    actions[kind == 0, 1] = (BIKE.max_speed - v[kind == 0]) / DT * 0.999999  # just below top
    actions[kind == 1, 1] = -v[kind == 1] / DT * 0.999999  # just short of stopping
    states[kind == 2, 3] = 0.98  # reaches top speed part-way through the step
    actions[kind == 2, 1] = rng.uniform(1.0, 1.9, np.sum(kind == 2))
    states[kind == 3, 3] = 0.03  # stops part-way through the step
    actions[kind == 3, 1] = rng.uniform(-1.9, -1.0, np.sum(kind == 3))
    actions[kind == 4, 0] = 0.0
    return states, actions


@pytest.mark.parametrize("sampler", [random_inside, random_boundary])
def test_velocity_jacobian_matches_finite_differences(sampler):
    rng = np.random.default_rng(7)
    states, actions = sampler(rng, 60)
    jac, offset = bicycle.velocity_jacobian(states, actions, BIKE)
    assert jac.shape == (60, 2, 2) and offset.shape == (60, 2)
    for i in range(60):
        expected = finite_difference_jacobian(states[i], actions[i])
        np.testing.assert_allclose(jac[i], expected, rtol=1e-6, atol=1e-7, err_msg=f"sample {i}")


def test_velocity_jacobian_is_exact_at_the_linearisation_point():
    rng = np.random.default_rng(8)
    states, actions = random_boundary(rng, 40)
    jac, offset = bicycle.velocity_jacobian(states, actions, BIKE)
    _, vel = bicycle.step(states, actions, BIKE)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", jac, actions) + offset, vel, atol=1e-12)


def test_velocity_jacobian_by_hand_on_a_straight_line():
    # Straight wheels at 1 m/s, heading +x, a = 0: one step covers s = v dt + a dt^2 / 2, so
    # d v_mean / d a = dt / 2 along x; steering turns the velocity by
    # d(beta + half_turn)/d delta = (l_r / L)(1 + v dt / (2 l_r)) radians per radian.
    jac, offset = bicycle.velocity_jacobian(np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 0.0]), BIKE)
    ratio = BIKE.l_r / BIKE.wheelbase
    # jac[i, j] = d v_i / d a_j
    np.testing.assert_allclose(jac, [[0.0, DT / 2], [ratio * (1 + DT / (2 * BIKE.l_r)), 0.0]], atol=1e-12)
    np.testing.assert_allclose(offset, [1.0, 0.0], atol=1e-12)


# -- parameters ------------------------------------------------------------------------------


@pytest.mark.parametrize("field, value", [("l_r", 0.0), ("radius", -1.0), ("max_speed", float("nan")),
                                          ("max_steer", 2.0)])
def test_bad_parameters_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        BicycleParams(**{field: value})


def test_derived_parameters():
    assert BIKE.max_slip == pytest.approx(math.atan(0.5 * math.tan(0.5)))
    assert BIKE.min_turn_radius == pytest.approx(0.15 / math.sin(BIKE.max_slip))
    np.testing.assert_array_equal(BIKE.action_scale, [0.5, 2.0])


def test_brake_stops_soonest_without_reversing():
    from rlorca.dynamics.bicycle import BicycleParams, brake

    params = BicycleParams()  # max_accel 2 m/s^2
    states = np.array([[0, 0, 0, 1.0], [0, 0, 0, 0.05], [0, 0, 0, -0.3], [0, 0, 0, 0.0]])
    # 1 m/s needs -20 m/s^2 to stop in one 0.05 s step: limited to -2; 0.05 m/s stops in one.
    assert brake(states, params, 0.05).tolist() == [[0, -2.0], [0, -1.0], [0, 2.0], [0, 0.0]]
    assert brake(states[0], params, 0.05).shape == (2,)


def test_one_vehicle_in_floats_steps_as_the_array_step_does():
    """bicycle.step_one (an agent's roll-forward) against bicycle.step, on random robots,
    states and actions: speeds beyond the bounds, actions clipped, ramps that reach top speed
    or a standstill within the step, straight wheels (the sinc's limit)."""
    rng = np.random.default_rng(19)
    for _ in range(400):
        params = BicycleParams(l_f=rng.uniform(0.05, 0.5), l_r=rng.uniform(0.05, 0.5),
                               max_speed=rng.uniform(0.3, 3.0), min_speed=rng.choice([0.0, -rng.uniform(0.1, 1.0)]),
                               max_steer=rng.uniform(0.1, 0.9), max_accel=rng.uniform(0.5, 5.0))
        state = np.array([*rng.uniform(-50, 50, 2), rng.uniform(-4, 4), rng.uniform(-1.5, 1.5) * params.max_speed])
        action = rng.uniform(-1.5, 1.5, 2) * [params.max_steer, params.max_accel]
        if rng.random() < 0.2:
            action[0] = 0.0
        dt = rng.choice([DT, rng.uniform(0.01, 0.2)])
        want_state, want_vel = bicycle.step(state, action, params, dt)
        got_state, got_vel = params.step_one(tuple(state), tuple(action), dt)
        np.testing.assert_allclose(got_state, want_state, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got_vel, want_vel, rtol=1e-12, atol=1e-11)

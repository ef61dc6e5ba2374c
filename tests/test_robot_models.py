"""The robot models of rlorca.dynamics: answers checkable by hand, the velocity Jacobian
against finite differences of each model's step, validation, fleets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.dynamics import MODELS, DoubleIntegratorParams, UnicycleParams, heading_velocity, make_model
from rlorca.dynamics.bicycle import DT
from rlorca.dynamics.fleet import Fleet, fleet_models, parse_dynamics, parse_radius

UNI = UnicycleParams()  # 1 m/s, 2 rad/s, 2 m/s^2
DI = DoubleIntegratorParams()  # 1 m/s, 2 m/s^2


def drive(model, state, action, steps):
    states = [np.asarray(state, dtype=float)]
    for _ in range(steps):
        states.append(model.step(states[-1], np.asarray(action, dtype=float), DT)[0])
    return np.array(states)


# -- the unicycle ----------------------------------------------------------------------------


def test_a_unicycle_turns_on_the_spot():
    path = drive(UNI, [1.0, 2.0, 0.0, 0.0], [1.0, 0.0], steps=20)  # 1 rad/s for 1 s, standing
    np.testing.assert_allclose(path[-1], [1.0, 2.0, 1.0, 0.0], atol=1e-12)


def test_a_unicycle_at_constant_speed_and_yaw_rate_stays_on_its_circle():
    v, omega = 0.8, 1.6  # radius v / omega = 0.5 m, to the left
    path = drive(UNI, [0.0, 0.0, 0.0, v], [omega, 0.0], steps=200)
    centre = np.array([0.0, 0.5])
    assert np.abs(np.linalg.norm(path[:, :2] - centre, axis=1) - 0.5).max() < 1e-12
    assert path[-1, 2] == pytest.approx(omega * 200 * DT, abs=1e-12)


def test_a_unicycle_covers_two_metres_in_two_seconds_at_one_metre_per_second():
    path = drive(UNI, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0], steps=40)
    np.testing.assert_allclose(path[-1], [2.0, 0.0, 0.0, 1.0], atol=1e-12)


def test_the_unicycle_clips_its_yaw_rate_and_speed():
    nxt, _ = UNI.step(np.array([0.0, 0.0, 0.0, 0.95]), np.array([10.0, 10.0]), DT)
    assert nxt[2] == pytest.approx(UNI.max_yaw_rate * DT)
    assert nxt[3] == UNI.max_speed


# -- the double integrator ---------------------------------------------------------------------


def test_a_double_integrator_from_rest_accelerates_in_any_direction_and_faces_its_motion():
    # at rest facing +x, accelerate sideways (+y): it moves along +y and its heading turns there
    nxt, vel = DI.step(np.array([0.0, 0.0, 0.0, 0.0]), np.array([2.0, 0.0]), DT)
    np.testing.assert_allclose(nxt, [0.0, 0.5 * 2.0 * DT**2, math.pi / 2, 2.0 * DT], atol=1e-15)
    np.testing.assert_allclose(vel, [0.0, 0.5 * 2.0 * DT], atol=1e-15)


def test_a_double_integrator_bounds_the_acceleration_in_norm_and_the_speed():
    nxt, _ = DI.step(np.array([0.0, 0.0, 0.0, 0.0]), np.array([2.0, 2.0]), DT)  # |a| = 2.83 > 2
    assert nxt[3] == pytest.approx(DI.max_accel * DT, abs=1e-15)
    assert nxt[2] == pytest.approx(math.pi / 4)
    fast, _ = DI.step(np.array([0.0, 0.0, 0.3, 1.0]), np.array([0.0, 2.0]), DT)
    assert fast[3] == pytest.approx(DI.max_speed)


def test_a_double_integrator_keeps_its_heading_when_it_stops():
    state = np.array([0.0, 0.0, 0.7, 0.5])
    for _ in range(10):  # brakes at 2 m/s^2: stands after 0.25 s, 0.0625 m on
        state = DI.step(state, DI.brake(state, DT), DT)[0]
    assert state[3] == 0.0 and state[2] == pytest.approx(0.7)
    np.testing.assert_allclose(state[:2], 0.0625 * np.array([math.cos(0.7), math.sin(0.7)]), atol=1e-12)


def test_braking_a_double_integrator_through_standstill_turns_its_heading_round():
    nxt, _ = DI.step(np.array([0.0, 0.0, 0.0, 0.05]), np.array([0.0, -2.0]), DT)  # 0.05 - 0.1 = -0.05 m/s
    assert nxt[3] == pytest.approx(0.05) and abs(nxt[2]) == pytest.approx(math.pi)


def test_the_double_integrators_action_box_is_the_largest_square_inside_its_disc():
    # Every action the decision may choose is applied as chosen: a corner of the box has norm
    # max_accel exactly, and the step does not scale it back.
    states = np.array([[0.0, 0.0, 0.4, v] for v in (0.0, 0.3, 1.0)])
    lo, hi = DI.action_box(states, DT)
    np.testing.assert_allclose(hi[:, 0], 1 / math.sqrt(2)) and np.testing.assert_allclose(lo[:, 0], -1 / math.sqrt(2))
    assert np.all(hi[:, 1] <= 1 / math.sqrt(2) + 1e-15) and np.all(lo[:, 1] >= -1 / math.sqrt(2) - 1e-15)
    assert hi[2, 1] == 0.0 and lo[0, 1] == 0.0  # at top speed no faster; at rest no braking below 0
    corner = np.array([hi[1, 0], lo[1, 1]]) * DI.action_scale  # (1.41, -1.41) m/s^2 at 0.3 m/s
    assert math.hypot(*corner) == pytest.approx(DI.max_accel)
    _, velocity = DI.step(states[1], corner, DT)
    psi = states[1, 2]
    expected = 0.3 * np.array([math.cos(psi), math.sin(psi)]) + 0.5 * DT * (
        corner[0] * np.array([-math.sin(psi), math.cos(psi)]) + corner[1] * np.array([math.cos(psi), math.sin(psi)]))
    np.testing.assert_allclose(velocity, expected, atol=1e-15)


def test_the_double_integrators_linearisation_at_top_speed_sees_braking():
    # At 1 m/s, pushing sideways at the box's limit: the speed clip binds, and its own
    # derivative would say that braking changes nothing. The Jacobian keeps the slope below
    # the limit: braking by 1.41 m/s^2 slows the mean velocity along the motion by
    # 0.5 * 0.05 * 1.41 = 0.035 m/s, and the linear prediction is within the clip's sliver,
    # (dt a_lat)^2 / (4 v_max) = 1.25 mm/s, of the step for every action in the box.
    state = np.array([0.0, 0.0, 0.0, 1.0])  # moving along +x at top speed
    lo, hi = DI.action_box(state[None], DT)
    start = np.array([hi[0, 0], hi[0, 1]]) * DI.action_scale  # sideways 1.41, along 0
    jac, offset = DI.velocity_jacobian(state, start, DT)
    np.testing.assert_allclose(jac, 0.5 * DT * np.array([[0.0, 1.0], [1.0, 0.0]]), atol=1e-15)
    np.testing.assert_allclose(jac @ start + offset, DI.step(state, start, DT)[1], atol=1e-15)
    grid = np.stack(np.meshgrid(np.linspace(lo[0, 0], hi[0, 0], 21), np.linspace(lo[0, 1], hi[0, 1], 21)),
                    axis=-1).reshape(-1, 2) * DI.action_scale
    predicted = grid @ jac.T + offset
    actual = DI.step(np.broadcast_to(state, (len(grid), 4)), grid, DT)[1]
    assert np.abs(predicted - actual).max() <= (DT * DI.max_accel / math.sqrt(2)) ** 2 / (4 * DI.max_speed) + 1e-12
    braking = start + np.array([0.0, lo[0, 1] * DI.action_scale[1]])  # and braking as hard as the box allows
    assert (jac @ (braking - start))[0] == pytest.approx(-0.5 * DT * DI.max_accel / math.sqrt(2), abs=1e-15)


# -- every model -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(MODELS))
def test_the_velocity_jacobian_matches_finite_differences_of_the_step(name):
    model = MODELS[name]()
    rng = np.random.default_rng(3)
    n = 3000
    states = np.stack([rng.normal(size=n), rng.normal(size=n), rng.uniform(-3, 3, n),
                       rng.uniform(model.min_speed, model.max_speed, n)], axis=1)
    actions = rng.uniform(-0.98, 0.98, (n, 2)) * model.action_scale  # inside the bounds: smooth there
    jac, offset = model.velocity_jacobian(states, actions, DT)
    _, velocity = model.step(states, actions, DT)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", jac, actions) + offset, velocity, atol=1e-12)
    h = 1e-6 * model.action_scale
    for col in range(2):
        step = np.zeros(2)
        step[col] = h[col]
        fd = (model.step(states, actions + step, DT)[1] - model.step(states, actions - step, DT)[1]) / (2 * h[col])
        # away from the kinks (the speed reaching a bound within the step), where the derivative jumps
        smooth = np.abs(fd - jac[:, :, col]).max(axis=1) < 1e-4
        assert smooth.mean() > 0.95, (name, col, smooth.mean())
        np.testing.assert_allclose(jac[smooth, :, col], fd[smooth], atol=2e-6)


@pytest.mark.parametrize("name", list(MODELS))
def test_the_step_returns_the_mean_velocity_and_the_first_velocity_is_along_the_heading(name):
    model = MODELS[name]()
    state = np.array([0.3, 0.4, 0.7, 0.6])
    nxt, vel = model.step(state, 0.5 * model.action_scale, DT)
    np.testing.assert_allclose(vel, (nxt[:2] - state[:2]) / DT, atol=1e-13)
    np.testing.assert_allclose(heading_velocity(state), [0.6 * math.cos(0.7), 0.6 * math.sin(0.7)])


@pytest.mark.parametrize("name", list(MODELS))
def test_parking_and_braking_stop_the_robot(name):
    model = MODELS[name]()
    state = np.array([[0.0, 0.0, 0.3, 0.8]])
    lo, hi = model.action_box(state, DT)
    for _ in range(20):
        state = model.step(state, model.park(state, 1.0, lo, hi, DT), DT)[0]
    assert state[0, 3] == pytest.approx(0.0, abs=1e-12)
    state = np.array([[0.0, 0.0, 0.3, 0.8]])
    for _ in range(8):
        state = model.step(state, model.brake(state, DT), DT)[0]
    assert state[0, 3] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name", list(MODELS))
def test_tracking_reaches_a_desired_velocity(name):
    model = MODELS[name]()
    state = np.array([[0.0, 0.0, 0.0, 0.0]])
    desired = np.array([[0.0, 0.6]])  # 0.6 m/s along +y, 90 degrees off the heading
    for _ in range(100):
        state, vel = model.step(state, model.track(state, desired, DT), DT)
    np.testing.assert_allclose(vel, desired, atol=0.02)


@pytest.mark.parametrize("name,field,value", [("unicycle", "max_yaw_rate", 0.0), ("unicycle", "radius", -0.1),
                                              ("unicycle", "min_speed", 0.2), ("double-integrator", "max_accel", float("nan")),
                                              ("double-integrator", "radius", 0.0)])
def test_parameters_are_validated_with_a_message_naming_them(name, field, value):
    with pytest.raises(ValueError, match=field):
        make_model(name, **{field: value})


def test_an_unknown_model_or_parameter_names_the_known_ones():
    with pytest.raises(ValueError, match="bicycle, unicycle, double-integrator"):
        make_model("hovercraft")
    with pytest.raises(ValueError, match="max_yaw_rate"):
        make_model("unicycle", max_steer=0.4)


# -- fleets ------------------------------------------------------------------------------------


def test_mix_takes_the_models_in_turn_and_a_radius_range_is_drawn_from_the_seed():
    models = fleet_models(7, "mix", (0.2, 0.4), seed=3)
    assert [m.name for m in models] == ["bicycle", "unicycle", "double-integrator"] * 2 + ["bicycle"]
    radii = [m.radius for m in models]
    assert all(0.2 <= r <= 0.4 for r in radii) and len(set(radii)) == 7
    assert [m.radius for m in fleet_models(7, "mix", (0.2, 0.4), seed=3)] == radii
    assert [m.radius for m in fleet_models(7, "mix", (0.2, 0.4), seed=4)] != radii
    assert {m.radius for m in fleet_models(4, "unicycle", (0.3, 0.3))} == {0.3}
    assert {m.radius for m in fleet_models(4, "unicycle")} == {0.25}


def test_a_fleet_steps_each_agent_with_its_own_model():
    models = fleet_models(6, "mix", (0.2, 0.4), seed=1)
    fleet = Fleet(models)
    assert len(fleet.groups) == 3 and fleet.single is None
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.normal(size=(6, 2)), rng.uniform(-3, 3, 6), rng.uniform(0, 1, 6)])
    actions = rng.uniform(-1, 1, (6, 2))
    nxt, vel = fleet.step(states, actions, DT)
    for i, m in enumerate(models):
        one, v = m.step(states[i], actions[i], DT)
        np.testing.assert_array_equal(nxt[i], one)
        np.testing.assert_array_equal(vel[i], v)
    np.testing.assert_array_equal(fleet.radii, [m.radius for m in models])


@pytest.mark.parametrize("text", ["0", "-0.2", "abc", "0.4:0.2", "0.2:0.3:0.4", "nan", "inf", ""])
def test_a_bad_radius_says_what_was_expected(text):
    with pytest.raises(ValueError, match="radius"):
        parse_radius(text)


def test_radius_and_dynamics_parse():
    assert parse_radius("0.3") == (0.3, 0.3) and parse_radius("0.2:0.4") == (0.2, 0.4)
    assert parse_dynamics("mix") == "mix"
    with pytest.raises(ValueError, match="mix"):
        parse_dynamics("tank")


# -- applying an action to the robot as it is (the realtime world) ---------------------------


def test_forward_only_stops_a_robot_that_an_out_of_date_brake_would_reverse():
    """A full brake (-2 m/s^2) decided for a robot the agent believed moving, applied to one
    at 0.02 m/s: raised to -0.4 m/s^2, which stops it in the 0.05 s step (0.02 / 0.05), for
    every model; the robot ends at speed 0, not backwards. A backing-off agent's is kept."""
    from rlorca.dynamics import BicycleParams

    for model in (BicycleParams(), UNI, DI):
        fleet = Fleet.uniform(model, 2)
        states = np.array([[0.0, 0.0, 0.3, 0.02], [2.0, 0.0, 0.3, 0.02]])
        brake = np.array([[0.0, -2.0], [0.0, -2.0]])
        applied = fleet.forward_only(states, brake, DT, backing=np.array([False, True]))
        assert applied[0] == pytest.approx([0.0, -0.4]), model
        np.testing.assert_array_equal(applied[1], brake[1])  # backing off: reversing is meant
        after, _ = fleet.step(states, applied, DT)
        assert after[0, 3] == pytest.approx(0.0, abs=1e-12), model
        if model.min_speed < 0:  # the double integrator's speed is a norm: it cannot go below 0
            assert after[1, 3] < 0.0, model


def test_forward_only_passes_an_action_inside_its_box_unchanged():
    """Actions decided for the robot's own state (inside the box with floor 0) come out bit for
    bit, in a mixed fleet at random states."""
    from rlorca.dynamics import BicycleParams

    rng = np.random.default_rng(3)
    models = [BicycleParams(), UNI, DI] * 10
    fleet = Fleet(models)
    states = np.column_stack([rng.uniform(-5, 5, (30, 2)), rng.uniform(-3, 3, 30), rng.uniform(0, 1, 30)])
    actions = np.empty((30, 2))
    for model, idx in fleet.groups:
        lo, hi = model.action_box(states[idx], DT, floor=0.0)
        actions[idx] = rng.uniform(lo, hi) * model.action_scale
    applied = fleet.forward_only(states, actions, DT, backing=np.zeros(30, dtype=bool))
    np.testing.assert_array_equal(applied, actions)


def test_the_model_names_spelled_out_for_the_argument_parsers_are_the_models():
    # The parsers register without importing rlorca, so they spell the names out; a new
    # model in MODELS must be added there too (docs/algorithm.md, "Adding a robot model").
    from swarm.commands.train import DYNAMICS
    from swarm.options import DYNAMICS_NAMES
    from swarm.scenario_file import DYNAMICS as FILE_DYNAMICS

    assert DYNAMICS == FILE_DYNAMICS == tuple(MODELS)
    assert DYNAMICS_NAMES == (*MODELS, "mix")

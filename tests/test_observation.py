"""The two-agent observation in the agent's own frame."""

from __future__ import annotations

import math

import numpy as np

from rlorca.observation import OBS_NAMES, OBS_SIZE, absent_neighbour, observe


def test_rotation_by_hand():
    # Agent at (1, 2) heading north (pi/2): its local x is world +y, its local y world -x.
    state = np.array([1.0, 2.0, math.pi / 2, 0.5])
    obs = observe(
        state, np.array([0.0, 0.5]), np.array([1.0, 5.0]),  # goal 3 m to the north
        np.array([[2.0, 2.0]]), np.array([[1.0, 0.0]]),  # neighbour 1 m east, driving east
    )
    assert obs.shape == (1, OBS_SIZE) and len(OBS_NAMES) == OBS_SIZE
    got = dict(zip(OBS_NAMES, obs[0]))
    expected = {"goal_x": 3.0, "goal_y": 0.0, "vel_x": 0.5, "vel_y": 0.0,
                "nbr_x": 0.0, "nbr_y": -1.0, "nbr_vx": 0.0, "nbr_vy": -1.0}
    for name, value in expected.items():
        assert abs(got[name] - value) < 1e-15, f"{name}: {got[name]} != {value}"


def test_frame_is_invariant_under_a_rigid_motion():
    rng = np.random.default_rng(0)
    state, vel, goal = np.array([0.3, -0.2, 0.4, 0.7]), rng.normal(size=2), rng.normal(size=2)
    nbr_pos, nbr_vel = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    angle, shift = 1.1, np.array([5.0, -3.0])
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    moved = np.r_[rot @ state[:2] + shift, state[2] + angle, state[3]]
    a = observe(state, vel, goal, nbr_pos, nbr_vel)
    b = observe(moved, rot @ vel, rot @ goal + shift, nbr_pos @ rot.T + shift, nbr_vel @ rot.T)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_batched_observation_equals_one_agent_at_a_time():
    rng = np.random.default_rng(1)
    n, k = 6, 4
    states = np.column_stack([rng.normal(size=(n, 2)), rng.uniform(-3, 3, n), rng.uniform(0, 1, n)])
    vel, goals = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    nbr_pos, nbr_vel = rng.normal(size=(n, k, 2)), rng.normal(size=(n, k, 2))
    batch = observe(states, vel, goals, nbr_pos, nbr_vel)
    assert batch.shape == (n, k, OBS_SIZE)
    for i in range(n):
        np.testing.assert_array_equal(batch[i], observe(states[i], vel[i], goals[i], nbr_pos[i], nbr_vel[i]))


def test_absent_neighbour_stands_straight_behind_at_the_edge_of_range():
    state = np.array([1.0, 1.0, math.pi / 2, 0.8])
    pos, vel = absent_neighbour(state, sensing_range=5.0)
    np.testing.assert_allclose(pos, [1.0, -4.0], atol=1e-15)
    np.testing.assert_array_equal(vel, [0.0, 0.0])
    obs = observe(state, np.zeros(2), np.zeros(2), pos[None], vel[None])
    np.testing.assert_allclose(obs[0, 4:], [-5.0, 0.0, 0.0, 0.0], atol=1e-15)

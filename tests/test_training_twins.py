"""The torch twins agree with the numpy originals: policy, bicycle, observation."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # two cores shared with other jobs: OpenMP threads would spin

from rlorca import observation  # noqa: E402
from rlorca.dynamics import bicycle  # noqa: E402
from rlorca.dynamics.bicycle import BicycleParams  # noqa: E402
from rlorca.policy import Policy, num_params  # noqa: E402
from rlorca.training import torch_bicycle, torch_observation  # noqa: E402
from rlorca.training.problem import ProblemParams, pair_observations  # noqa: E402
from rlorca.training.rollout import pair_observations as torch_pair_observations  # noqa: E402
from rlorca.training.torch_policy import PolicyBatch  # noqa: E402

BIKE = BicycleParams()


def random_states(rng, n):
    return np.column_stack([
        rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-np.pi, np.pi, n),
        rng.uniform(0, BIKE.max_speed, n),
    ])


def random_obs(rng, shape):
    obs = rng.normal(size=shape + (8,)) * np.array([6, 6, 1, 1, 4, 4, 1, 1])
    obs[..., 0, :2] *= 10  # far goals, to exercise goal_clip
    return obs


# float64 is the twin proper; float32 (the population's fast rollouts) rounds the weights and
# inputs, an error that grows with the weights: 1e-6 holds at the scale of trained weights
# (rms ~0.4), not at N(0, 1).
@pytest.mark.parametrize("dtype, weight_scale, tol", [(torch.float64, 1.0, 1e-12), (torch.float32, 0.4, 1e-6)])
def test_policy_forward_matches_numpy(dtype, weight_scale, tol):
    rng = np.random.default_rng(1)
    problem = ProblemParams()
    thetas = rng.normal(size=(3, num_params())) * weight_scale
    obs = random_obs(rng, (3, 200))
    batch = PolicyBatch(torch.as_tensor(thetas, dtype=dtype), problem.obs_scale, problem.goal_clip)
    got = batch(torch.as_tensor(obs, dtype=dtype)).double().numpy()
    for p in range(3):
        policy = Policy.from_flat(thetas[p], problem.obs_scale, problem.goal_clip)
        want = policy(obs[p])
        assert want.shape == (200, 2)
        assert np.max(np.abs(got[p] - want)) <= tol


def test_policy_batch_from_policy_is_the_policy():
    rng = np.random.default_rng(2)
    policy = Policy.from_flat(rng.normal(size=num_params()), np.ones(8) * 2.0, 3.0)
    obs = random_obs(rng, (1, 50))
    got = PolicyBatch.from_policy(policy)(torch.as_tensor(obs)).numpy()[0]
    np.testing.assert_allclose(got, policy(obs[0]), atol=1e-12)


def test_bicycle_step_matches_numpy():
    rng = np.random.default_rng(3)
    n = 2000
    states = random_states(rng, n)
    states[:100, 3] = BIKE.max_speed  # at top speed, accelerating: the ramp is clipped
    states[100:200, 3] = 0.0  # standing, braking: clipped at 0
    actions = np.column_stack([rng.uniform(-0.7, 0.7, n), rng.uniform(-3, 3, n)])
    actions[200:300, 0] = 0.0  # straight wheels: the sinc limit
    want_s, want_v = bicycle.step(states, actions, BIKE)
    got_s, got_v = torch_bicycle.step(torch.as_tensor(states), torch.as_tensor(actions), BIKE)
    np.testing.assert_allclose(got_s.numpy(), want_s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_v.numpy(), want_v, rtol=0, atol=1e-11)


def test_bicycle_helpers_match_numpy():
    rng = np.random.default_rng(4)
    states = random_states(rng, 500)
    np.testing.assert_allclose(
        torch_bicycle.heading_velocity(torch.as_tensor(states)).numpy(), bicycle.heading_velocity(states), atol=1e-15
    )
    lo, hi = bicycle.accel_bounds(states, BIKE)
    t_lo, t_hi = torch_bicycle.accel_bounds(torch.as_tensor(states), BIKE)
    np.testing.assert_allclose(t_lo.numpy(), lo, atol=1e-12)
    np.testing.assert_allclose(t_hi.numpy(), hi, atol=1e-12)


def test_straight_run_by_hand():
    # 1 m/s for one 0.05 s step with straight wheels is 5 cm along the heading.
    state = torch.tensor([[0.0, 0.0, np.pi / 2, 1.0]], dtype=torch.float64)
    nxt, vel = torch_bicycle.step(state, torch.zeros(1, 2, dtype=torch.float64), BIKE)
    np.testing.assert_allclose(nxt.numpy(), [[0.0, 0.05, np.pi / 2, 1.0]], atol=1e-15)
    np.testing.assert_allclose(vel.numpy(), [[0.0, 1.0]], atol=1e-14)


def test_observation_matches_numpy():
    rng = np.random.default_rng(5)
    n, k = 300, 3
    states = random_states(rng, n)
    vel, goals = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)) * 5
    nbr_pos, nbr_vel = rng.normal(size=(n, k, 2)) * 4, rng.normal(size=(n, k, 2))
    want = observation.observe(states, vel, goals, nbr_pos, nbr_vel)
    t = [torch.as_tensor(a) for a in (states, vel, goals, nbr_pos, nbr_vel)]
    np.testing.assert_allclose(torch_observation.observe(*t).numpy(), want, atol=1e-12)
    ghost = observation.absent_neighbour(states, 5.0)
    t_ghost = torch_observation.absent_neighbour(t[0], 5.0)
    for a, b in zip(t_ghost, ghost):
        np.testing.assert_allclose(a.numpy(), b, atol=1e-12)


def test_pair_observations_match_numpy_in_and_out_of_range():
    rng = np.random.default_rng(6)
    states = random_states(rng, 400).reshape(200, 2, 4) * np.array([1.5, 1.5, 1, 1])  # some > 5 m apart
    vel, goals = rng.normal(size=(200, 2, 2)), rng.normal(size=(200, 2, 2)) * 5
    gaps = np.linalg.norm(states[:, 0, :2] - states[:, 1, :2], axis=1)
    assert (gaps > 5).any() and (gaps < 5).any()
    want = pair_observations(states, vel, goals, 5.0)
    got = torch_pair_observations(*(torch.as_tensor(a) for a in (states, vel, goals)), 5.0).numpy()
    np.testing.assert_allclose(got, want, atol=1e-12)
    far = gaps > 5
    np.testing.assert_allclose(want[far][:, :, 4:6], np.tile([-5.0, 0.0], (far.sum(), 2, 1)), atol=1e-12)


def test_preprocess_on_parts_is_preprocess():
    rng = np.random.default_rng(7)
    problem = ProblemParams()
    batch = PolicyBatch(torch.zeros(1, num_params(), dtype=torch.float64), problem.obs_scale, problem.goal_clip)
    obs = torch.as_tensor(random_obs(rng, (1, 100)))
    parts = batch.preprocess_parts(list(obs.unbind(-1)))
    np.testing.assert_allclose(torch.stack(parts, -1).numpy(), batch.preprocess(obs).numpy(), atol=1e-15)

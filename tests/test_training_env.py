"""The Gymnasium view of the two-agent problem."""

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from rlorca.policy import Policy, num_params  # noqa: E402
from rlorca.training.env import TwoAgentEnv  # noqa: E402
from rlorca.training.problem import PairEpisode, ProblemParams  # noqa: E402

PROBLEM = ProblemParams(episode_time=4.0)


def some_policy(seed=0, scale=0.4):
    rng = np.random.default_rng(seed)
    return Policy.from_flat(rng.normal(size=num_params()) * scale, PROBLEM.obs_scale, PROBLEM.goal_clip)


@pytest.mark.filterwarnings("error")
def test_env_passes_the_gymnasium_checker():
    env = TwoAgentEnv(some_policy(), PROBLEM)
    check_env(env, skip_render_check=True)


@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value")  # the raw goal is unbounded
def test_raw_observation_env_passes_the_checker():
    env = TwoAgentEnv(some_policy(), PROBLEM, scaled=False)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    np.testing.assert_allclose(obs, env.episode.observations()[0].astype(np.float32))


def test_scaled_observations_stay_in_the_box():
    env = TwoAgentEnv(some_policy(4), ProblemParams(episode_time=10.0))
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            assert env.observation_space.contains(obs)
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated


def test_self_play_with_a_function():
    seen = []

    def same_function(obs):  # the learner's own action function drives agent 1 (self-play)
        seen.append(obs)
        return np.array([0.0, 1.0])

    env = TwoAgentEnv(same_function, PROBLEM)
    obs, info = env.reset(seed=3)
    assert obs.shape == (8,) and obs.dtype == np.float32 and info["time"] == 0.0
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert np.isfinite(reward) and info["time"] == pytest.approx(0.05)
    assert len(seen) == 1 and env.observation_space.contains(seen[0])  # agent 1 got the scaled view
    assert env.episode.states[1, 3] > 0  # and accelerated as told


def test_env_return_is_the_reference_return():
    """Agent 0's return in the env equals its PairEpisode return, whether the episode ends by
    a collision, an arrival or the time limit."""
    policy = some_policy(2)
    # 1: head-on crash; 2: a lone arrival; 3: standing until the time is up
    cases = [
        (np.array([[0.0, 0.0, 0.0, 1.0], [2.05, 0.0, np.pi, 1.0]]), np.array([[4.0, 0.0], [-1.95, 0.0]])),
        (np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 8.0, 0.0, 0.0]]), np.array([[1.5, 0.0], [3.0, 8.0]])),
        (np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 8.0, 0.0, 0.0]]), np.array([[-3.0, 0.0], [3.0, 8.0]])),
    ]
    straight = lambda obs: np.zeros(2)  # noqa: E731
    for starts, goals in cases:
        env = TwoAgentEnv(straight, PROBLEM)
        env.reset(seed=0, options={"starts": starts, "goals": goals})
        total, done, steps = 0.0, False, 0
        while not done:
            _, reward, terminated, truncated, info = env.step(np.zeros(2))
            total += reward
            done = terminated or truncated
            steps += 1
        ref = PairEpisode(starts, goals, PROBLEM)
        while not ref.time_up:
            ref.step(np.zeros((2, 2)))
        assert total == pytest.approx(ref.returns[0], abs=1e-9)
    assert info["arrived"] is False and truncated  # the last case ran out of time
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2))
    del policy


def test_policy_opponent_and_seeded_resets():
    env = TwoAgentEnv(some_policy(3), PROBLEM)
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(TypeError):
        TwoAgentEnv("not a policy", PROBLEM)

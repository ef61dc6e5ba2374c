"""The two-agent training problem as a Gymnasium environment, for the usual RL libraries.

Single-agent view of :class:`rlorca.training.problem.PairEpisode`: the learner drives agent
0 with the normalised action ``[steer, accel]`` in [-1, 1]^2 (times
:attr:`rlorca.dynamics.bicycle.BicycleParams.action_scale` = physical); agent 1 is driven by
``other``, either a :class:`rlorca.policy.Policy` or any function from agent 1's
observation (same form as the learner's) to its normalised action: pass the learner's own
predict function for self-play, as in the paper, where both agents share the policy.

Observation, 8 numbers (float32): with ``scaled=True`` (default) the shipped policy's
network input, :meth:`rlorca.policy.Policy.preprocess` (goal clipped to ``goal_clip``, all
divided by :attr:`ProblemParams.obs_scale`, about [-1, 1]); with ``scaled=False`` the
physical observation of :mod:`rlorca.observation` in [m] and [m/s] (the goal unbounded).

Reward: agent 0's reward of :mod:`rlorca.training.problem`. The episode *terminates* when
agent 0 arrives (it then parks; later bumps by agent 1 are not charged) or collides (the
progress term it would still pay, frozen, comes in that last reward, so the return equals
:class:`PairEpisode`'s); it is *truncated* after ``episode_time``.

No rendering; ``info`` carries ``arrived``, ``collided``, ``time`` [s] and agent 1's reward.
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rlorca.policy import Policy, num_params
from rlorca.training.episodes import EpisodeParams, Sampler, sample_episodes
from rlorca.training.problem import PairEpisode, ProblemParams

ActionFunction = Callable[[np.ndarray], np.ndarray]


class TwoAgentEnv(gym.Env):
    """Agent 0 learns; agent 1 follows ``other``. Episodes come from ``sampler``."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        other: Policy | ActionFunction,
        problem: ProblemParams = ProblemParams(),
        episode_params: EpisodeParams = EpisodeParams(),
        *,
        sampler: Sampler = sample_episodes,
        scaled: bool = True,
    ) -> None:
        if not (isinstance(other, Policy) or callable(other)):
            raise TypeError(f"other must be a Policy or a function obs -> action, got {type(other).__name__}")
        self.other = other
        self.problem = problem
        self.episode_params = episode_params
        self.sampler = sampler
        self.scaled = scaled
        # Policy.preprocess is the one definition of the network input; borrow it.
        self._input = Policy.from_flat(np.zeros(num_params()), problem.obs_scale, problem.goal_clip)
        v, s = problem.bike.max_speed, problem.sensing_range
        # the goal is clipped, speeds are at most max_speed, the neighbour is within range
        high = np.array([problem.goal_clip, problem.goal_clip, v, v, s, s, v, v])
        if scaled:
            high = high / problem.obs_scale
        else:
            high[:2] = np.inf
        high = high.astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.episode: PairEpisode | None = None
        self._obs_raw: np.ndarray | None = None

    def _view(self, raw: np.ndarray) -> np.ndarray:
        x = self._input.preprocess(raw) if self.scaled else raw
        return np.asarray(x, dtype=np.float32)

    def _info(self, other_reward: float = 0.0) -> dict[str, Any]:
        ep = self.episode
        return {
            "arrived": bool(ep.arrived[0]),
            "collided": bool(ep.collided),
            "time": ep.tick * self.problem.dt,
            "other_reward": float(other_reward),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A new episode from the sampler, or ``options={"starts": (2, 4), "goals": (2, 2)}``."""
        super().reset(seed=seed)
        if options and "starts" in options:
            starts, goals = np.asarray(options["starts"]), np.asarray(options["goals"])
        else:
            drawn = self.sampler(self.np_random, 1, self.episode_params)
            starts, goals = drawn.starts[0], drawn.goals[0]
        self.episode = PairEpisode(starts, goals, self.problem)
        self._obs_raw = self.episode.observations()
        return self._view(self._obs_raw[0]), self._info()

    def step(self, action):
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        ep = self.episode
        if ep.time_up or ep.arrived[0] or ep.frozen[0]:
            raise RuntimeError("the episode has ended; call reset()")
        if isinstance(self.other, Policy):
            other_action = self.other(self._obs_raw[1])
        else:
            other_action = np.asarray(self.other(self._view(self._obs_raw[1])), dtype=float)
        actions = np.stack([np.asarray(action, dtype=float).reshape(2), other_action.reshape(2)])
        rewards = ep.step(np.clip(actions, -1.0, 1.0))
        reward = float(rewards[0])
        terminated = bool(ep.arrived[0] or ep.frozen[0])
        if ep.frozen[0] and not ep.arrived[0]:
            reward += float(ep.remaining_cost()[0])
        truncated = bool(ep.time_up and not terminated)
        self._obs_raw = ep.observations()
        return self._view(self._obs_raw[0]), reward, terminated, truncated, self._info(rewards[1])

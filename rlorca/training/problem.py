"""The two-agent training problem (paper Sec. IV-A): constants, rewards, episode logic.

Two agents drive the *same* policy, each from its own observation of the other
(:mod:`rlorca.observation`; beyond ``sensing_range`` the absent neighbour stands in). Each
step, for each agent ``i`` (paper eq. (rewards)):

* ``r_arrival`` once, on the step its centre comes within ``arrival_radius`` of its goal;
* the progress term ``-|p_{k+1} - g| / |p_0 - g|`` on every step until and including that
  one (so standing still for the whole episode costs ``steps``, driving straight at the goal
  about half of the time it takes);
* ``r_collision`` once, on the step the two discs start to overlap (centre distance below
  ``2 r``); both agents of the pair pay it.

Episode logic, chosen so that no shortcut beats driving well:

* an agent that has **arrived** parks: it brakes with straight wheels as hard as it may
  (exactly as :func:`rlorca.decision.decide_batch` does for arrived agents), earns nothing
  more and stays on the road as an obstacle for the other one;
* after a **collision** both agents freeze where they touched (speed 0, no more moves) and
  each one that had not arrived keeps paying its progress term until the episode ends: a
  crash costs ``r_collision``, forfeits ``r_arrival`` and leaves the progress term stuck at its
  current value, which is never cheaper than driving on;
* the episode ends after ``episode_time``; nothing is paid at the end.

An agent's actions go through the same clipping as at deployment (method ``rl`` of
:func:`rlorca.decision.decide_batch` with its single neighbour): the normalised
acceleration is clipped to the range that keeps the speed in [0, max_speed] over the step,
then both components are scaled by :attr:`rlorca.dynamics.bicycle.BicycleParams.action_scale`.

:class:`PairEpisode` is the reference implementation, one episode in numpy (the Gymnasium
environment runs it); :func:`rlorca.training.rollout.rollout` is its batched torch twin,
and a test proves that they agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rlorca.dynamics import bicycle
from rlorca.dynamics.bicycle import DT, BicycleParams
from rlorca.decision import DecisionParams
from rlorca.metrics import MetricParams
from rlorca.observation import absent_neighbour, observe

SETTLED_SPEED = 1e-9  # [m/s] a parked agent slower than this no longer moves


@dataclass(frozen=True)
class RewardParams:
    """The constants of the paper's reward (eq. (rewards)); the paper gives no values."""

    arrival: float = 60.0
    """r_arrival, paid once on arrival; worth 60 steps of standing at the start."""
    collision: float = -300.0
    """r_collision, paid once by both agents when their discs start to overlap; worth 300
    steps of standing at the start (tried: -100 and -200 left more collisions, -500 slowed
    the learning of everything else)."""

    def __post_init__(self) -> None:
        if not self.arrival >= 0:
            raise ValueError(f"RewardParams.arrival must be >= 0, got {self.arrival!r}")
        if not self.collision <= 0:
            raise ValueError(f"RewardParams.collision must be <= 0, got {self.collision!r}")


@dataclass(frozen=True)
class ProblemParams:
    """Everything that defines a two-agent episode except where the agents start."""

    episode_time: float = 15.0
    """[s] length of an episode; long enough for a 10 m goal with an avoidance manoeuvre."""
    goal_clip: float = 1.5
    """[m] the policy sees goals farther than this at this distance (``Policy.goal_clip``),
    and the goal vector is divided by it. Small, so that the last metres to the goal are
    resolved finely: with 5 m, agents learned to orbit goals they passed 0.3 m off."""
    neighbour_scale: float = 5.0
    """[m] the divisor of the neighbour's relative position in the network input: the
    sensing range, so a neighbour anywhere in range stays in tanh's responsive region. At
    1.5 m (a neighbour at 5 m reads 3.3) two-agent success was as good, but the policies
    reacted to neighbours beyond 2 m too late for crowds: the 20-agent flower and the dense
    42-agent circle jammed (docs/training.md)."""
    bike: BicycleParams = field(default_factory=BicycleParams)
    """The bicycle's parameters (when ``dynamics`` is ``bicycle``)."""
    dynamics: str = "bicycle"
    """The robot model both agents are (:data:`rlorca.dynamics.MODELS`); a model other than
    the bicycle has its default parameters."""
    sensing_range: float = DecisionParams().sensing_range
    """[m] beyond this the other agent is replaced by the absent neighbour, as at deployment."""
    arrival_radius: float = MetricParams().arrival_radius
    """[m] arrival is the centre within this distance of the goal, as the metrics count it."""
    reward: RewardParams = field(default_factory=RewardParams)
    dt: float = DT
    """[s] time step."""

    def __post_init__(self) -> None:
        for name in ("episode_time", "goal_clip", "neighbour_scale", "sensing_range", "arrival_radius", "dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ProblemParams.{name} must be positive, got {getattr(self, name)!r}")
        if self.episode_time < self.dt:
            raise ValueError(f"ProblemParams.episode_time must be at least one step ({self.dt} s)")
        from rlorca.dynamics import MODELS

        if self.dynamics not in MODELS:
            raise ValueError(f"ProblemParams.dynamics: unknown robot model {self.dynamics!r}; choose one of "
                             f"{', '.join(MODELS)}")

    @property
    def robot(self):
        """The robot model both agents are."""
        from rlorca.dynamics import MODELS

        return self.bike if self.dynamics == "bicycle" else MODELS[self.dynamics]()

    @property
    def steps(self) -> int:
        """Steps in an episode."""
        return int(round(self.episode_time / self.dt))

    @property
    def contact_distance(self) -> float:
        """[m] centre distance below which the two discs overlap, 2 r."""
        return 2.0 * self.robot.radius

    @property
    def obs_scale(self) -> np.ndarray:
        """The policy's input divisors (``Policy.obs_scale``): goal by ``goal_clip`` [m],
        velocities by ``max_speed`` [m/s], the neighbour's position by ``neighbour_scale``
        [m]."""
        v, g, s = self.robot.max_speed, self.goal_clip, self.neighbour_scale
        return np.array([g, g, v, v, s, s, v, v])


def pair_observations(
    states: np.ndarray, velocities: np.ndarray, goals: np.ndarray, sensing_range: float
) -> np.ndarray:
    """Observations ``(..., 2, 8)`` of both agents of pairs ``states (..., 2, 4)`` on each
    other; an agent farther than ``sensing_range`` is replaced by the absent neighbour."""
    other_pos = states[..., ::-1, :2]
    other_vel = velocities[..., ::-1, :]
    rel = other_pos - states[..., :2]
    seen = np.einsum("...i,...i->...", rel, rel) < sensing_range**2
    ghost_pos, ghost_vel = absent_neighbour(states, sensing_range)
    nbr_pos = np.where(seen[..., None], other_pos, ghost_pos)
    nbr_vel = np.where(seen[..., None], other_vel, ghost_vel)
    return observe(states, velocities, goals, nbr_pos[..., None, :], nbr_vel[..., None, :])[..., 0, :]


def robot_actions(robot, states: np.ndarray, normalised: np.ndarray, arrived: np.ndarray, dt: float) -> np.ndarray:
    """Any robot model's physical actions ``(..., 2)`` from the policy's ``normalised``: clipped
    to its action box (forward only, as at deployment), scaled; an ``arrived`` agent parks,
    braking as hard as its model may (the bicycle's own path, :meth:`PairEpisode.physical_actions`,
    is the same for it)."""
    lo, hi = robot.action_box(states, dt)
    u = np.clip(np.clip(np.asarray(normalised, dtype=float), -1.0, 1.0), lo, hi) * robot.action_scale
    park = robot.park(states, float(robot.max_accel), lo, hi, dt)
    return np.where(np.asarray(arrived)[..., None], park, u)


class PairEpisode:
    """One two-agent episode, step by step: the reference implementation of the logic above.

    ``starts (2, 4)`` [x, y, psi, v], ``goals (2, 2)`` [m]. Call :meth:`observations`, feed the
    policy, then :meth:`step` with the two normalised actions; repeat until :attr:`time_up`.
    """

    def __init__(self, starts: np.ndarray, goals: np.ndarray, problem: ProblemParams = ProblemParams()):
        self.problem = problem
        self.states = np.array(starts, dtype=float).reshape(2, 4)
        self.goals = np.array(goals, dtype=float).reshape(2, 2)
        self.velocities = bicycle.heading_velocity(self.states)
        self.d0 = np.linalg.norm(self.goals - self.states[:, :2], axis=1)
        if np.any(self.d0 <= 0):
            raise ValueError("an agent starts on its goal; the progress term needs |p_0 - g| > 0")
        self.arrived = np.zeros(2, dtype=bool)
        self.frozen = np.zeros(2, dtype=bool)
        self.collided = False
        self.arrival_step = np.full(2, -1)
        self.returns = np.zeros(2)
        self.min_gap = float(np.linalg.norm(self.states[0, :2] - self.states[1, :2]))
        self.tick = 0

    @property
    def time_up(self) -> bool:
        return self.tick >= self.problem.steps

    @property
    def settled(self) -> bool:
        """Nothing can change any more: each agent is frozen, or parked and at rest."""
        still = self.arrived & (self.states[:, 3] < SETTLED_SPEED)
        return bool(np.all(self.frozen | still))

    def observations(self) -> np.ndarray:
        """The physical observations ``(2, 8)`` of both agents (:mod:`rlorca.observation`)."""
        return pair_observations(self.states, self.velocities, self.goals, self.problem.sensing_range)

    def physical_actions(self, normalised: np.ndarray) -> np.ndarray:
        """[rad, m/s^2] ``(2, 2)``: the policy's normalised actions clipped as at deployment,
        or braking for an agent that has arrived."""
        if self.problem.dynamics != "bicycle":
            return robot_actions(self.problem.robot, self.states, normalised, self.arrived, self.problem.dt)
        bike = self.problem.bike
        u = np.clip(np.asarray(normalised, dtype=float).reshape(2, 2), -1.0, 1.0)
        lo, hi = bicycle.accel_bounds(self.states, bike, self.problem.dt)
        steer = u[:, 0] * bike.max_steer
        accel = np.clip(u[:, 1], lo / bike.max_accel, hi / bike.max_accel) * bike.max_accel
        steer = np.where(self.arrived, 0.0, steer)
        accel = np.where(self.arrived, lo, accel)
        return np.stack([steer, accel], axis=-1)

    def step(self, normalised: np.ndarray) -> np.ndarray:
        """Apply the normalised actions ``(2, 2)`` in [-1, 1]; return the rewards ``(2,)``."""
        if self.time_up:
            raise RuntimeError("the episode is over; start a new PairEpisode")
        p = self.problem
        moved, velocities = p.robot.step(self.states, self.physical_actions(normalised), p.dt)
        self.states = np.where(self.frozen[:, None], self.states, moved)
        self.velocities = np.where(self.frozen[:, None], 0.0, velocities)
        self.tick += 1

        dist = np.linalg.norm(self.goals - self.states[:, :2], axis=1)
        arriving = ~self.arrived & ~self.frozen & (dist < p.arrival_radius)
        rewards = np.where(self.arrived, 0.0, -dist / self.d0) + p.reward.arrival * arriving
        self.arrival_step = np.where(arriving, self.tick, self.arrival_step)
        self.arrived |= arriving

        gap = float(np.linalg.norm(self.states[0, :2] - self.states[1, :2]))
        self.min_gap = min(self.min_gap, gap)
        if gap < p.contact_distance and not self.collided:
            self.collided = True
            self.frozen[:] = True
            self.states[:, 3] = 0.0
            self.velocities[:] = 0.0
            rewards = rewards + p.reward.collision
        self.returns += rewards
        return rewards

    def remaining_cost(self) -> np.ndarray:
        """The progress term ``(2,)`` the agents will still pay if nothing changes any more
        (every remaining step at the current distance): what a settled episode still owes."""
        dist = np.linalg.norm(self.goals - self.states[:, :2], axis=1)
        left = self.problem.steps - self.tick
        return np.where(self.arrived, 0.0, -dist / self.d0 * left)

"""Where training episodes start: the distribution the policy learns from.

:func:`sample_episodes` is the one function that draws episodes; its knobs are in
:class:`EpisodeParams`. To train on another distribution, write a function with the same
signature ``(rng, count, params) -> Episodes`` and hand it to
:class:`rlorca.training.trainer.Trainer` (``sampler=``).

Most episodes are built around a *conflict point* C (the origin): each agent's path runs
through C along a direction, the agent starts ``approach`` metres before C and its goal lies
``beyond`` metres after it, both shifted sideways by up to ``lateral``. Driving straight, the
two would meet near C, so they must interact. The kinds:

* ``CROSSING``: the paths cross at an angle in ``crossing_angle`` (either side); the two
  approach distances differ by at most ``timing`` (relative), so they reach C together;
* ``HEAD_ON``: opposite paths (within ``opposite_noise``), small sideways offsets: who
  gives way to which side is theirs to settle;
* ``OVERTAKING``: the same direction (within ``opposite_noise``); a leader starts
  ``lead_gap`` ahead, slow or standing, and parks ``lead_goal`` further on, while the
  follower comes up fast and has to pass it;
* ``FREE``: starts anywhere in a disc of ``free_radius``, goals ``free_goal`` away in any
  direction, headings at random: plain goal reaching (goals behind, far apart agents that
  only see the absent neighbour), with occasional encounters.

Every agent's heading is its path direction give or take ``heading_noise``, or with
probability ``random_heading`` anything; it stands with probability ``standing`` and else
drives at a speed uniform in [0, max_speed] (the overtaking leader and follower excepted).
Starts and goals are at least ``min_separation`` apart (so both can park), every goal at
least ``min_goal_distance`` from its start. The whole picture is then turned by a random
angle (the policy sees everything in its own frame, so this only exercises that).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from rlorca.dynamics.bicycle import BicycleParams

VALIDATION_SEED = 20191024  # the held-out validation set is drawn from this seed (arXiv date)
MAX_TRIES = 1000  # redraws of one episode before the parameters are declared impossible


class Kind(enum.IntEnum):
    CROSSING = 0
    HEAD_ON = 1
    OVERTAKING = 2
    FREE = 3


class Episodes(NamedTuple):
    """E two-agent episodes."""

    starts: np.ndarray  #: (E, 2, 4) [x, y, psi, v] in [m, m, rad, m/s]
    goals: np.ndarray  #: (E, 2, 2) [m]
    kinds: np.ndarray  #: (E,) :class:`Kind` codes

    def __len__(self) -> int:
        return len(self.starts)

    def subset(self, index) -> "Episodes":
        return Episodes(self.starts[index], self.goals[index], self.kinds[index])


@dataclass(frozen=True)
class EpisodeParams:
    """The knobs of :func:`sample_episodes` (see the module docstring for the picture)."""

    mix: tuple[float, float, float, float] = (0.4, 0.2, 0.2, 0.2)
    """Relative frequency of CROSSING, HEAD_ON, OVERTAKING, FREE."""
    approach: tuple[float, float] = (1.5, 5.0)
    """[m] range of the distance from a start to the conflict point."""
    beyond: tuple[float, float] = (1.0, 4.5)
    """[m] range of the distance from the conflict point to a goal."""
    lateral: float = 0.3
    """[m] largest sideways shift of a path off the conflict point."""
    crossing_angle: tuple[float, float] = (math.radians(20.0), math.radians(160.0))
    """[rad] range of the angle between crossing paths."""
    timing: float = 0.3
    """CROSSING: the second approach distance is the first times 1 +- this (at most the
    longest ``approach``)."""
    opposite_noise: float = math.radians(15.0)
    """[rad] HEAD_ON, OVERTAKING: largest deviation from exactly (anti)parallel paths."""
    lead_gap: tuple[float, float] = (1.0, 4.0)
    """[m] OVERTAKING: how far ahead of the follower the leader starts."""
    lead_goal: tuple[float, float] = (1.0, 4.0)
    """[m] OVERTAKING: how far beyond its start the leader's goal lies."""
    free_radius: float = 4.0
    """[m] FREE: starts uniform in a disc of this radius."""
    free_goal: tuple[float, float] = (2.0, 9.5)
    """[m] FREE: range of the start-to-goal distance."""
    heading_noise: float = 0.6
    """[rad] largest deviation of a start heading from the path direction."""
    random_heading: float = 0.1
    """Probability that a start heading is uniform in [-pi, pi) instead."""
    standing: float = 0.4
    """Probability that an agent starts at rest."""
    min_separation: float = 1.0
    """[m] smallest distance between the two starts and between the two goals."""
    min_goal_distance: float = 1.0
    """[m] smallest start-to-goal distance."""
    bike: BicycleParams = BicycleParams()

    def __post_init__(self) -> None:
        if len(self.mix) != len(Kind) or min(self.mix) < 0 or sum(self.mix) <= 0:
            raise ValueError(f"EpisodeParams.mix must be {len(Kind)} weights >= 0, not all 0; got {self.mix!r}")
        for name in ("approach", "beyond", "crossing_angle", "lead_gap", "lead_goal", "free_goal"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"EpisodeParams.{name} must be a range 0 <= lo <= hi, got {(lo, hi)!r}")
        for name in ("random_heading", "standing"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"EpisodeParams.{name} is a probability, got {getattr(self, name)!r}")
        if self.min_separation <= 2 * self.bike.radius:
            raise ValueError(
                f"EpisodeParams.min_separation must exceed a disc diameter ({2 * self.bike.radius} m),"
                f" or an episode could start in contact; got {self.min_separation!r}"
            )


Sampler = Callable[[np.random.Generator, int, EpisodeParams], Episodes]


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _path(rng: np.random.Generator, direction: float, approach: float, beyond: float, lateral: float):
    """Start and goal of a path through the conflict point along ``direction`` [rad]."""
    along, side = _unit(direction), _unit(direction + math.pi / 2)
    shift = rng.uniform(-lateral, lateral) * side
    return shift - approach * along, shift + beyond * along


def _heading(rng: np.random.Generator, direction: float, p: EpisodeParams) -> float:
    if rng.random() < p.random_heading:
        return rng.uniform(-math.pi, math.pi)
    return direction + rng.uniform(-p.heading_noise, p.heading_noise)


def _speed(rng: np.random.Generator, p: EpisodeParams) -> float:
    return 0.0 if rng.random() < p.standing else rng.uniform(0.0, p.bike.max_speed)


def _draw(rng: np.random.Generator, kind: Kind, p: EpisodeParams):
    """One episode of ``kind`` around the origin: starts (2, 4), goals (2, 2)."""
    u = rng.uniform
    first = u(-math.pi, math.pi)
    a0 = u(*p.approach)
    if kind is Kind.CROSSING:
        angle = u(*p.crossing_angle) * rng.choice([-1.0, 1.0])
        directions = (first, first + angle)
        approaches = (a0, min(a0 * (1.0 + u(-p.timing, p.timing)), p.approach[1]))
        paths = [_path(rng, d, a, u(*p.beyond), p.lateral) for d, a in zip(directions, approaches)]
        speeds = (_speed(rng, p), _speed(rng, p))
    elif kind is Kind.HEAD_ON:
        directions = (first, first + math.pi + u(-p.opposite_noise, p.opposite_noise))
        paths = [_path(rng, d, u(*p.approach), u(*p.beyond), p.lateral) for d in directions]
        speeds = (_speed(rng, p), _speed(rng, p))
    elif kind is Kind.OVERTAKING:
        directions = (first, first + u(-p.opposite_noise, p.opposite_noise))
        follower = _path(rng, directions[0], a0, u(*p.beyond), p.lateral)
        lead_start = a0 - u(*p.lead_gap)  # [m] before the conflict point (negative: past it)
        leader = _path(rng, directions[1], lead_start, u(*p.lead_goal) - lead_start, p.lateral)
        paths = [follower, leader]
        v_max = p.bike.max_speed
        speeds = (u(0.5 * v_max, v_max), 0.0 if rng.random() < 0.5 else u(0.0, 0.4 * v_max))
    else:
        starts = []
        for _ in range(2):
            r, phi = p.free_radius * math.sqrt(rng.random()), u(-math.pi, math.pi)
            starts.append(r * _unit(phi))
        paths, directions = [], []
        for start in starts:
            d = u(-math.pi, math.pi)
            paths.append((start, start + u(*p.free_goal) * _unit(d)))
            directions.append(d)
        speeds = (_speed(rng, p), _speed(rng, p))
        headings = [u(-math.pi, math.pi) for _ in range(2)]
    if kind is not Kind.FREE:
        headings = [_heading(rng, d, p) for d in directions]
    starts = np.array([[*s, h, v] for (s, _), h, v in zip(paths, headings, speeds)])
    goals = np.array([g for _, g in paths])
    return starts, goals


def _acceptable(starts: np.ndarray, goals: np.ndarray, p: EpisodeParams) -> bool:
    return bool(
        np.linalg.norm(starts[0, :2] - starts[1, :2]) >= p.min_separation
        and np.linalg.norm(goals[0] - goals[1]) >= p.min_separation
        and np.all(np.linalg.norm(goals - starts[:, :2], axis=1) >= p.min_goal_distance)
    )


def sample_episodes(rng: np.random.Generator, count: int, params: EpisodeParams = EpisodeParams()) -> Episodes:
    """Draw ``count`` episodes from ``rng``; the same generator state gives the same episodes."""
    weights = np.asarray(params.mix, dtype=float)
    kinds = rng.choice(len(Kind), size=count, p=weights / weights.sum())
    starts = np.zeros((count, 2, 4))
    goals = np.zeros((count, 2, 2))
    for e, code in enumerate(kinds):
        for _ in range(MAX_TRIES):
            s, g = _draw(rng, Kind(int(code)), params)
            if _acceptable(s, g, params):
                break
        else:
            raise ValueError(f"EpisodeParams {params} cannot place a {Kind(int(code)).name} episode")
        turn = rng.uniform(-math.pi, math.pi)
        c, si = math.cos(turn), math.sin(turn)
        rot = np.array([[c, -si], [si, c]])
        starts[e, :, :2] = s[:, :2] @ rot.T
        starts[e, :, 2] = (s[:, 2] + turn + math.pi) % (2 * math.pi) - math.pi
        starts[e, :, 3] = s[:, 3]
        goals[e] = g @ rot.T
    return Episodes(starts, goals, kinds.astype(np.int8))


def validation_rng() -> np.random.Generator:
    """The generator of the held-out validation set: the same for every training seed, and
    independent of every training stream (its own spawn key)."""
    return np.random.default_rng(np.random.SeedSequence(VALIDATION_SEED, spawn_key=(1,)))


def validation_episodes(
    count: int, params: EpisodeParams = EpisodeParams(), sampler: Sampler = sample_episodes
) -> Episodes:
    """The fixed held-out validation set of ``count`` episodes."""
    return sampler(validation_rng(), count, params)

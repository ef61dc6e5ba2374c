"""The scenarios of the contract: ``swap``, ``circle``, ``flower`` and ``random``, and those
with static obstacles, ``corridor``, ``doorway``, ``crossing`` and ``blocks``
(:mod:`rlorca.obstacle_scenarios`).

Distances are given in agent diameters ``2 r`` (``spacing``), so a scenario stays equally
hard whatever the robot's size. On a ring, ``spacing`` is the straight-line distance between
neighbouring start positions; the ring radius follows as ``spacing / (2 sin(pi / N))``.

* ``swap`` (paper Fig. 3: 3, 4 and 8 agents): N agents evenly on a ring, standing, facing the
  centre; each goal is the antipodal point. Exactly symmetric: the classic ORCA deadlock.
* ``circle`` (paper Fig. 4: 42 agents): the same ring, but every agent starts moving at half
  its top speed, heading at its clockwise neighbour; goals antipodal.
* ``flower`` (paper Fig. 5: 20 agents): two concentric rings of N/2 agents, the inner at 0.6
  of the outer radius and rotated by half a step; ``spacing`` is that of the outer ring. Each
  agent's goal is on the other ring, on the far side of the centre: the ray from its start
  through the centre meets the other ring there. Agents stand, facing the centre. The paper
  gives no radius ratio. At 0.5, the outer agents parked on the inner ring would stand one
  diameter apart edge to edge (spacing 4, N = 20): a closed cage around whoever is still
  inside. At 0.6 the gaps are 0.7 m, passable with 0.1 m to spare on each side.
* ``random``: seeded starts and goals in a square sized for ``spacing`` diameters per agent
  (side ``spacing * 2 r * sqrt(N)``), starts and goals each at least 2 diameters apart,
  goals at least a quarter side away from their starts; headings at random, standing.

Time limit (``max_time``) when none is given: twice the longest straight-line time at top
speed, plus 20 s, rounded up to whole seconds; with obstacles, the longest route's time
(:mod:`rlorca.routes`) instead of the straight line's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from rlorca import obstacle_scenarios
from rlorca.dynamics.bicycle import BicycleParams
from rlorca.obstacles import ObstacleMap, Polygon
from rlorca.routes import route_length

SCENARIOS = ("swap", "circle", "flower", "random") + obstacle_scenarios.OBSTACLE_SCENARIOS
DEFAULT_AGENTS = {"swap": 8, "circle": 42, "flower": 20, "random": 20, **obstacle_scenarios.DEFAULT_AGENTS}
DEFAULT_SPACING = {"swap": 4.0, "circle": 3.0, "flower": 4.0, "random": 4.0,  # [diameters]
                   **obstacle_scenarios.DEFAULT_SPACING}
MIN_AGENTS = {"swap": 2, "circle": 2, "flower": 4, "random": 1, **obstacle_scenarios.MIN_AGENTS}
FLOWER_INNER_RATIO = 0.6  # inner ring radius / outer ring radius (why: module docstring)
CIRCLE_START_SPEED = 0.5  # fraction of max_speed at which ``circle`` agents start


@dataclass(frozen=True)
class Scenario:
    """Initial states and goals of a run."""

    name: str
    starts: np.ndarray  #: (N, 4) [x, y, psi, v] in [m, m, rad, m/s]
    goals: np.ndarray  #: (N, 2) [m]
    max_time: float  #: [s] simulated time before the run stops
    spacing: float  #: [diameters] as built
    seed: int
    obstacles: tuple[Polygon, ...] = field(default=())  #: static polygons (the map)

    @property
    def agents(self) -> int:
        return len(self.starts)

    @cached_property
    def obstacle_map(self) -> ObstacleMap:
        """The obstacles as one :class:`ObstacleMap`, built on first use."""
        return ObstacleMap(tuple(self.obstacles))

    @property
    def straight_distances(self) -> np.ndarray:
        """[m] start-to-goal distance of every agent."""
        return np.linalg.norm(self.goals - self.starts[:, :2], axis=1)


def _ring(n: int, radius: float, phase: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    angles = phase + 2.0 * np.pi * np.arange(n) / n
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=1), angles


def _ring_radius(n: int, spacing_m: float) -> float:
    return spacing_m / (2.0 * math.sin(math.pi / n))


def _facing(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    d = targets - points
    return np.arctan2(d[:, 1], d[:, 0])


def _swap(n, spacing_m, rng):
    starts, _ = _ring(n, _ring_radius(n, spacing_m))
    goals = -starts
    return np.column_stack([starts, _facing(starts, goals), np.zeros(n)]), goals


def _circle(n, spacing_m, rng, bike):
    starts, _ = _ring(n, _ring_radius(n, spacing_m))
    clockwise = np.roll(starts, 1, axis=0)  # angle decreases by one step
    heading = _facing(starts, clockwise)
    speed = np.full(n, CIRCLE_START_SPEED * bike.max_speed)
    return np.column_stack([starts, heading, speed]), -starts


def _flower(n, spacing_m, rng):
    n_out = (n + 1) // 2
    n_in = n - n_out
    r_out = _ring_radius(n_out, spacing_m)
    r_in = FLOWER_INNER_RATIO * r_out
    outer, a_out = _ring(n_out, r_out)
    inner, a_in = _ring(n_in, r_in, phase=math.pi / n_out)
    starts = np.vstack([outer, inner])
    goal_out = r_in * np.stack([np.cos(a_out + np.pi), np.sin(a_out + np.pi)], axis=1)
    goal_in = r_out * np.stack([np.cos(a_in + np.pi), np.sin(a_in + np.pi)], axis=1)
    goals = np.vstack([goal_out, goal_in])
    return np.column_stack([starts, _facing(starts, np.zeros_like(starts)), np.zeros(n)]), goals


def _spread(rng, n, side, min_gap, avoid=None, min_away=0.0, tries=20000):
    """n points in [-side/2, side/2]^2, pairwise >= min_gap apart, point i >= min_away from
    avoid[i]; rejection sampling, seeded. The points placed so far are kept in a grid of
    cells a little over ``min_gap`` wide, so a draw is checked against the 3 x 3 cells
    around it only (the same decisions as against every point, in O(1) instead of O(i))."""
    pts = np.empty((n, 2))
    cell = min_gap * 1.01  # [m] any point closer than min_gap is in a neighbouring cell
    grid: dict[tuple[int, int], list[int]] = {}
    for i in range(n):
        for _ in range(tries):
            p = rng.uniform(-side / 2, side / 2, size=2)
            cx, cy = math.floor(p[0] / cell), math.floor(p[1] / cell)
            near = [j for dx in (-1, 0, 1) for dy in (-1, 0, 1) for j in grid.get((cx + dx, cy + dy), ())]
            if near and np.min(np.linalg.norm(pts[near] - p, axis=1)) < min_gap:
                continue
            if avoid is not None and np.linalg.norm(avoid[i] - p) < min_away:
                continue
            pts[i] = p
            grid.setdefault((cx, cy), []).append(i)
            break
        else:
            raise ValueError(
                f"could not place {n} agents {min_gap:.2f} m apart in a {side:.1f} m square; "
                "raise --spacing"
            )
    return pts


def _random(n, spacing_m, rng, diameter):
    side = spacing_m * math.sqrt(n)
    starts = _spread(rng, n, side, 2.0 * diameter)
    goals = _spread(rng, n, side, 2.0 * diameter, avoid=starts, min_away=side / 4)
    heading = rng.uniform(-np.pi, np.pi, size=n)
    return np.column_stack([starts, heading, np.zeros(n)]), goals


def make_scenario(
    name: str,
    agents: int | None = None,
    spacing: float | None = None,
    seed: int = 0,
    max_time: float | None = None,
    bike: BicycleParams = BicycleParams(),
) -> Scenario:
    """Build scenario ``name`` with ``agents`` agents, ``spacing`` diameters between
    neighbours (defaults per scenario), ``seed`` for anything random and a time limit."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    n = DEFAULT_AGENTS[name] if agents is None else int(agents)
    if n < MIN_AGENTS[name]:
        raise ValueError(f"scenario {name!r} needs at least {MIN_AGENTS[name]} agents, got {n}")
    spacing = DEFAULT_SPACING[name] if spacing is None else float(spacing)
    if not spacing > 0 or not math.isfinite(spacing):
        raise ValueError(f"spacing must be a positive number of diameters, got {spacing}")
    if spacing < 1.0 and name != "random":
        raise ValueError(f"spacing {spacing} diameters would start agents overlapping; use >= 1")
    if max_time is not None and not (max_time > 0 and math.isfinite(max_time)):
        raise ValueError(f"max_time must be a positive number of seconds, got {max_time}")
    diameter = 2.0 * bike.radius
    spacing_m = spacing * diameter
    rng = np.random.default_rng(seed)
    if name in obstacle_scenarios.BUILDERS:
        starts, goals, polygons = obstacle_scenarios.BUILDERS[name](n, spacing, diameter)
        routes = obstacle_scenarios.check_layout(starts, goals, bike.radius, ObstacleMap(polygons))
        if max_time is None:
            longest = max(route_length(start, route) for start, route in zip(starts, routes))
            max_time = float(math.ceil(2.0 * longest / bike.max_speed + 20.0))
        return Scenario(name, starts, goals, float(max_time), spacing, int(seed), polygons)
    if name == "swap":
        starts, goals = _swap(n, spacing_m, rng)
    elif name == "circle":
        starts, goals = _circle(n, spacing_m, rng, bike)
    elif name == "flower":
        starts, goals = _flower(n, spacing_m, rng)
    else:
        starts, goals = _random(n, spacing_m, rng, diameter)
    if max_time is None:
        longest = float(np.max(np.linalg.norm(goals - starts[:, :2], axis=1)))
        max_time = float(math.ceil(2.0 * longest / bike.max_speed + 20.0))
    return Scenario(name, starts, goals, float(max_time), spacing, int(seed))


def perturb_starts(scenario: Scenario, seed: int, sigma: float = 0.01, sigma_heading: float = 0.01) -> Scenario:
    """``scenario`` with every start moved by N(0, ``sigma``) [m] in x and y and turned by
    N(0, ``sigma_heading``) [rad], drawn from ``seed``: how much a symmetric scenario owes to
    its symmetry (scripts/perturbed_starts.py). Goals, time limit and speeds stay."""
    if not (sigma >= 0 and sigma_heading >= 0 and math.isfinite(sigma) and math.isfinite(sigma_heading)):
        raise ValueError(f"sigma and sigma_heading must be finite and >= 0, got {sigma!r}, {sigma_heading!r}")
    rng = np.random.default_rng(seed)
    starts = scenario.starts.copy()
    starts[:, :2] += rng.normal(0.0, sigma, (scenario.agents, 2))
    starts[:, 2] += rng.normal(0.0, sigma_heading, scenario.agents)
    return replace(scenario, starts=starts)

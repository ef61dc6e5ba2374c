"""The scenarios with static obstacles, and the checks any scenario with a map must pass.

Sizes are in agent diameters ``D = 2 r``, as in :mod:`rlorca.scenarios`, so a map stays
equally tight whatever the robot's size; ``spacing`` [D] is the distance between
neighbouring starts. Every agent stands at its start, facing the way its group goes. Where
a group drives in file, its leader goes farthest, so that nobody parks in front of a
follower (each goal is the start of the mirror-image group, in reverse order).

* ``corridor``: two groups swap ends through a corridor 3 D wide and 16 D long (walls 1 D
  thick), each group in columns of up to 3 in front of its mouth, 2 D from it.
* ``doorway``: a crowd in a square grid passes a gap 2 D wide in a wall 1 D thick; the
  wall reaches 8 D past the crowd on either side, so the door is the only way round. The
  goals are the crowd's grid mirrored on the far side.
* ``crossing``: four flows meet at a crossroads of two roads 4 D wide between four square
  blocks 12 D a side; each flow drives in file on the right-hand lane of its arm, from 1.5
  D off the junction outwards, and crosses to the same place on the opposite arm.
* ``blocks``: RVO2's ``Blocks`` example (examples/Blocks.cc) scaled from its radius 2 to
  ``r``: four groups of 25 in 5 x 5 grids (spacing 10 there, 2.5 D here) at the corners of
  four square blocks (30 a side, 20 apart there: 7.5 D and 5 D), each group bound for the
  opposite corner. RVO2 sends a whole group to one point and calls it arrived within 20
  (5 D) of it; here every agent has its own goal, its start mirrored through the centre.
  Agent counts other than 100 fill the groups' grids row by row (a multiple of 4).
"""

from __future__ import annotations

import math

import numpy as np

from rlorca.obstacles import ObstacleMap, Polygon
from rlorca.routes import NoRoute, RouteParams, plan_routes

OBSTACLE_SCENARIOS = ("corridor", "doorway", "crossing", "blocks")
DEFAULT_AGENTS = {"corridor": 12, "doorway": 12, "crossing": 16, "blocks": 100}
DEFAULT_SPACING = {"corridor": 2.5, "doorway": 2.5, "crossing": 2.5, "blocks": 2.5}  # [D]
MIN_AGENTS = {"corridor": 2, "doorway": 1, "crossing": 4, "blocks": 4}

CORRIDOR_WIDTH, CORRIDOR_LENGTH, WALL = 3.0, 16.0, 1.0  # [D]
DOOR_WIDTH, DOOR_WALL_REACH = 2.0, 8.0  # [D]
ROAD_WIDTH, BLOCK_SIDE = 4.0, 12.0  # [D]
BLOCKS_SIZE, BLOCKS_GAP, BLOCKS_FIRST = 7.5, 5.0, 13.75  # [D] RVO2's 30, 20 and 55 at radius 2


class LayoutError(ValueError):
    """A scenario whose agents cannot start or finish where they are put. ``entry`` names
    the offending part the way a scenario file addresses it, e.g. ``agents[3].goal``."""

    def __init__(self, entry: str, problem: str) -> None:
        super().__init__(f"{entry}: {problem}")
        self.entry = entry
        self.problem = problem


def box(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    """The axis-aligned rectangle [x0, x1] x [y0, y1], counter-clockwise."""
    return Polygon([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def _columns(n: int, rows: int, front_x: float, spacing: float, direction: float) -> np.ndarray:
    """n positions in columns of ``rows``, the first column at ``front_x`` and the others
    behind it (against ``direction``, +1 or -1), rows centred on y = 0."""
    k = np.arange(n)
    col, row = k // rows, k % rows
    in_col = np.minimum(rows, n - col * rows)  # the last column may be short: centre it
    x = front_x - direction * col * spacing
    y = (row - (in_col - 1) / 2.0) * spacing
    return np.column_stack([x, y])


def _facing(n: int, heading: float) -> np.ndarray:
    return np.full(n, heading)


def corridor(n: int, spacing: float, diameter: float) -> tuple[np.ndarray, np.ndarray, tuple[Polygon, ...]]:
    d, s = diameter, spacing * diameter
    half_w, half_l = CORRIDOR_WIDTH * d / 2, CORRIDOR_LENGTH * d / 2
    walls = (box(-half_l, half_w, half_l, half_w + WALL * d), box(-half_l, -half_w - WALL * d, half_l, -half_w))
    n_left = (n + 1) // 2
    groups = []
    for count, side in ((n_left, -1.0), (n - n_left, 1.0)):
        rows = min(3, count)
        starts = _columns(count, rows, side * (half_l + 2 * d), s, -side)
        cols = math.ceil(count / rows)
        # Leader farthest: column c goes to the mirror of column (cols - 1 - c).
        goals = starts.copy()
        col = np.arange(count) // rows
        goals[:, 0] = -side * (half_l + 2 * d + (cols - 1 - col) * s)
        groups.append((starts, goals, 0.0 if side < 0 else math.pi))
    return _assemble(groups, walls)


def doorway(n: int, spacing: float, diameter: float) -> tuple[np.ndarray, np.ndarray, tuple[Polygon, ...]]:
    d, s = diameter, spacing * diameter
    rows = max(1, math.ceil(math.sqrt(n)))
    starts = _columns(n, rows, -(WALL / 2 + 2) * d, s, 1.0)
    cols = math.ceil(n / rows)
    goals = starts.copy()
    col = np.arange(n) // rows
    goals[:, 0] = (WALL / 2 + 2) * d + (cols - 1 - col) * s
    reach = (rows - 1) * s / 2 + DOOR_WALL_REACH * d
    half_door, half_wall = DOOR_WIDTH * d / 2, WALL * d / 2
    walls = (box(-half_wall, half_door, half_wall, reach), box(-half_wall, -reach, half_wall, -half_door))
    return _assemble([(starts, goals, 0.0)], walls)


def crossing(n: int, spacing: float, diameter: float) -> tuple[np.ndarray, np.ndarray, tuple[Polygon, ...]]:
    d, s = diameter, spacing * diameter
    half_road, far = ROAD_WIDTH * d / 2, ROAD_WIDTH * d / 2 + BLOCK_SIDE * d
    blocks = tuple(box(*corner) for corner in (
        (half_road, half_road, far, far), (-far, half_road, -half_road, far),
        (-far, -far, -half_road, -half_road), (half_road, -far, far, -half_road)))
    lane = half_road / 2
    groups = []
    counts = [n // 4 + (k < n % 4) for k in range(4)]
    # (heading, unit direction of travel, its right-hand normal)
    for count, heading in zip(counts, (0.0, math.pi / 2, math.pi, -math.pi / 2)):
        u = np.array([math.cos(heading), math.sin(heading)])
        right = np.array([u[1], -u[0]])
        along = half_road + 1.5 * d + np.arange(count) * s  # distance from the centre
        starts = -along[:, None] * u + lane * right
        goals = along[::-1, None] * u + lane * right
        groups.append((starts, goals, heading))
    return _assemble(groups, blocks)


def blocks(n: int, spacing: float, diameter: float) -> tuple[np.ndarray, np.ndarray, tuple[Polygon, ...]]:
    if n % 4:
        raise ValueError(f"scenario 'blocks' needs a multiple of 4 agents (four groups), got {n}")
    d, s = diameter, spacing * diameter
    near, far_ = BLOCKS_GAP / 2 * d, (BLOCKS_GAP / 2 + BLOCKS_SIZE) * d
    obstacles = tuple(box(*corner) for corner in (
        (-far_, near, -near, far_), (near, near, far_, far_), (near, -far_, far_, -near), (-far_, -far_, -near, -near)))
    per_group = n // 4
    k = np.arange(per_group)
    i, j = k // 5, k % 5
    groups = []
    for sx, sy in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
        starts = np.column_stack([sx * (BLOCKS_FIRST * d + i * s), sy * (BLOCKS_FIRST * d + j * s)])
        groups.append((starts, -starts, math.atan2(-sy, -sx)))
    return _assemble(groups, obstacles)


def _assemble(groups, obstacles):
    starts = np.vstack([np.column_stack([st, _facing(len(st), h), np.zeros(len(st))]) for st, _, h in groups])
    goals = np.vstack([g for _, g, _ in groups])
    return starts, goals, tuple(obstacles)


BUILDERS = {"corridor": corridor, "doorway": doorway, "crossing": crossing, "blocks": blocks}


def check_layout(starts: np.ndarray, goals: np.ndarray, radii: np.ndarray, obstacles: ObstacleMap,
                 route_params: RouteParams = RouteParams()) -> list[np.ndarray]:
    """Raise :class:`LayoutError` for a start or goal whose disc overlaps an obstacle or
    another agent's start (goal), or a goal no route reaches; return the routes
    (:func:`rlorca.routes.plan_routes`) otherwise."""
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    radii = np.broadcast_to(np.asarray(radii, float), (len(starts),))
    for what, points in (("start", starts[:, :2]), ("goal", goals[:, :2])):
        if obstacles:
            depth = obstacles.polygon_distances(points) - radii[:, None]
            for i, k in zip(*np.nonzero(depth < 0.0)):
                where = "inside" if depth[i, k] + radii[i] < 0 else f"{-depth[i, k]:.3g} m into"
                raise LayoutError(f"agents[{i}].{what}",
                                  f"({points[i, 0]:g}, {points[i, 1]:g}) is {where} obstacles[{k}] "
                                  f"(the disc of radius {radii[i]:g} m must clear it)")
        gap = np.linalg.norm(points[:, None] - points[None], axis=-1) - (radii[:, None] + radii[None])
        np.fill_diagonal(gap, np.inf)
        for i, j in zip(*np.nonzero(np.triu(gap < 0.0))):
            raise LayoutError(f"agents[{j}].{what}",
                              f"({points[j, 0]:g}, {points[j, 1]:g}) overlaps agents[{i}].{what} "
                              f"by {-gap[i, j]:.3g} m (centres {np.hypot(*(points[i] - points[j])):.3g} m "
                              f"apart, radii {radii[i]:g} and {radii[j]:g})")
    try:
        return plan_routes(obstacles, starts, goals, radii, route_params)
    except NoRoute as err:
        raise LayoutError(f"agents[{err.agent}].goal", str(err).split(": ", 1)[1]) from None

"""Global routes around static obstacles: a visibility graph, searched once per agent.

Steering straight at a goal behind a wall ends against the wall: ORCA keeps the agent off it
but nothing brings it round. So each agent gets a route, a polyline of waypoints from its
start to its goal, and the policy (or ``orca``'s preferred velocity) aims at the route's
current waypoint instead of the goal.

The route is the shortest path in a **visibility graph** (Lozano-Perez and Wesley 1979) of
the obstacles grown by ``d = radius + clearance``: its nodes are the start, the goal and one
point off each convex vertex, at distance ``d`` from both edges that meet there (the corner of
the grown polygon); two nodes are joined when the segment between them keeps at least ``d``
from every obstacle (near the start and the goal, which may lie closer to a wall than ``d``,
at least as much as they do). Where no route keeps ``d``, the search is repeated keeping only
the radius; where none exists even then, :class:`NoRoute` says so. The path is the shortest
at that clearance among those that bend only at the grown corners, which is the shortest one
for polygons grown with mitred corners.

Cost: the graph over the V convex vertices is built once per clearance (V^2 / 2 segment tests
against all E edges); each agent's route adds its start and goal (2 V tests) and a Dijkstra
search; following it costs a few float operations a tick, and a segment test once the
agent is past its waypoint (:func:`advance`), compiled for every agent in one call where the
kernel is built (``rlorca/_routes.h``; :meth:`RouteFollower.targets_reference` is the same in
Python).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from rlorca.obstacles import STRAIGHT_TOLERANCE, ObstacleMap

try:  # the compiled route step (rlorca/_routes.h in rlorca/_kernel.c), built on install
    from rlorca import _kernel
except ImportError:  # pragma: no cover - the kernel is optional
    _kernel = None
_FAST = _kernel is not None and hasattr(_kernel, "route_targets")

_SLACK = 1e-9  # [m] rounding allowed in a clearance test
# The columns of RouteFollower._state (rlorca/_routes.h, RS_*).
_INDEX, _TESTED, _MARGIN, _ROUTABLE, _GOAL, _START, _COUNT, _RADIUS, _COLUMNS = 0, 1, 3, 4, 5, 7, 8, 9, 10


class NoRoute(ValueError):
    """No path keeps the agent's disc off the obstacles from its start to its goal;
    ``agent`` is its index where :func:`plan_routes` knows it."""

    def __init__(self, message: str, agent: int | None = None) -> None:
        super().__init__(message)
        self.agent = agent


@dataclass(frozen=True)
class RouteParams:
    clearance: float = 0.1
    """[m] kept between the disc and the obstacles along a route, beyond the radius, where
    there is room; a passage narrower than that is taken with the radius alone."""

    def __post_init__(self) -> None:
        if not (self.clearance >= 0 and math.isfinite(self.clearance)):
            raise ValueError(f"RouteParams.clearance must be finite and >= 0, got {self.clearance!r}")


def _mitred(obstacles: ObstacleMap, distance: float) -> tuple[np.ndarray, np.ndarray]:
    """Off each strictly convex vertex, the point at ``distance`` [m] from both edges that
    meet there, outside: ``(C, 2)`` points and ``(C,)`` whether each is at least
    ``distance`` from every obstacle, in vertex order."""
    pts, dirs, prv = obstacles.points, obstacles.directions, obstacles.prev
    if len(pts) == 0:
        return np.empty((0, 2)), np.empty(0, dtype=bool)
    d_in, d_out = dirs[prv], dirs
    turn = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    strictly_convex = turn > STRAIGHT_TOLERANCE
    n_in = np.column_stack([d_in[:, 1], -d_in[:, 0]])  # outward normals (solid on the left)
    n_out = np.column_stack([d_out[:, 1], -d_out[:, 0]])
    mitre = (n_in + n_out) / (1.0 + np.einsum("ki,ki->k", n_in, n_out))[:, None]
    corners = pts[strictly_convex] + distance * mitre[strictly_convex]
    return corners, obstacles.signed_distances(corners) >= distance - _SLACK


def corner_points(obstacles: ObstacleMap, distance: float, wide: float = 0.0) -> np.ndarray:
    """``(C, 2)`` [m]: off each convex vertex, the point at ``distance`` from both edges
    that meet there, outside (the mitred corner of the polygon grown by ``distance``);
    only those at least ``distance`` from every obstacle. With ``wide`` [m] greater than
    ``distance``, the point at ``wide`` instead wherever that one is ``wide`` from every
    obstacle (the route then turns round the vertex no tighter than an arc of radius
    ``wide``: :class:`VisibilityGraph`)."""
    corners, free = _mitred(obstacles, distance)
    if wide > distance:
        far, room = _mitred(obstacles, wide)
        corners, free = np.where(room[:, None], far, corners), room | free
    return corners[free]


def _visible(obstacles: ObstacleMap, a: np.ndarray, b: np.ndarray, need: float) -> bool:
    return obstacles.segment_clearance(a, b) >= need - _SLACK


@dataclass(frozen=True)
class VisibilityGraph:
    """The corners of the obstacles grown by ``distance`` [m] (by ``turn`` [m] where that is
    larger and there is room: :func:`corner_points`) and which of them see each other at
    clearance ``distance``, with the length of each such segment (``inf``: not joined)."""

    obstacles: ObstacleMap
    distance: float
    turn: float = 0.0
    corners: np.ndarray = field(init=False, repr=False)
    lengths: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        corners = corner_points(self.obstacles, self.distance, self.turn)
        c = len(corners)
        lengths = np.full((c, c), np.inf)
        for i in range(c):
            lengths[i, i] = 0.0
            for j in range(i + 1, c):
                if _visible(self.obstacles, corners[i], corners[j], self.distance):
                    lengths[i, j] = lengths[j, i] = float(np.linalg.norm(corners[i] - corners[j]))
        object.__setattr__(self, "corners", corners)
        object.__setattr__(self, "lengths", lengths)

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """Waypoints ``(W, 2)`` after ``start`` up to and including ``goal``, or None."""
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        m = self.obstacles
        need_start = min(self.distance, m.signed_distance(start))
        need_goal = min(self.distance, m.signed_distance(goal))
        if _visible(m, start, goal, min(need_start, need_goal)):
            return goal[None].copy()
        c = len(self.corners)
        from_start = np.array([np.linalg.norm(k - start) if _visible(m, start, k, need_start) else np.inf
                               for k in self.corners]).reshape(c)
        to_goal = np.array([np.linalg.norm(k - goal) if _visible(m, k, goal, need_goal) else np.inf
                            for k in self.corners]).reshape(c)
        # Dijkstra over the corners; node c is the goal.
        best = np.append(from_start, np.inf)
        previous = np.full(c + 1, -1)
        done = np.zeros(c + 1, dtype=bool)
        queue = [(float(best[k]), k) for k in range(c) if np.isfinite(best[k])]
        heapq.heapify(queue)
        while queue:
            cost, k = heapq.heappop(queue)
            if done[k]:
                continue
            done[k] = True
            if k == c:
                break
            steps = np.append(self.lengths[k], to_goal[k])
            better = np.flatnonzero(cost + steps < best)
            for j in better:
                best[j] = cost + steps[j]
                previous[j] = k
                heapq.heappush(queue, (float(best[j]), int(j)))
        if not np.isfinite(best[c]):
            return None
        path, k = [goal], int(previous[c])
        while k >= 0:
            path.append(self.corners[k])
            k = int(previous[k])
        return np.array(path[::-1])


class RoutePlanner:
    """Routes for many agents on one map: the visibility graph of each clearance is built
    the first time it is needed and kept."""

    def __init__(self, obstacles: ObstacleMap, params: RouteParams = RouteParams()) -> None:
        self.obstacles = obstacles
        self.params = params
        self._graphs: dict[tuple[float, float], VisibilityGraph] = {}

    def graph(self, distance: float, turn: float = 0.0) -> VisibilityGraph:
        key = (distance, turn if turn > distance else 0.0)
        if key not in self._graphs:
            self._graphs[key] = VisibilityGraph(self.obstacles, *key)
        return self._graphs[key]

    def route(self, start: np.ndarray, goal: np.ndarray, radius: float, turn_radius: float = 0.0) -> np.ndarray:
        """Waypoints ``(W, 2)`` [m] from ``start`` (excluded) to ``goal`` (the last) for a disc
        of ``radius`` [m] that turns no tighter than ``turn_radius`` [m] (0: on the spot);
        raises :class:`NoRoute` when there is none."""
        start, goal = np.asarray(start, float)[:2], np.asarray(goal, float)[:2]
        if not self.obstacles:
            return goal[None].copy()
        for distance in dict.fromkeys((radius + self.params.clearance, radius)):
            for turn in dict.fromkeys((turn_radius, 0.0)):  # round corners it can turn, else as tight as needed
                path = self.graph(distance, turn).shortest_path(start, goal)
                if path is not None:
                    return path
        raise NoRoute(f"no route from ({start[0]:g}, {start[1]:g}) to ({goal[0]:g}, {goal[1]:g}) "
                      f"keeps a disc of radius {radius:g} m off the obstacles")


def plan_routes(obstacles: ObstacleMap, starts: np.ndarray, goals: np.ndarray, radii: np.ndarray,
                params: RouteParams = RouteParams()) -> list[np.ndarray]:
    """One route per agent (:meth:`RoutePlanner.route`); ``NoRoute`` names the agent."""
    planner = RoutePlanner(obstacles, params)
    routes = []
    for i, (start, goal, radius) in enumerate(zip(np.asarray(starts, float), np.asarray(goals, float),
                                                  np.broadcast_to(np.asarray(radii, float), len(starts)))):
        try:
            routes.append(planner.route(start, goal, float(radius)))
        except NoRoute as err:
            raise NoRoute(f"agent {i}: {err}", agent=i) from None
    return routes


def route_length(start: np.ndarray, route: np.ndarray) -> float:
    """[m] length of the polyline from ``start`` through the waypoints of ``route``."""
    return float(np.sum(np.linalg.norm(np.diff(np.vstack([np.asarray(start, float)[:2], route]), axis=0), axis=1)))


def advance(obstacles: ObstacleMap, route: np.ndarray, index: int, position: np.ndarray, radius: float,
            params: RouteParams = RouteParams()) -> int:
    """The index of the waypoint to aim at next, from ``index``: past each waypoint the
    agent at ``position`` has passed (it is beyond the line through the waypoint square to
    the route's next leg) with the next waypoint in sight: the segment to it keeps
    ``radius + clearance`` from the obstacles (or, for an agent closer to one than that, as
    much as it keeps now, and at least ``radius``), or has reached (come within ``radius``
    of) with the next waypoint in reach: the segment keeps ``radius`` (or what the agent
    keeps now, if less). Never goes back; the last waypoint is the goal. So a waypoint
    aimed at is always one the agent can drive straight to, if the one before was.

    Cost: a few float operations a tick, and a segment test against the obstacle edges only
    once the agent has reached or passed its waypoint."""
    px, py = float(position[0]), float(position[1])
    last = len(route) - 1
    distance = None
    while index < last:
        hx, hy = float(route[index, 0]), float(route[index, 1])
        ax, ay = float(route[index + 1, 0]), float(route[index + 1, 1])
        tx, ty = px - hx, py - hy  # from the waypoint to the agent
        reached = math.sqrt(tx * tx + ty * ty) <= radius
        passed = tx * (ax - hx) + ty * (ay - hy) > 0.0
        if not (reached or passed):
            break
        here = np.array([px, py])
        if distance is None:
            distance = obstacles.signed_distance(here)
        need = max(radius, min(radius + params.clearance, distance)) if passed else min(radius, distance)
        if not _visible(obstacles, here, route[index + 1], need):
            break
        index += 1
    return index


def remaining_lengths(route: np.ndarray) -> np.ndarray:
    """``(W,)`` [m] the length of the route from each waypoint on to its last (the goal)."""
    legs = np.linalg.norm(np.diff(route, axis=0), axis=1)
    return np.append(np.cumsum(legs[::-1])[::-1], 0.0)


class RouteFollower:
    """Each agent's route and the waypoint it aims at now: what the policy (or ``orca``'s
    preferred velocity) steers to instead of the goal. The route is planned the first time
    an agent is seen, from where it is then (its start), and again when its goal changes;
    :func:`advance` moves it on. Without obstacles the target is the goal.

    **Planning again.** An agent that can no longer see the waypoint it aims at (its disc
    would cross an obstacle on the straight way there: the crowd has pushed it into a
    corridor its route went round, or round the far side of a wall) plans again from where
    it is. The test is exact but rarely made: the clearance of the segment to the waypoint
    changes by no more than the agent moves, so after a test that found ``c`` m the next is
    due only once the agent has moved ``c - radius`` from where it was tested."""

    def __init__(self, obstacles: ObstacleMap, radii: np.ndarray | float, params: RouteParams = RouteParams(),
                 turn_radii: np.ndarray | float = 0.0) -> None:
        self.obstacles = obstacles
        self.radii = np.asarray(radii, dtype=float).reshape(-1)  #: [m] one per agent, or one for all
        #: [m] how tight each agent turns (0: on the spot), one per agent or one for all: the routes' corners
        self.turn_radii = np.asarray(turn_radii, dtype=float).reshape(-1)
        self.params = params
        self.planner = RoutePlanner(obstacles, params)
        self.routes: list[np.ndarray] = []
        self.replans = 0  #: routes planned again from where an agent had been pushed
        self.fast = True  #: use the compiled step where built (False: :meth:`targets_reference`)
        # Per agent, one row (the compiled step's layout, rlorca/_routes.h): the waypoint aimed
        # at, where it was last seen from and how far the agent may move from there and still
        # see it [m], whether the last plan found a route, the goal planned for, where its route
        # lies in the packed routes, its radius.
        self._state = np.zeros((0, _COLUMNS))
        self._rest: list[np.ndarray] = []  # per agent, the route's length left from each waypoint
        self._packed = np.zeros((0, 3))  # every route's waypoints and lengths left, one after another
        self._stale = True  # a route changed since they were packed
        self._flags = np.zeros(0, dtype=np.uint8)
        self._has_map = bool(obstacles)

    def _resize(self, goals: np.ndarray) -> None:
        n = len(goals)
        self.routes = [goals[i, None].copy() for i in range(n)]
        self._state = np.zeros((n, _COLUMNS))
        self._state[:, _MARGIN] = -1.0
        self._state[:, _ROUTABLE] = 1.0
        self._state[:, _GOAL:_GOAL + 2] = np.nan
        self._state[:, _RADIUS] = np.broadcast_to(self.radii, n)
        self._rest = [np.zeros(1) for _ in range(n)]
        self._flags = np.zeros(n, dtype=np.uint8)
        self._stale = True

    @property
    def index(self) -> np.ndarray:
        """``(N,)`` the waypoint each agent aims at (a view: whole numbers as floats)."""
        return self._state[:, _INDEX]

    @property
    def goals(self) -> np.ndarray:
        """``(N, 2)`` [m] the goal each agent's route leads to (NaN: none planned yet; a view)."""
        return self._state[:, _GOAL:_GOAL + 2]

    @property
    def routable(self) -> np.ndarray:
        """``(N,)`` whether the last plan found a route (if not: the agent steers at its goal)."""
        return self._state[:, _ROUTABLE] != 0.0

    @property
    def _tested(self) -> np.ndarray:
        return self._state[:, _TESTED:_TESTED + 2]

    @property
    def _margin(self) -> np.ndarray:
        return self._state[:, _MARGIN]

    def _pack(self) -> None:
        """Every route, with its lengths left, into one array for the compiled step."""
        counts = np.array([len(r) for r in self.routes], dtype=float)
        self._state[:, _COUNT] = counts
        self._state[:, _START] = np.cumsum(counts) - counts
        self._packed = np.ascontiguousarray(np.vstack([np.column_stack([r, rest])
                                                       for r, rest in zip(self.routes, self._rest)]))
        self._stale = False

    def targets(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """``(N, 2)`` [m] the waypoint each agent at ``positions (N, 2)`` bound for ``goals
        (N, 2)`` aims at. Compiled where built (``rlorca/_routes.h``, one call for every agent:
        :meth:`targets_reference`'s step, the same arithmetic; a test holds them equal), with
        the planning, where a new goal or a lost waypoint needs it, in Python."""
        if not (_FAST and self.fast):
            return self.targets_reference(positions, goals)
        goals = np.ascontiguousarray(goals, dtype=float)
        if not self._has_map:
            return goals
        n = len(goals)
        if len(self.routes) != n:
            self._resize(goals)
        if self._stale:
            self._pack()
        here = np.ascontiguousarray(np.asarray(positions, dtype=float)[:, :2])
        out = np.empty((n, 2))
        m, flags = self.obstacles, self._flags
        if not _kernel.route_targets(m.edges, m.polygon_of, self._packed, self._state, here, goals, out, flags,
                                     self.params.clearance, 0, n):
            return out
        new = np.flatnonzero(flags == 1)
        for i in new.tolist():  # a new (or first) goal: plan, then step
            self._plan(i, here[i], goals[i], float(self._state[i, _RADIUS]))
            self._state[i, _GOAL:_GOAL + 2] = goals[i]
        if len(new):
            self._pack()
            for i in new.tolist():
                _kernel.route_targets(m.edges, m.polygon_of, self._packed, self._state, here, goals, out, flags,
                                      self.params.clearance, i, i + 1)
        for i in np.flatnonzero(flags == 2).tolist():  # lost sight of its waypoint: plan again from here
            self.replans += 1
            self._plan(i, here[i], goals[i], float(self._state[i, _RADIUS]))
            out[i] = self._aim(i, here[i])
        return out

    def targets_reference(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """:meth:`targets` in Python: :func:`advance`, the sight test and the aim, agent by
        agent."""
        goals = np.asarray(goals, dtype=float)
        if not self.obstacles:
            return goals
        positions = np.asarray(positions, dtype=float)
        if len(self.routes) != len(goals):
            self._resize(goals)
        out = np.empty_like(goals)
        for i in range(len(goals)):
            radius = float(self.radii[i if len(self.radii) > 1 else 0])
            here = positions[i, :2]
            if goals[i, 0] != self.goals[i, 0] or goals[i, 1] != self.goals[i, 1]:  # new (or first) goal
                self._plan(i, here, goals[i], radius)
                self.goals[i] = goals[i]
            before = int(self.index[i])
            self.index[i] = advance(self.obstacles, self.routes[i], before, here, radius, self.params)
            if self.index[i] != before:
                self._margin[i] = -1.0  # a new waypoint: test it
            if self.routable[i] and not self._sees(i, here, radius):
                self.replans += 1
                self._plan(i, here, goals[i], radius)
            out[i] = self._aim(i, here)
        return out

    def _aim(self, i: int, here: np.ndarray) -> np.ndarray:
        """Agent ``i``'s target: its waypoint's direction, at the distance left along the
        route (the goal itself on the last leg)."""
        k = int(self.index[i])
        waypoint = self.routes[i][k]
        if k == len(self.routes[i]) - 1:
            return waypoint
        dx, dy = float(waypoint[0]) - float(here[0]), float(waypoint[1]) - float(here[1])
        gap = math.sqrt(dx * dx + dy * dy)
        if gap == 0.0:
            return waypoint
        scale = (gap + float(self._rest[i][k])) / gap
        return np.array([float(here[0]) + dx * scale, float(here[1]) + dy * scale])

    def _sees(self, i: int, here: np.ndarray, radius: float) -> bool:
        """Whether agent ``i`` at ``here`` can drive straight to its waypoint: the segment
        keeps ``radius`` from the obstacles (or, closer to one than that, what it keeps)."""
        tx, ty = float(here[0]) - self._tested[i, 0], float(here[1]) - self._tested[i, 1]
        if math.sqrt(tx * tx + ty * ty) < self._margin[i]:
            return True  # still seen: it has not moved far enough to lose sight of it
        clearance = self.obstacles.segment_clearance(here, self.routes[i][int(self.index[i])])
        need = min(radius, self.obstacles.signed_distance(here)) if clearance < radius else radius
        self._tested[i], self._margin[i] = here, clearance - radius
        return clearance >= need - _SLACK

    def _plan(self, i: int, here: np.ndarray, goal: np.ndarray, radius: float) -> None:
        turn = float(self.turn_radii[i if len(self.turn_radii) > 1 else 0])
        try:
            self.routes[i], self._state[i, _ROUTABLE] = self.planner.route(here, goal, radius, turn), 1.0
        except NoRoute:  # pushed where no route leads: steer at the goal (and stop planning)
            self.routes[i], self._state[i, _ROUTABLE] = np.array(goal, dtype=float)[None, :2], 0.0
        self._rest[i] = remaining_lengths(self.routes[i])
        self._state[i, _INDEX], self._state[i, _MARGIN], self._stale = 0.0, -1.0, True

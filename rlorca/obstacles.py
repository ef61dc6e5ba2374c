"""Static obstacles: closed polygons, their distances, and their ORCA half-planes.

An obstacle is a simple polygon (convex or not) given by its vertices **counter-clockwise**,
so that the solid inside lies to the left of every edge, RVO2's convention. :class:`Polygon`
validates one (at least 3 vertices, finite, no repeated vertex, not self-intersecting,
counter-clockwise); :class:`ObstacleMap` holds all of a run's polygons as flat arrays of
vertices, each with its edge to the next vertex, built once.

:func:`obstacle_lines` gives an agent the ORCA half-planes of the obstacle edges in its range,
as RVO2's ``Agent::computeNewVelocity`` computes them: obstacles do not move and do not
avoid, so the agent takes the whole avoidance, with its own horizon ``time_horizon_obst``.
The half-planes use :class:`rlorca.orca.Lines`' convention (permitted side to the left of
the direction) and constrain the agent's own velocity [m/s], like the agents' lines.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rlorca.orca import Lines

try:  # the compiled distances (rlorca/_kernel.c), built on install
    from rlorca import _kernel
except ImportError:  # pragma: no cover - an unbuilt checkout: the numpy references
    _kernel = None
_FAST = _kernel is not None and hasattr(_kernel, "segment_clearance") and hasattr(_kernel, "signed_distance")

RVO_EPSILON = 1e-5  # [m/s] RVO2's tolerance in the "already covered" test
STRAIGHT_TOLERANCE = 1e-6  # sine of a turn below which a vertex counts as straight (convex)


def _cross(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


def _touching(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Whether the closed segment p-q shares a point with each segment ``r[k]``-``s[k]``."""
    def orient(a, b, c):  # sign of the turn a -> b -> c
        return np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))

    def within(a, b, c):  # c, collinear with a-b, lies in the box of a-b
        return ((np.minimum(a[..., 0], b[..., 0]) <= c[..., 0]) & (c[..., 0] <= np.maximum(a[..., 0], b[..., 0]))
                & (np.minimum(a[..., 1], b[..., 1]) <= c[..., 1]) & (c[..., 1] <= np.maximum(a[..., 1], b[..., 1])))

    d1, d2, d3, d4 = orient(p, q, r), orient(p, q, s), orient(r, s, p), orient(r, s, q)
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)
    return (proper | ((d1 == 0) & within(p, q, r)) | ((d2 == 0) & within(p, q, s))
            | ((d3 == 0) & within(r, s, p)) | ((d4 == 0) & within(r, s, q)))


@dataclass(frozen=True)
class Polygon:
    """A solid, simple polygon: ``vertices (V, 2)`` [m], counter-clockwise, V >= 3.

    Raises ValueError, saying what is wrong, for fewer than 3 vertices, non-finite
    coordinates, a vertex repeated, edges that cross or touch other than at their shared
    vertex, or clockwise order. Collinear vertices are allowed (RVO2 treats them as convex)."""

    vertices: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1:] != (2,):
            raise ValueError(f"vertices must be a list of [x, y] pairs, got shape {v.shape}")
        n = len(v)
        if n < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {n}")
        if not np.all(np.isfinite(v)):
            raise ValueError("vertices must be finite numbers")
        _, first, counts = np.unique(v, axis=0, return_index=True, return_counts=True)
        if np.any(counts > 1):
            j = int(np.min(np.setdiff1d(np.arange(n), first)))
            i = int(np.flatnonzero(np.all(v[:j] == v[j], axis=1))[0])
            raise ValueError(f"vertex {j} repeats vertex {i} at ({v[i][0]:g}, {v[i][1]:g})")
        ends = np.roll(v, -1, axis=0)
        for i in range(n):
            # Adjacent edges share one vertex; they must not fold back onto each other.
            a, shared, b = v[i - 1], v[i], ends[i]
            if _cross(*(a - shared), *(b - shared)) == 0 and np.dot(a - shared, b - shared) > 0:
                raise ValueError(f"edges {(i - 1) % n} and {i} fold back onto each other at "
                                 f"({shared[0]:g}, {shared[1]:g})")
            later = np.arange(i + 2, n if i > 0 else n - 1)  # the edges that share no vertex with edge i
            hit = later[_touching(v[i], ends[i], v[later], ends[later])]
            if len(hit):
                j = int(hit[0])
                raise ValueError(f"the polygon intersects itself: edge {i} (vertex {i} to "
                                 f"{(i + 1) % n}) meets edge {j} (vertex {j} to {(j + 1) % n})")
        if self.signed_area_of(v) < 0:
            raise ValueError("vertices are clockwise; list them counter-clockwise "
                             "(the solid is to the left of each edge)")
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)

    @staticmethod
    def signed_area_of(v: np.ndarray) -> float:
        """[m^2] the shoelace area, positive for counter-clockwise vertices."""
        x, y = v[:, 0], v[:, 1]
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))

    @property
    def area(self) -> float:
        return self.signed_area_of(self.vertices)

    def to_list(self) -> list[list[float]]:
        return self.vertices.tolist()


@dataclass(frozen=True)
class ObstacleMap:
    """Every obstacle of a run as flat arrays, one entry per vertex and the edge leaving it.

    ``points (V, 2)`` [m] the vertices; ``next_`` / ``prev (V,)`` the neighbouring vertex on
    the same polygon; ``directions (V, 2)`` the unit direction of the edge from a vertex to
    its next; ``convex (V,)`` whether the polygon turns left (or goes straight) there;
    ``polygon_of (V,)`` which polygon a vertex belongs to."""

    polygons: tuple[Polygon, ...]
    points: np.ndarray = field(init=False, repr=False)
    next_: np.ndarray = field(init=False, repr=False)
    prev: np.ndarray = field(init=False, repr=False)
    directions: np.ndarray = field(init=False, repr=False)
    convex: np.ndarray = field(init=False, repr=False)
    polygon_of: np.ndarray = field(init=False, repr=False)
    edges: np.ndarray = field(init=False, repr=False)
    """``(V, 4)`` [m] each edge as its vertex and the next, for the compiled distances."""

    def __post_init__(self) -> None:
        polygons = tuple(p if isinstance(p, Polygon) else Polygon(p) for p in self.polygons)
        object.__setattr__(self, "polygons", polygons)
        points, nxt, prv, owner = [], [], [], []
        for k, poly in enumerate(polygons):
            base, n = len(points), len(poly.vertices)
            points.extend(poly.vertices)
            nxt.extend(base + (i + 1) % n for i in range(n))
            prv.extend(base + (i - 1) % n for i in range(n))
            owner.extend([k] * n)
        pts = np.array(points, dtype=float).reshape(-1, 2)
        nxt_a, prv_a = np.array(nxt, dtype=np.int64), np.array(prv, dtype=np.int64)
        edge = pts[nxt_a] - pts if len(pts) else pts
        length = np.linalg.norm(edge, axis=1)
        directions = edge / length[:, None] if len(pts) else edge
        incoming = pts - pts[prv_a] if len(pts) else pts
        turn = incoming[:, 0] * edge[:, 1] - incoming[:, 1] * edge[:, 0]
        # Straight on (sine of the turn within STRAIGHT_TOLERANCE) counts as convex, as in RVO2.
        straight = STRAIGHT_TOLERANCE * np.linalg.norm(incoming, axis=1) * length if len(pts) else turn
        values = {"points": pts, "next_": nxt_a, "prev": prv_a, "directions": directions,
                  "convex": turn >= -straight, "polygon_of": np.array(owner, dtype=np.int64),
                  "edges": np.ascontiguousarray(np.column_stack([pts, pts[nxt_a]]).reshape(-1, 4))}
        for name, value in values.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def of(cls, polygons: Sequence[Polygon | Sequence[Sequence[float]]]) -> "ObstacleMap":
        return cls(tuple(polygons))

    def __bool__(self) -> bool:
        return bool(self.polygons)

    @property
    def edge_count(self) -> int:
        return len(self.points)

    def signed_distances(self, positions: np.ndarray) -> np.ndarray:
        """[m] distance from each of ``positions (..., 2)`` to the nearest obstacle, negative
        inside one (minus the depth); +inf with no obstacles. Shape ``(...)``."""
        positions = np.asarray(positions, dtype=float)
        if not self.polygons:
            return np.full(positions.shape[:-1], np.inf)
        return np.min(self.polygon_distances(positions), axis=-1)

    def signed_distance(self, position: np.ndarray) -> float:
        """[m] :meth:`signed_distances` of one point ``(2,)``, compiled where built (the
        same arithmetic; a test holds them equal)."""
        if not self.polygons:
            return math.inf
        if _FAST:
            return _kernel.signed_distance(self.edges, self.polygon_of, float(position[0]), float(position[1]))
        return float(self.signed_distances(np.asarray(position, dtype=float)[:2]))

    def polygon_distances(self, positions: np.ndarray) -> np.ndarray:
        """[m] signed distance ``(..., P)`` from each position to each polygon's boundary,
        negative inside it."""
        positions = np.asarray(positions, dtype=float)
        a = self.points
        b = self.points[self.next_]
        ab = b - a
        rel = positions[..., None, :] - a  # (..., V, 2)
        s = np.clip(np.einsum("...vi,vi->...v", rel, ab) / np.einsum("vi,vi->v", ab, ab), 0.0, 1.0)
        gap = rel - s[..., None] * ab
        edge_dist = np.sqrt(np.einsum("...vi,...vi->...v", gap, gap))
        # Crossing number: the edges whose y-span holds the point and which pass right of it.
        py, px = positions[..., None, 1], positions[..., None, 0]
        straddle = (a[:, 1] > py) != (b[:, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = a[:, 0] + (py - a[:, 1]) * ab[:, 0] / ab[:, 1]
        crossing = straddle & (px < x_at)
        count = len(self.polygons)
        shape = positions.shape[:-1] + (count,)
        dist = np.full(shape, np.inf)
        inside = np.zeros(shape, dtype=bool)
        for k in range(count):
            mine = self.polygon_of == k
            dist[..., k] = np.min(edge_dist[..., mine], axis=-1)
            inside[..., k] = np.sum(crossing[..., mine], axis=-1) % 2 == 1
        return np.where(inside, -dist, dist)

    def segment_clearance(self, a: np.ndarray, b: np.ndarray) -> float:
        """[m] the smallest distance between the segment ``a``-``b`` and any obstacle edge;
        0 when it crosses one (a segment from outside that crosses no edge stays outside).
        Compiled where built: :meth:`segment_clearance_reference`, term for term."""
        if not self.polygons:
            return math.inf
        if _FAST:
            return _kernel.segment_clearance(self.edges, float(a[0]), float(a[1]), float(b[0]), float(b[1]))
        return self.segment_clearance_reference(a, b)

    def segment_clearance_reference(self, a: np.ndarray, b: np.ndarray) -> float:
        """:meth:`segment_clearance` in numpy."""
        if not self.polygons:
            return math.inf
        p, q = np.asarray(a, float), np.asarray(b, float)
        r, s = self.points, self.points[self.next_]
        d = q - p
        e = s - r
        cross_de = d[0] * e[:, 1] - d[1] * e[:, 0]
        rp = r - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (rp[:, 0] * e[:, 1] - rp[:, 1] * e[:, 0]) / cross_de
            u = (rp[:, 0] * d[1] - rp[:, 1] * d[0]) / cross_de
        if np.any((cross_de != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)):
            return 0.0
        best = min(_point_segments(p, r, s).min(), _point_segments(q, r, s).min())
        if np.any(d != 0):
            best = min(best, _point_segments_many(r, p, q).min(), _point_segments_many(s, p, q).min())
        return float(best)

    def edges_in_range(self, position: np.ndarray, range_: float) -> list[tuple[float, int]]:
        """RVO2's obstacle neighbours of an agent at ``position``: the edges strictly closer
        than ``range_`` [m] whose line the agent is strictly to the right of (outside),
        as ``(squared distance, vertex index)`` nearest first (ties: lower index first)."""
        if not self.polygons:
            return []
        px, py = float(position[0]), float(position[1])
        a = self.points
        b = self.points[self.next_]
        ab = b - a
        rel_x, rel_y = px - a[:, 0], py - a[:, 1]
        left_of = ab[:, 0] * rel_y - ab[:, 1] * rel_x
        length_sq = ab[:, 0] ** 2 + ab[:, 1] ** 2
        r = (rel_x * ab[:, 0] + rel_y * ab[:, 1]) / length_sq
        s = np.clip(r, 0.0, 1.0)
        gx, gy = rel_x - s * ab[:, 0], rel_y - s * ab[:, 1]
        dist_sq = gx * gx + gy * gy
        chosen = np.flatnonzero((left_of < 0.0) & (dist_sq < range_ * range_))
        order = np.lexsort((chosen, dist_sq[chosen]))
        return [(float(dist_sq[chosen[k]]), int(chosen[k])) for k in order]


def _point_segments(p: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Distance from the point ``p`` to each segment ``r[k]``-``s[k]``."""
    e = s - r
    rel = p - r
    t = np.clip(np.einsum("ki,ki->k", rel, e) / np.einsum("ki,ki->k", e, e), 0.0, 1.0)
    gap = rel - t[:, None] * e
    return np.sqrt(np.einsum("ki,ki->k", gap, gap))


def _point_segments_many(points: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance from each of ``points (K, 2)`` to the one segment ``p``-``q``."""
    e = q - p
    rel = points - p
    t = np.clip(rel @ e / float(e @ e), 0.0, 1.0)
    gap = rel - t[:, None] * e
    return np.sqrt(np.einsum("ki,ki->k", gap, gap))


def default_obstacle_range(time_horizon_obst: float, max_speed: float, radius: float) -> float:
    """[m] RVO2's obstacle range: no edge farther than this can be reached within the horizon."""
    return time_horizon_obst * max_speed + radius


def obstacle_lines(
    position: Sequence[float],
    velocity: Sequence[float],
    radius: float,
    obstacles: ObstacleMap,
    time_horizon_obst: float,
    range_: float,
    edges: Sequence[int] | None = None,
    push_rate: float = 0.0,
) -> Lines:
    """The ORCA half-planes ``(K, 2)`` of the obstacle edges within ``range_`` [m] of an
    agent at ``position`` [m] moving at ``velocity`` [m/s], with disc ``radius`` [m], as
    RVO2 computes them (``Agent::computeNewVelocity``, obstacle part), nearest edge first.

    Collisions within ``time_horizon_obst`` [s] are avoided. An edge whose velocity obstacle
    the lines so far already exclude adds none, nor do edges hidden behind a non-convex
    vertex; an agent already touching an edge or a vertex gets a half-plane through zero
    velocity that lets it only move away; with ``push_rate`` [1/s] above RVO2's 0, away at
    least ``push_rate`` times its depth inside the disc (so an agent that the linearised
    decision lets creep inwards is pushed back out). ``edges``: the edges (by first vertex) to take,
    in this order, instead of :meth:`ObstacleMap.edges_in_range` (whose order among equally
    near edges is by index, RVO2's by its k-d tree)."""
    px, py = float(position[0]), float(position[1])
    vx, vy = float(velocity[0]), float(velocity[1])
    inv_tau = 1.0 / time_horizon_obst
    radius_sq = radius * radius
    pts, nxt, prv, dirs, convex = obstacles.points, obstacles.next_, obstacles.prev, obstacles.directions, obstacles.convex
    lines: list[tuple[float, float, float, float]] = []  # (point x, point y, direction x, direction y)

    def covered(r1x, r1y, r2x, r2y) -> bool:
        for lx, ly, dx, dy in lines:
            if (_cross(inv_tau * r1x - lx, inv_tau * r1y - ly, dx, dy) - inv_tau * radius >= -RVO_EPSILON
                    and _cross(inv_tau * r2x - lx, inv_tau * r2y - ly, dx, dy) - inv_tau * radius >= -RVO_EPSILON):
                return True
        return False

    def leg_left(rx, ry, dist_sq):  # direction of the left tangent from the agent to the disc at r
        leg = math.sqrt(dist_sq - radius_sq)
        return (rx * leg - ry * radius) / dist_sq, (rx * radius + ry * leg) / dist_sq

    def leg_right(rx, ry, dist_sq):
        leg = math.sqrt(dist_sq - radius_sq)
        return (rx * leg + ry * radius) / dist_sq, (-rx * radius + ry * leg) / dist_sq

    if edges is None:
        edges = [v for _, v in obstacles.edges_in_range((px, py), range_)]
    for v1 in edges:
        v1 = int(v1)
        v2 = int(nxt[v1])
        r1x, r1y = pts[v1, 0] - px, pts[v1, 1] - py
        r2x, r2y = pts[v2, 0] - px, pts[v2, 1] - py
        if covered(r1x, r1y, r2x, r2y):
            continue
        dist_sq1 = r1x * r1x + r1y * r1y
        dist_sq2 = r2x * r2x + r2y * r2y
        ex, ey = pts[v2, 0] - pts[v1, 0], pts[v2, 1] - pts[v1, 1]
        s = (-r1x * ex - r1y * ey) / (ex * ex + ey * ey)
        gx, gy = -r1x - s * ex, -r1y - s * ey
        dist_sq_line = gx * gx + gy * gy

        # Already touching: a vertex or the edge itself. Only moving away is permitted.
        if s < 0.0 and dist_sq1 <= radius_sq:
            if convex[v1]:
                n = math.sqrt(dist_sq1)
                push = push_rate * (radius - n) / n  # along -r1, away from the vertex
                lines.append((-r1x * push, -r1y * push, -r1y / n, r1x / n))
            continue
        if s > 1.0 and dist_sq2 <= radius_sq:
            # The next edge handles it unless the agent is in front of that edge.
            if convex[v2] and _cross(r2x, r2y, dirs[v2, 0], dirs[v2, 1]) >= 0.0:
                n = math.sqrt(dist_sq2)
                push = push_rate * (radius - n) / n
                lines.append((-r2x * push, -r2y * push, -r2y / n, r2x / n))
            continue
        if 0.0 <= s <= 1.0 and dist_sq_line <= radius_sq:
            push = push_rate * (radius - math.sqrt(dist_sq_line))  # along the edge's outward normal
            lines.append((dirs[v1, 1] * push, -dirs[v1, 0] * push, -dirs[v1, 0], -dirs[v1, 1]))
            continue

        # No contact: the legs of the velocity obstacle. Seen obliquely, both legs come
        # from one vertex; at a non-convex vertex, a leg extends the cut-off line.
        if s < 0.0 and dist_sq_line <= radius_sq:
            if not convex[v1]:
                continue
            v2 = v1
            left, right = leg_left(r1x, r1y, dist_sq1), leg_right(r1x, r1y, dist_sq1)
        elif s > 1.0 and dist_sq_line <= radius_sq:
            if not convex[v2]:
                continue
            v1 = v2
            left, right = leg_left(r2x, r2y, dist_sq2), leg_right(r2x, r2y, dist_sq2)
        else:
            left = leg_left(r1x, r1y, dist_sq1) if convex[v1] else (-dirs[v1, 0], -dirs[v1, 1])
            right = leg_right(r2x, r2y, dist_sq2) if convex[v2] else (dirs[v1, 0], dirs[v1, 1])

        # A leg may not point into the neighbouring edge at a convex vertex: that edge's
        # cut-off takes over, and a velocity projected onto such a foreign leg adds nothing.
        left_foreign = right_foreign = False
        before = int(prv[v1])
        if convex[v1] and _cross(left[0], left[1], -dirs[before, 0], -dirs[before, 1]) >= 0.0:
            left, left_foreign = (-dirs[before, 0], -dirs[before, 1]), True
        if convex[v2] and _cross(right[0], right[1], dirs[v2, 0], dirs[v2, 1]) <= 0.0:
            right, right_foreign = (dirs[v2, 0], dirs[v2, 1]), True

        # Cut-off centres: the vertices seen from the agent, scaled by 1 / tau.
        lcx, lcy = inv_tau * (pts[v1, 0] - px), inv_tau * (pts[v1, 1] - py)
        rcx, rcy = inv_tau * (pts[v2, 0] - px), inv_tau * (pts[v2, 1] - py)
        cx, cy = rcx - lcx, rcy - lcy
        one_vertex = v1 == v2
        t = 0.5 if one_vertex else ((vx - lcx) * cx + (vy - lcy) * cy) / (cx * cx + cy * cy)
        t_left = (vx - lcx) * left[0] + (vy - lcy) * left[1]
        t_right = (vx - rcx) * right[0] + (vy - rcy) * right[1]

        if (t < 0.0 and t_left < 0.0) or (one_vertex and t_left < 0.0 and t_right < 0.0):
            lines.append(_circle_line(vx, vy, lcx, lcy, radius * inv_tau))
            continue
        if t > 1.0 and t_right < 0.0:
            lines.append(_circle_line(vx, vy, rcx, rcy, radius * inv_tau))
            continue

        # Otherwise onto the cut-off segment or a leg, whichever is nearest the velocity.
        inf = math.inf
        d_cut = inf if (t < 0.0 or t > 1.0 or one_vertex) else (vx - lcx - t * cx) ** 2 + (vy - lcy - t * cy) ** 2
        d_left = inf if t_left < 0.0 else (vx - lcx - t_left * left[0]) ** 2 + (vy - lcy - t_left * left[1]) ** 2
        d_right = inf if t_right < 0.0 else (vx - rcx - t_right * right[0]) ** 2 + (vy - rcy - t_right * right[1]) ** 2
        if d_cut <= d_left and d_cut <= d_right:
            dx, dy = -dirs[v1, 0], -dirs[v1, 1]
            lines.append((lcx - radius * inv_tau * dy, lcy + radius * inv_tau * dx, dx, dy))
        elif d_left <= d_right:
            if not left_foreign:
                dx, dy = left
                lines.append((lcx - radius * inv_tau * dy, lcy + radius * inv_tau * dx, dx, dy))
        elif not right_foreign:
            dx, dy = -right[0], -right[1]
            lines.append((rcx - radius * inv_tau * dy, rcy + radius * inv_tau * dx, dx, dy))

    arr = np.array(lines, dtype=float).reshape(-1, 4)
    return Lines(arr[:, :2].copy(), arr[:, 2:].copy())


def _circle_line(vx, vy, cx, cy, cut_radius):
    """The half-plane tangent to the cut-off circle (centre ``c``, radius ``cut_radius``)
    at the point nearest the velocity."""
    wx, wy = vx - cx, vy - cy
    norm = math.sqrt(wx * wx + wy * wy)
    if norm == 0.0:  # the velocity is the centre itself: push back towards zero velocity
        wx, wy, norm = -cx, -cy, math.sqrt(cx * cx + cy * cy)
    ux, uy = wx / norm, wy / norm
    return cx + cut_radius * ux, cy + cut_radius * uy, uy, -ux

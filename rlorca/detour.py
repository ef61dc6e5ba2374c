"""Detours round parked agents: what an agent aims at when those that have arrived wall its
goal off.

An agent that has parked at its goal never moves again, and a bicycle does not step aside
as RVO2's holonomic discs do, so in a dense crowd the agents that have arrived become
static obstacles: walls of discs between the agents still driving and their goals. The
policy reacts to each neighbour alone and steers at the goal; ORCA keeps it off the wall,
and nothing brings it round, so it stops nose-on to the wall and backs off and comes back
to the same place (docs/density.md watched it happen). Round a static wall the answer is a
route (:mod:`rlorca.routes`); here the walls are the neighbours that have parked:

*An agent routes round the agents parked at their goals as it would round static
obstacles: when those it sees wall off the straight way to its goal, it aims its policy
along the shortest path round them.*

Parked: arrived at its own goal (within the arrival radius, for good: it holds there). The
decision is told it, not guessed: the simulator has every agent's arrival, and an agent
process gets its neighbours' in each view (``nbr_arrived``, docs/protocol.md), so the two
compute the same detour. Agents that have merely stopped are not walls: in a jam (the
centre of a circle, where everyone brakes together) they are the crowd, which clears when
they move, and routing round them is what jammed the results table's circle of 12 into a
ring (docs/density.md). That earlier form, detours round every neighbour slower than
``DecisionParams.standing_speed`` for agents on the move, is kept as
``RecoveryParams.detour_round = "standing"`` for the ablation.

Every agent that has not arrived and is not backing off takes the detour, moving or not: a
parked wall stays a wall whether the agent facing it stands or drives.

An agent knotted among others still driving (:mod:`rlorca.recovery`, "Knots": it stalled
nose to nose with one) takes the same detour with every neighbour it sees as a wall, for a
while; the simulator and an agent process pass it its walls alike.

The third form, ``RecoveryParams.detour_round = "priority"`` (off; docs/density.md), is for
the knots among agents still driving: *an agent also goes round a standing neighbour that
has priority over it*, where an agent's priority is a hash of the run's seed and its id
(:func:`priorities`, SplitMix64's mix as in :mod:`rlorca.nudge`; a bijection of the id, so
no two agents tie). Of two agents stopped nose to nose one goes round and the other waits,
and a ring of stopped agents has one, the highest, that goes round nobody in it, so
it cannot close the way the "standing" form closed the circle of 12. :func:`wall_mask` is
the rule; the walls it selects go to the same path search as parked ones.

Each parked neighbour j among the K an agent i sees (in the "standing" form: each one
slower than ``DecisionParams.standing_speed``) is a disc it must keep its centre out of, of radius ``r_i + r_j + 2 m`` (both
radii enlarged by the safety margin ``m``, as in the ORCA half-planes). If the segment from
the agent to its goal clears every such disc, the policy sees the goal. Otherwise the
shortest path is searched in the visibility graph of the discs, each replaced by the
regular polygon of :data:`SIDES` sides drawn round it (so a path between two corners of one
polygon never cuts its disc), and the policy is shown the goal moved to where the path
says it is: in the direction of the path's first leg, as far as the path is long (so the
action box still slows it for the real remaining distance, not for a waypoint). Discs that
hold the agent or its goal are left out (nothing round them helps), and where no path
exists the goal stays where it is.

It is a pure function of the snapshot the decision sees (own position, velocity and goal, the
neighbours' positions, velocities and radii), with the neighbours taken in id order, so
an agent process computes what the in-process simulator computes for it, to the bit.

:func:`detour_goal_reference` and :func:`shortest_path` are the definition, in numpy. The
search is compiled where the kernel is built (``rlorca/_detour.h``, the same arithmetic in
the same order): :func:`detour_goal` (an agent process's) and :func:`detour_goals` (the
simulator's, all the agents of a tick in one call) use it, and tests/test_detour.py holds
it to the reference bit for bit; where it is not built, they run the reference.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

try:  # the compiled search (rlorca/_detour.h in rlorca/_kernel.c), built on install
    from rlorca import _kernel
except ImportError:
    _kernel = None

_SLACK = 1e-9  # [m] rounding allowed in a clearance test


def priorities(seed: int, ids: np.ndarray) -> np.ndarray:
    """``(N,)`` uint64: the priorities of the agents ``ids (N,)`` in a run of ``seed`` for the
    "priority" form (the higher goes first): SplitMix64's mix of the mixed seed xor the id,
    computed alike wherever it is computed, distinct for distinct ids."""
    from rlorca.nudge import _MASK, _mix, _mix_array

    ids = np.asarray(ids, dtype=np.int64).astype(np.uint64)
    return _mix_array(np.uint64(_mix(int(seed) & _MASK)) ^ ids)


def wall_mask(nbr_velocities: np.ndarray, nbr_parked: np.ndarray, standing_speed: float,
              own_priority: np.uint64 | None = None, nbr_priorities: np.ndarray | None = None) -> np.ndarray:
    """``(M,)`` bool: which of an agent's M neighbours its detour goes round, given their
    velocities ``(M, 2)`` [m/s] and which have parked ``(M,)``: the parked ones, and, with
    priorities given (the "priority" form), also those slower than ``standing_speed`` whose
    priority is above the agent's own (the module's docstring)."""
    walls = np.asarray(nbr_parked, dtype=bool).reshape(-1)
    if nbr_priorities is None:
        return walls
    v = np.asarray(nbr_velocities, dtype=float).reshape(-1, 2)
    standing = v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] < standing_speed * standing_speed
    return walls | (standing & (np.asarray(nbr_priorities, dtype=np.uint64).reshape(-1) > np.uint64(own_priority)))


SIDES = 8  #: corners of the polygon that stands for each standing neighbour's disc in the search
_GROW = 1.0 + 1e-6  # a polygon's corners lie this much beyond its circumscribed radius
_RINGS: dict[int, np.ndarray] = {}


def _ring(sides: int) -> np.ndarray:
    """``(sides, 2)``: the unit directions from a disc's centre to its polygon's corners."""
    ring = _RINGS.get(sides)
    if ring is None:
        angles = 2.0 * math.pi * np.arange(sides) / sides
        ring = _RINGS[sides] = np.ascontiguousarray(np.stack([np.cos(angles), np.sin(angles)], axis=1))
    return ring


def _fast() -> bool:
    """Whether the compiled search is there (rlorca/_detour.h)."""
    return _kernel is not None and hasattr(_kernel, "detour_paths") and hasattr(_kernel, "detour_crowd")


def _segment_clearances(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """``(..., M)``: distance from each segment ``a -> b`` (``(..., 2)`` each) to each disc
    centre, minus the disc's radius."""
    ab = b - a
    length_sq = np.einsum("...i,...i->...", ab, ab)[..., None]
    rel = centres - a[..., None, :]  # (..., M, 2)
    t = np.einsum("...mi,...i->...m", rel, ab) / np.where(length_sq > 0.0, length_sq, 1.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a[..., None, :] + t[..., None] * ab[..., None, :]
    d = closest - centres
    return np.sqrt(np.einsum("...mi,...mi->...m", d, d)) - radii


def shortest_path(start: np.ndarray, goal: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                  sides: int = SIDES) -> tuple[np.ndarray, float] | None:
    """The shortest path from ``start (2,)`` to ``goal (2,)`` [m] keeping out of the discs
    ``centres (M, 2)``, ``radii (M,)`` (each grown to its circumscribed polygon of ``sides``
    corners): ``(first, length)``, the point its first leg leads to and its length [m], or
    None when there is none. ``start`` and ``goal`` must lie outside every disc."""
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    ring = _ring(sides)  # (S, 2)
    grown = radii / math.cos(math.pi / sides) * _GROW  # the polygon's corners lie this far out
    corners = (centres[:, None, :] + grown[:, None, None] * ring).reshape(-1, 2)
    free = np.all(np.linalg.norm(corners[:, None, :] - centres, axis=2) >= radii - _SLACK, axis=1)
    nodes = np.concatenate([start[None], goal[None], corners[free]])  # 0: start, 1: goal
    # A* from the start (node 0) to the goal (node 1), the straight distance to the goal as
    # its heuristic; a node's visible neighbours are found when it is expanded.
    v = len(nodes)
    ahead = np.linalg.norm(nodes - goal, axis=1)
    dist = np.full(v, np.inf)
    previous = np.full(v, -1)
    done = np.zeros(v, dtype=bool)
    dist[0] = 0.0
    heap = [(float(ahead[0]), 0)]
    while heap:
        _, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        if u == 1:
            break
        clear = np.all(_segment_clearances(nodes[u], nodes, centres, radii) >= -_SLACK, axis=1)
        through = dist[u] + np.linalg.norm(nodes - nodes[u], axis=1)
        for w in np.flatnonzero(clear & ~done & (through < dist)):
            dist[w], previous[w] = through[w], u
            heapq.heappush(heap, (float(through[w] + ahead[w]), int(w)))
    if not np.isfinite(dist[1]):
        return None
    node = 1
    while previous[node] != 0:
        node = int(previous[node])
    return nodes[node].copy(), float(dist[1])


def _along_path(position: np.ndarray, goal: np.ndarray, first: np.ndarray, length: float) -> np.ndarray:
    """The goal shown for a path round the walls whose first leg leads from ``position`` to
    ``first`` and whose length is ``length`` [m]: that far in the first leg's direction
    (``goal`` itself for a first leg too short to have one)."""
    leg = first - position
    norm = math.hypot(float(leg[0]), float(leg[1]))
    if norm < 1e-12:
        return goal
    return position + leg * (length / norm)


def _nothing_to_go_round(velocity, nbr_positions, nbr_parked, standing_speed: float) -> bool:
    """No neighbour at all, or the "standing" form for an agent that stands itself: the goal
    is shown as it is (the one early exit of the reference and the compiled path)."""
    vx, vy = float(velocity[0]), float(velocity[1])
    return len(nbr_positions) == 0 or (nbr_parked is None and vx * vx + vy * vy < standing_speed * standing_speed)


def detour_goal(position: np.ndarray, velocity: np.ndarray, goal: np.ndarray, radius: float,
                nbr_positions: np.ndarray, nbr_velocities: np.ndarray, nbr_radii: np.ndarray, standing_speed: float,
                safety_margin: float, nbr_parked: np.ndarray | None = None) -> np.ndarray:
    """:func:`detour_goal_reference`, the search compiled where built (bit for bit the same)."""
    if not _fast():
        return detour_goal_reference(position, velocity, goal, radius, nbr_positions, nbr_velocities, nbr_radii,
                                     standing_speed, safety_margin, nbr_parked)
    goal = np.asarray(goal, dtype=float)
    if _nothing_to_go_round(velocity, nbr_positions, nbr_parked, standing_speed):
        return goal
    position = np.asarray(position, dtype=float)
    nbr_positions = np.asarray(nbr_positions, dtype=float).reshape(-1, 2)
    m = len(nbr_positions)
    walls = np.empty(m + 1, dtype=bool)  # the agent itself (row 0) first, then its neighbours
    walls[0] = False
    if nbr_parked is None:
        nbr_velocities = np.asarray(nbr_velocities, dtype=float).reshape(-1, 2)
        walls[1:] = np.einsum("mi,mi->m", nbr_velocities, nbr_velocities) < standing_speed * standing_speed
    else:
        walls[1:] = np.asarray(nbr_parked, dtype=bool).reshape(-1)
    if not walls.any():
        return goal
    positions = np.empty((m + 1, 2))
    positions[0], positions[1:] = position, nbr_positions
    radii = np.empty(m + 1)
    radii[0], radii[1:] = float(radius), np.asarray(nbr_radii, dtype=float).reshape(-1)
    first, length, found = _paths(np.zeros(1, dtype=np.int64), positions, goal[None], radii,
                                  np.arange(1, m + 1, dtype=np.int64)[None], walls, safety_margin)
    return _along_path(position, goal, first[0], float(length[0])) if found[0] else goal


class OneDetour:
    """:func:`detour_goal` for one agent that picks the neighbours it goes round itself (an
    agent process, from each view as it came): its ``max_neighbours`` nearest strictly within
    ``sensing_range`` [m] (:func:`rlorca.neighbours.nearest_within`, the decision's choice),
    in id order, round the walls among them, for its ``radius`` [m] and ``safety_margin``
    [m]. Compiled where the kernel is built (``rlorca/_one_agent.h``'s OneDetour: the choice
    and the search in one call, its scratch kept between calls), else
    :meth:`goal_reference`, the definition; tests/test_agent.py holds them equal, bit for bit."""

    def __init__(self, radius: float, max_neighbours: int, sensing_range: float, safety_margin: float) -> None:
        self.radius, self.max_neighbours = float(radius), int(max_neighbours)
        self.sensing_range, self.safety_margin = float(sensing_range), float(safety_margin)
        self._one = None
        if _fast() and hasattr(_kernel, "OneDetour") and 1 <= self.max_neighbours <= 256:
            self._one = _kernel.OneDetour(self.radius, self.max_neighbours, self.sensing_range, self.safety_margin,
                                          _ring(SIDES), math.cos(math.pi / SIDES), _GROW, _SLACK)

    def goal(self, position: np.ndarray, goal: np.ndarray, nbr: np.ndarray, nbr_radii: np.ndarray | None,
             walls: np.ndarray) -> np.ndarray:
        """The goal ``(2,)`` shown to the policy of the agent at ``position`` (a float64
        vector, its first two entries) aiming at ``goal (2,)``, among the neighbours ``nbr (M,
        C)`` (rows ``[x, y, ...]``, a view's, in id order) of radii ``nbr_radii (M,)`` (None:
        its own radius) of which ``walls (M,)`` (bool, or M bytes) may be gone round: ``goal``
        itself (the object passed) when its way stays, else a new array."""
        if self._one is None:
            return self.goal_reference(position, goal, nbr, nbr_radii, walls)
        path = self._one.goal(position, goal, nbr, nbr_radii, walls)
        if path is None:
            return goal
        # _along_path, in floats (the same operations on the same numbers)
        x, y = float(position[0]), float(position[1])
        lx, ly = path[0] - x, path[1] - y
        norm = math.hypot(lx, ly)
        if norm < 1e-12:
            return goal
        scale = path[2] / norm
        return np.array([x + lx * scale, y + ly * scale])

    def goal_reference(self, position: np.ndarray, goal: np.ndarray, nbr: np.ndarray, nbr_radii: np.ndarray | None,
                       walls: np.ndarray) -> np.ndarray:
        """:meth:`goal`'s definition: :func:`detour_goal_reference` on the K nearest in id order."""
        from rlorca.neighbours import nearest_within

        position = np.asarray(position, dtype=float)[:2]
        nbr = np.asarray(nbr, dtype=float)
        walls = np.frombuffer(walls, dtype=np.uint8).astype(bool) if isinstance(walls, (bytes, bytearray)) \
            else np.asarray(walls, dtype=bool).reshape(-1)
        radii = np.full(len(nbr), self.radius) if nbr_radii is None else np.asarray(nbr_radii, dtype=float)
        seen = np.sort(nearest_within(position, nbr[:, :2], self.max_neighbours, self.sensing_range))
        if not walls[seen].any():
            return goal
        return detour_goal_reference(position, np.zeros(2), goal, self.radius, nbr[seen, :2],
                                     np.zeros((len(seen), 2)), radii[seen], 0.0, self.safety_margin, walls[seen])


def _paths(rows: np.ndarray, positions: np.ndarray, goals: np.ndarray, radii: np.ndarray, table: np.ndarray,
           walls: np.ndarray, safety_margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compiled search (rlorca/_detour.h) for the agents ``rows (R,)`` among ``positions
    (N, 2)``, ``radii (N,)``, aiming at ``goals (R, 2)``, round the ``walls (N,)`` among their
    neighbours ``table (R, K)`` (indices into the N; -1: an empty slot): the first legs' ends ``(R, 2)``, the
    paths' lengths ``(R,)`` and ``(R,)`` whether a detour was found."""
    r = len(rows)
    first, length, found = np.empty((r, 2)), np.empty(r), np.empty(r, dtype=bool)
    _kernel.detour_paths(rows=np.ascontiguousarray(rows, dtype=np.int64),
                         positions=np.ascontiguousarray(positions, dtype=float),
                         goals=np.ascontiguousarray(goals, dtype=float), radii=np.ascontiguousarray(radii, dtype=float),
                         table=np.ascontiguousarray(table, dtype=np.int64), walls=np.ascontiguousarray(walls, dtype=bool),
                         safety_margin=float(safety_margin), ring=_ring(SIDES), cos_side=math.cos(math.pi / SIDES),
                         grow=_GROW, slack=_SLACK, first=first, length=length, found=found)
    return first, length, found


def detour_goal_reference(position: np.ndarray, velocity: np.ndarray, goal: np.ndarray, radius: float,
                          nbr_positions: np.ndarray, nbr_velocities: np.ndarray, nbr_radii: np.ndarray,
                          standing_speed: float, safety_margin: float,
                          nbr_parked: np.ndarray | None = None) -> np.ndarray:
    """The goal ``(2,)`` the policy of an agent at ``position (2,)`` moving at ``velocity
    (2,)`` [m/s] with its ``goal (2,)`` and ``radius`` [m] is shown, given the neighbours it sees (``nbr_positions``,
    ``nbr_velocities (M, 2)``, ``nbr_radii (M,)``, in id order) and which of them have
    parked at their goals (``nbr_parked (M,)`` bool): ``goal`` itself when the parked ones
    leave the straight way free, else the goal moved onto the first leg of the shortest path
    round them, as far as that path is long (the module's docstring). ``nbr_parked`` None:
    the "standing" form, round those slower than ``standing_speed``, and only for an agent
    that moves at least that fast itself."""
    goal = np.asarray(goal, dtype=float)
    if _nothing_to_go_round(velocity, nbr_positions, nbr_parked, standing_speed):
        return goal
    position = np.asarray(position, dtype=float)
    nbr_positions = np.asarray(nbr_positions, dtype=float).reshape(-1, 2)
    nbr_velocities = np.asarray(nbr_velocities, dtype=float).reshape(-1, 2)
    if nbr_parked is None:
        standing = np.einsum("mi,mi->m", nbr_velocities, nbr_velocities) < standing_speed * standing_speed
    else:
        standing = np.asarray(nbr_parked, dtype=bool).reshape(-1)
    centres = nbr_positions[standing]
    keep_out = float(radius) + np.asarray(nbr_radii, dtype=float).reshape(-1)[standing] + 2.0 * safety_margin
    outside = ((np.linalg.norm(centres - position, axis=1) > keep_out)
               & (np.linalg.norm(centres - goal, axis=1) > keep_out))
    centres, keep_out = centres[outside], keep_out[outside]
    if len(centres) == 0 or np.all(_segment_clearances(position, goal, centres, keep_out) >= -_SLACK):
        return goal
    path = shortest_path(position, goal, centres, keep_out)
    if path is None:
        return goal
    return _along_path(position, goal, *path)


def detour_goals(positions: np.ndarray, goals: np.ndarray, radii: np.ndarray, velocities: np.ndarray,
                 active: np.ndarray, max_neighbours: int, sensing_range: float, standing_speed: float,
                 safety_margin: float, parked: np.ndarray | None = None,
                 priority: np.ndarray | None = None) -> np.ndarray:
    """:func:`detour_goal` for N agents that see each other (``positions``, ``goals``,
    ``velocities (N, 2)``, ``radii (N,)``), each its K = ``max_neighbours`` nearest others
    within ``sensing_range``, as the decision sees them, round those ``parked (N,)`` (None:
    the "standing" form) and, given their ``priority (N,)`` (:func:`priorities`; the
    "priority" form), round the standing ones above each agent (:func:`wall_mask`);
    ``active (N,)`` says which agents to compute for (the others keep their goal). ``(N, 2)``."""
    from rlorca.neighbours import neighbour_table

    positions = np.asarray(positions, dtype=float)
    out = np.array(goals, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    radii = np.asarray(radii, dtype=float)
    if parked is not None:
        parked = np.asarray(parked, dtype=bool)
        if priority is None and not parked.any():  # nobody to route round
            return out
    if _fast() and priority is None and 1 <= int(max_neighbours) <= 256 and sensing_range > 0:
        return _detour_goals_compiled(positions, out, radii, velocities, active, int(max_neighbours), sensing_range,
                                      standing_speed, safety_margin, parked)
    idx, mask = neighbour_table(positions, int(max_neighbours), sensing_range)
    if parked is None:
        standing = mask & (np.einsum("nki,nki->nk", velocities[idx], velocities[idx]) < standing_speed * standing_speed)
    elif priority is None:
        standing = mask & parked[idx]
    else:  # wall_mask, for every agent's neighbours at once (its arithmetic)
        priority = np.asarray(priority, dtype=np.uint64)
        v = velocities[idx]
        slow = v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] < standing_speed * standing_speed
        standing = mask & (parked[idx] | (slow & (priority[idx] > priority[:, None])))
    moving = velocities[:, 0] * velocities[:, 0] + velocities[:, 1] * velocities[:, 1] >= standing_speed * standing_speed
    if parked is not None:  # round parked agents: whether it moves or not (the module's docstring)
        moving = np.ones(len(positions), dtype=bool)
    # Only agents whose straight way a parked (standing) neighbour may block (to within 1e-6 m;
    # detour_goal decides the others exactly) need the one-agent function: of those with one
    # among their neighbours, the ones whose segment to the goal comes that close to it.
    rows = np.flatnonzero(np.asarray(active, dtype=bool) & moving & np.any(standing, axis=1))
    keep_out = radii[rows, None] + radii[idx[rows]] + 2.0 * safety_margin
    clearance = _segment_clearances(positions[rows], out[rows], positions[idx[rows]], keep_out)  # (R, K)
    maybe = standing[rows] & (clearance < 1e-6)
    candidates = rows[np.any(maybe, axis=1)]
    for i in candidates:
        seen = np.sort(idx[i][mask[i]])  # in id order, as an agent process is given them
        walls = None if parked is None else wall_mask(velocities[seen], parked[seen], standing_speed,
                                                       None if priority is None else priority[i],
                                                       None if priority is None else priority[seen])
        # the reference where the kernel is not built, else (the "priority" form's walls differ
        # from agent to agent, which detour_crowd does not take) the compiled search agent by agent
        out[i] = detour_goal(positions[i], velocities[i], out[i], float(radii[i]), positions[seen], velocities[seen],
                             radii[seen], standing_speed, safety_margin, walls)
    return out


def _detour_goals_compiled(positions: np.ndarray, out: np.ndarray, radii: np.ndarray, velocities: np.ndarray,
                           active: np.ndarray, k: int, sensing_range: float, standing_speed: float, safety_margin: float,
                           parked: np.ndarray | None) -> np.ndarray:
    """:func:`detour_goals` in one call of the kernel (rlorca/_detour.h's detour_crowd: each
    agent's K nearest chosen as the decision chooses them, but only for those with a wall in
    range near their straight way), onto ``out``, the goals as they came."""
    moving = np.einsum("ni,ni->n", velocities, velocities) >= standing_speed * standing_speed
    if parked is None:  # round standing neighbours, for agents on the move
        walls, act = ~moving, np.asarray(active, dtype=bool) & moving
    else:  # round parked ones, whether it moves or not
        walls, act = parked, np.asarray(active, dtype=bool)
    n = len(positions)
    first, length, found = np.empty((n, 2)), np.empty(n), np.empty(n, dtype=bool)
    _kernel.detour_crowd(positions=np.ascontiguousarray(positions), goals=np.ascontiguousarray(out),
                         radii=np.ascontiguousarray(radii), active=np.ascontiguousarray(act),
                         walls=np.ascontiguousarray(walls), k=k, sensing_range=float(sensing_range),
                         safety_margin=float(safety_margin), ring=_ring(SIDES), cos_side=math.cos(math.pi / SIDES),
                         grow=_GROW, slack=_SLACK, first=first, length=length, found=found)
    rows = np.flatnonzero(found)
    if len(rows):  # _along_path for each of them, at once
        leg = first[rows] - positions[rows]
        norm = np.array([math.hypot(x, y) for x, y in leg.tolist()])
        shown = norm >= 1e-12
        rows, leg, norm = rows[shown], leg[shown], norm[shown]
        out[rows] = positions[rows] + leg * (length[rows] / norm)[:, None]
    return out

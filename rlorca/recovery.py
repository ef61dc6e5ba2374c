"""Backing off: the manoeuvre of a car that the others have boxed in.

A bicycle at rest cannot turn, and ORCA forbids it to drive into the neighbour in front of
it, so an agent that has come to a standstill nose to nose with another (often one that has
parked at its goal) can wait forever while its policy keeps asking to go forward. Drivers
back up and turn. :class:`Recovery` watches every agent and, when one that has not arrived
has moved less than ``stall_distance`` in ``stall_time``, has it *back off* for
``back_off_time``: the decision then aims at full reverse with the steering that turns the
heading towards the goal (reversing turns the other way: steer right to face a goal on the
left), down to ``-reverse_speed``. The safety filter stays in charge: backing off is only
the target the QP starts from, so it never backs into anyone.

**Orbiting.** A forward-only bicycle turns no tighter than ``min_turn_radius`` (0.57 m):
a goal inside its turning circle cannot be reached by steering at it, and an agent that
comes close to its goal at the wrong angle (pushed off its line by the others, as happens
in every crowd) can circle it at full speed for ever, never stalled, never arriving. So the
watch also keeps, per agent, the closest it has come to its goal (since it was last
``escape_end`` away): when an agent that has come within ``orbit_range`` of its goal has
not come ``orbit_progress`` closer for ``orbit_time``, has driven at least
``orbit_travel`` meanwhile (it is circling, not held up) and has the goal inside a turning
circle, it *escapes*: the policy is shown, instead of the goal, a waypoint ``escape_distance`` out
from the goal through the agent's position, until the agent is ``escape_end`` from the goal
(or ``escape_time`` has passed). From there it comes back to the goal the way it does from
afar, which the policy does at any angle. Only the goal the policy sees changes; the
half-planes and the QP stay in charge, and arrival is measured against the real goal.

**Knots.** In a dense crowd agents that have not arrived stop nose to nose with each other,
0.56 m apart (the half-planes' keep-out distance), in clusters of a few to twenty: each
pushes towards its goal through the others, backs off, and comes back to the same place.
Detours go round parked agents only (:mod:`rlorca.detour`: agents that have merely stopped
are the crowd, which clears when it moves), so nothing brings these round. *An agent that
stalls with another agent still driving just ahead of it treats the knot as a wall for a
while:* when the stall watch fires and a neighbour it sees that has not arrived lies in
front of it within ``knot_range``, the agent is *knotted* until ``knot_time`` after its
back-off ends (or it arrives), and its detour goes round the knot, the neighbours still
driving that it saw when it stalled (wherever they are now), as well as round the parked
ones. Only agents that have stalled take it, so a jam that is still moving (the circle's
centre, which clears by itself) is left alone, and agents nose to nose in a knot, which all
stall, route round each other; the knot is fixed when it forms, so the agent does not go
round every agent it meets on its way out. :attr:`Recovery.knotted` and
:attr:`Recovery.knot_members` are the state; the simulator and an agent process apply it to
the detour alike. Not in a map with static obstacles (the search round the knot does not
see them; docs/density.md), and for ``rl-orca`` only: a knot is a back-off's sequel, and only
``rl-orca`` backs off (``orca`` stays ORCA).

The state is per agent (where and when it last moved, how close it has come to its goal),
so the watch is the one stateful part of a decision; the simulator keeps one
:class:`Recovery` for all agents, an agent process a :class:`OneRecovery` for itself. The clock is the
simulated time passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from rlorca.dynamics.bicycle import BicycleParams

_TURN_RADIUS = BicycleParams().min_turn_radius  # [m] the default robot's, when none is given


@dataclass(frozen=True)
class RecoveryParams:
    stall_time: float = 2.0
    """[s] an agent that has moved less than ``stall_distance`` for this long is stalled."""
    stall_distance: float = 0.2
    """[m] the displacement that counts as moving."""
    back_off_time: float = 2.5
    """[s] how long a stalled agent reverses before it drives on."""
    patience_spread: float = 0.5
    """Agents differ in patience: agent i waits ``stall_time (1 + spread f_i)`` with ``f_i``
    in [0, 1) the fractional part of ``i`` times the golden ratio. Without it, agents in
    a symmetric jam (a ring) all back off at once, and close in again at once."""
    enabled: bool = True
    """False: never back off (the paper's algorithm as it stands)."""
    orbit_range: float = 1.2
    """[m] the orbit watch fires only for an agent that has come this close to its goal
    (a goal inside a turning circle is at most two turning radii away)."""
    orbit_time: float = 3.0
    """[s] an agent within ``orbit_range`` that has not come ``orbit_progress`` closer to
    its goal for this long is orbiting it."""
    orbit_progress: float = 0.1
    """[m] coming this much closer to the goal counts as progress."""
    orbit_travel: float = 1.5
    """[m] and it has driven at least this far meanwhile: an agent held up by its
    neighbours is not orbiting, and sending it away would only disturb the crowd."""
    escape_distance: float = 2.5
    """[m] the escape waypoint lies this far from the goal, beyond the agent."""
    escape_end: float = 1.4
    """[m] the escape ends when the agent is this far from its goal."""
    escape_time: float = 4.0
    """[s] the longest an escape lasts."""
    escape: bool = True
    """False: no orbit watch (the policy always sees the goal)."""
    detour: bool = True
    """An agent whose straight way to its goal is walled off by neighbours parked at their
    goals aims its policy along the shortest path round them, as round static obstacles
    (:mod:`rlorca.detour`; docs/density.md, "Detours round parked agents"). False: the
    policy always sees the goal (or the route's waypoint, or an orbit's escape waypoint)."""
    knot_detour: bool = True
    """An agent that stalls with a neighbour that has not arrived in front of it within
    ``knot_range`` detours round the neighbours still driving that it sees then (the knot),
    not only round the parked ones, until ``knot_time`` after its back-off ends (the
    module's docstring, "Knots"; in open space only, and through the detour, so only with
    ``detour``; docs/density.md, "Knots among agents still driving"). False: detours round
    parked agents only."""
    knot_range: float = 0.75
    """[m] a neighbour that has not arrived, in front of a stalled agent and closer than
    this centre to centre, knots it (the half-planes keep two agents of 0.25 m radius
    0.56 m apart)."""
    knot_time: float = 6.0
    """[s] how long a knotted agent goes round the knot after its back-off ends."""
    detour_round: Literal["parked", "standing", "priority"] = "parked"
    """What a detour goes round: "parked", the neighbours that have arrived at their goals
    (an agent process is told them in its views); "standing", every neighbour slower than
    ``DecisionParams.standing_speed``, for agents on the move (the earlier form, which jams
    the results table's circle of 12: the ablation of docs/density.md); "priority", the parked
    ones and the standing neighbours whose priority (a hash of the run's seed and the id) is
    above the agent's own, so that of two agents stopped nose to nose one goes round
    (:func:`rlorca.detour.wall_mask`; an ablation of docs/density.md)."""

    def __post_init__(self) -> None:
        for name in ("stall_time", "stall_distance", "back_off_time", "orbit_range", "orbit_time",
                     "orbit_progress", "orbit_travel", "escape_distance", "escape_end", "escape_time", "knot_range",
                     "knot_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RecoveryParams.{name} must be positive, got {getattr(self, name)!r}")
        if not self.escape_end < self.escape_distance:
            raise ValueError(f"RecoveryParams.escape_end ({self.escape_end}) must be below escape_distance "
                             f"({self.escape_distance}): the waypoint lies beyond where the escape ends")
        if self.detour_round not in ("parked", "standing", "priority"):
            raise ValueError("RecoveryParams.detour_round must be 'parked', 'standing' or 'priority', "
                             f"got {self.detour_round!r}")


class Recovery:
    """Stall watch and back-off timers for N agents that start at ``positions (N, 2)``.

    ``ids (N,)`` are the agents' ids, which set their patience (default ``0 .. N-1``); an
    agent process watches itself alone with a :class:`OneRecovery`, which behaves exactly as
    row ``agent_id`` of the simulator's watch of everyone."""

    def __init__(self, positions: np.ndarray, params: RecoveryParams = RecoveryParams(), time: float = 0.0,
                 ids: np.ndarray | None = None):
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        self.params = params
        n = len(positions)
        ids = np.arange(n) if ids is None else np.asarray(ids, dtype=np.int64).reshape(n)
        self.anchor = positions.copy()  #: (N, 2) [m] where each agent was when last seen moving
        self.anchor_time = np.full(n, float(time))  #: (N,) [s] when that was
        self.until = np.full(n, -np.inf)  #: (N,) [s] end of the current back-off
        spread = (ids * 0.6180339887498949) % 1.0
        self.patience = params.stall_time * (1.0 + params.patience_spread * spread)  #: (N,) [s]
        self.closest = np.full(n, np.inf)  #: (N,) [m] closest to the goal since the orbit watch last reset
        self.closest_time = np.full(n, float(time))  #: (N,) [s] when that was
        self.escaping = np.zeros(n, dtype=bool)  #: (N,) the policy sees ``waypoint``, not the goal
        self.escape_until = np.full(n, -np.inf)  #: (N,) [s] the latest an escape ends
        self.waypoint = np.zeros((n, 2))  #: (N, 2) [m] the current escape waypoints
        self.last_position = positions.copy()  #: (N, 2) [m] at the last update
        self.travelled = np.zeros(n)  #: (N,) [m] driven since the orbit watch last reset
        self.ids = ids  #: (N,) the agents' ids
        self.knotted = np.zeros(n, dtype=bool)  #: (N,) the detour goes round the knot too
        self.knot_until = np.full(n, -np.inf)  #: (N,) [s] when that ends
        #: per agent, the ids of its knot: the neighbours still driving it saw when it last knotted
        self.knot_members: list[frozenset[int]] = [frozenset()] * n


    def update(self, time: float, positions: np.ndarray, arrived: np.ndarray | None = None,
               goals: np.ndarray | None = None, headings: np.ndarray | None = None,
               turn_radius: "float | np.ndarray" = _TURN_RADIUS,
               sensing: tuple[int, float] | None = None) -> np.ndarray:
        """Take the agents' ``positions (N, 2)`` at ``time`` [s] (and, for the orbit watch,
        their ``goals (N, 2)``, ``headings (N,)`` [rad] and the vehicles' ``turn_radius`` [m],
        one for all or ``(N,)``; for the knots, the headings and ``sensing``, the decision's
        ``(max_neighbours, sensing_range)``: which neighbours an agent sees);
        return which of them back off in the decision about to be
        taken, ``(N,)`` bool. :meth:`policy_goals` then gives the goals their policy sees."""
        p = self.params
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        arrived = np.zeros(len(positions), dtype=bool) if arrived is None else np.asarray(arrived, dtype=bool)
        backing = time < self.until
        moved = np.linalg.norm(positions - self.anchor, axis=1) >= p.stall_distance
        reset = moved | backing | arrived
        self.anchor = np.where(reset[:, None], positions, self.anchor)
        self.anchor_time = np.where(reset, time, self.anchor_time)
        if p.enabled:
            stalled = ~reset & (time - self.anchor_time >= self.patience - 1e-9)
            self.until = np.where(stalled, time + p.back_off_time, self.until)
            # The stall watch restarts when the back-off ends.
            self.anchor_time = np.where(stalled, time + p.back_off_time, self.anchor_time)
            backing = backing | stalled
            if p.knot_detour and headings is not None and sensing is not None and stalled.any():
                self._watch_knots(time, positions, arrived, np.asarray(headings, dtype=float).reshape(-1), stalled,
                                  sensing)
        self.knotted = self.knotted & ~arrived & (time < self.knot_until)
        if goals is not None and headings is not None and p.escape:
            self._watch_orbits(time, positions, np.asarray(goals, dtype=float).reshape(-1, 2),
                               np.asarray(headings, dtype=float).reshape(-1), turn_radius, arrived, backing)
        return backing & ~arrived

    def _watch_knots(self, time: float, positions: np.ndarray, arrived: np.ndarray, headings: np.ndarray,
                     stalled: np.ndarray, sensing: tuple[int, float]) -> None:
        """Knot the ``stalled`` agents that have a neighbour still driving just in front,
        each among the neighbours it sees, as an agent process sees them."""
        from rlorca.neighbours import nearest_within

        k, sensing_range = sensing
        for i in np.flatnonzero(stalled & ~arrived).tolist():
            others = np.delete(positions, i, axis=0)
            seen = nearest_within(positions[i], others, int(k), float(sensing_range))
            flags = np.delete(arrived, i)[seen]
            x, y = positions[i].tolist()
            if knotted_by(x, y, float(headings[i]), others[seen].tolist(), flags.tolist(), self.params.knot_range):
                self.knotted[i] = True
                self.knot_until[i] = time + self.params.back_off_time + self.params.knot_time
                self.knot_members[i] = frozenset(np.delete(self.ids, i)[seen][~flags].tolist())

    def _watch_orbits(self, time: float, positions: np.ndarray, goals: np.ndarray, headings: np.ndarray,
                      turn_radius: "float | np.ndarray", arrived: np.ndarray, backing: np.ndarray) -> None:
        p = self.params
        dx, dy = positions[:, 0] - goals[:, 0], positions[:, 1] - goals[:, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        mx, my = positions[:, 0] - self.last_position[:, 0], positions[:, 1] - self.last_position[:, 1]
        self.last_position = positions.copy()
        self.travelled = self.travelled + np.sqrt(mx * mx + my * my)
        ending = self.escaping & ((dist >= p.escape_end) | (time >= self.escape_until) | arrived)
        self.escaping = self.escaping & ~ending
        reset = ((dist > p.escape_end) | (dist < self.closest - p.orbit_progress) | self.escaping | ending
                 | backing | arrived)
        start = (~reset & (self.closest <= p.orbit_range) & (time - self.closest_time >= p.orbit_time - 1e-9)
                 & (self.travelled >= p.orbit_travel))
        turn_radii = np.broadcast_to(np.asarray(turn_radius, dtype=float), (len(positions),))
        for i in np.flatnonzero(start):  # and only where steering at the goal cannot reach it
            start[i] = inside_turning_circle(float(positions[i, 0]), float(positions[i, 1]), float(headings[i]),
                                             float(goals[i, 0]), float(goals[i, 1]), float(turn_radii[i]))
        reset = reset | start
        self.travelled = np.where(reset, 0.0, self.travelled)
        self.closest = np.where(reset, dist, self.closest)
        self.closest_time = np.where(reset, time, self.closest_time)
        if np.any(start):
            away = dist > 1e-9
            ux = np.where(away, dx / np.where(away, dist, 1.0), 1.0)
            uy = np.where(away, dy / np.where(away, dist, 1.0), 0.0)
            wx, wy = goals[:, 0] + p.escape_distance * ux, goals[:, 1] + p.escape_distance * uy
            self.waypoint = np.where(start[:, None], np.stack([wx, wy], axis=1), self.waypoint)
            self.escape_until = np.where(start, time + p.escape_time, self.escape_until)
            self.escaping = self.escaping | start

    def policy_goals(self, goals: np.ndarray) -> np.ndarray:
        """The goals ``(N, 2)`` the agents' policy sees: the escape waypoint of those
        escaping an orbit, ``goals (N, 2)`` for the others."""
        return np.where(self.escaping[:, None], self.waypoint, np.asarray(goals, dtype=float))


class OneRecovery:
    """The watch of one agent (``agent_id``, starting at ``(x, y)``), kept in Python floats:
    an agent process watching itself, every tick, where numpy's cost per call on arrays of
    one would be most of it. :meth:`update_one` and :meth:`policy_goal` are
    :meth:`Recovery.update` and :meth:`Recovery.policy_goals` of its row, the same
    arithmetic, so the same answers to the last bit (tests/test_recovery.py holds them
    together); its attributes are the row's (``anchor`` a pair, the others numbers)."""

    def __init__(self, x: float, y: float, params: RecoveryParams = RecoveryParams(), time: float = 0.0,
                 agent_id: int = 0) -> None:
        self.params = params
        self.anchor = (float(x), float(y))
        self.anchor_time = float(time)
        self.until = -math.inf
        spread = (int(agent_id) * 0.6180339887498949) % 1.0
        self.patience = params.stall_time * (1.0 + params.patience_spread * spread)
        self.closest = math.inf
        self.closest_time = float(time)
        self.escaping = False
        self.escape_until = -math.inf
        self.waypoint = (0.0, 0.0)
        self.last_position = (float(x), float(y))
        self.travelled = 0.0
        self.knotted = False
        self.knot_until = -math.inf
        self.knot_members: frozenset[int] = frozenset()

    def update_one(self, time: float, x: float, y: float, arrived: bool = False,
                   goal: tuple[float, float] | None = None, heading: float = 0.0,
                   turn_radius: float = _TURN_RADIUS, seen: Callable[[], tuple[list, list, list]] | None = None) -> bool:
        """:meth:`Recovery.update` of this agent at ``(x, y)``: whether it backs off in the
        decision about to be taken. ``seen``, for the knots: called when the agent stalls, the
        neighbours it sees (``[[x, y, ...], ...]`` [m], as :meth:`Recovery.update` chooses
        them with ``sensing``), which of them have arrived, and their ids.
        :meth:`policy_goal` then gives the goal its policy sees."""
        p = self.params
        dx, dy = x - self.anchor[0], y - self.anchor[1]
        backing = time < self.until
        reset = math.sqrt(dx * dx + dy * dy) >= p.stall_distance or backing or bool(arrived)
        if reset:
            self.anchor = (x, y)
            self.anchor_time = time
        if p.enabled and not reset and time - self.anchor_time >= self.patience - 1e-9:
            self.until = time + p.back_off_time
            self.anchor_time = time + p.back_off_time  # the watch restarts when it ends
            backing = True
            if p.knot_detour and seen is not None and not arrived:
                rows, flags, ids = seen()
                if knotted_by(x, y, float(heading), rows, flags, p.knot_range):
                    self.knotted = True
                    self.knot_until = time + p.back_off_time + p.knot_time
                    self.knot_members = frozenset(j for j, parked in zip(ids, flags) if not parked)
        self.knotted = self.knotted and not arrived and time < self.knot_until
        if goal is not None and p.escape:
            self._watch_orbit(time, x, y, float(goal[0]), float(goal[1]), float(heading), turn_radius,
                              bool(arrived), backing)
        return backing and not arrived

    def _watch_orbit(self, time: float, x: float, y: float, gx: float, gy: float, heading: float,
                     turn_radius: float, arrived: bool, backing: bool) -> None:
        p = self.params
        dx, dy = x - gx, y - gy
        dist = math.sqrt(dx * dx + dy * dy)
        mx, my = x - self.last_position[0], y - self.last_position[1]
        self.last_position = (x, y)
        travelled = self.travelled + math.sqrt(mx * mx + my * my)
        escaping = self.escaping
        ending = escaping and (dist >= p.escape_end or time >= self.escape_until or arrived)
        escaping = escaping and not ending
        reset = (dist > p.escape_end or dist < self.closest - p.orbit_progress or escaping or ending
                 or backing or arrived)
        start = (not reset and self.closest <= p.orbit_range
                 and time - self.closest_time >= p.orbit_time - 1e-9 and travelled >= p.orbit_travel
                 and inside_turning_circle(x, y, heading, gx, gy, turn_radius))
        if reset or start:
            self.closest, self.closest_time = dist, time
            travelled = 0.0
        self.travelled = travelled
        if start:
            ux, uy = (dx / dist, dy / dist) if dist > 1e-9 else (1.0, 0.0)
            self.waypoint = (gx + p.escape_distance * ux, gy + p.escape_distance * uy)
            self.escape_until = time + p.escape_time
            escaping = True
        self.escaping = escaping

    def policy_goal(self, goal) -> np.ndarray:
        """:meth:`Recovery.policy_goals` for this agent: ``(2,)``."""
        return np.array(self.waypoint) if self.escaping else np.asarray(goal, dtype=float)


def knotted_by(x: float, y: float, heading: float, others: list, others_arrived: list, reach: float) -> bool:
    """Whether an agent at ``(x, y)`` heading ``heading`` [rad] has, among the neighbours
    ``others`` it sees (``[[x, y, ...], ...]`` [m]) of which ``others_arrived`` have arrived,
    one that has not arrived in front of it (ahead of the line across its heading) closer
    than ``reach`` [m]."""
    c, s = math.cos(heading), math.sin(heading)
    limit = reach * reach
    for row, parked in zip(others, others_arrived):
        dx, dy = row[0] - x, row[1] - y
        if not parked and c * dx + s * dy > 0.0 and dx * dx + dy * dy < limit:
            return True
    return False


def inside_turning_circle(x: float, y: float, psi: float, gx: float, gy: float, radius: float) -> bool:
    """Whether the goal ``(gx, gy)`` lies inside either circle of ``radius`` [m] tangent to
    the heading ``psi`` [rad] at ``(x, y)``: where a forward bicycle steering at it at full
    lock (turning circle ``radius``) can never reach it."""
    c, s = math.cos(psi), math.sin(psi)
    dx, dy = gx - x, gy - y
    ahead, left = c * dx + s * dy, -s * dx + c * dy  # the goal in the vehicle frame
    return ahead * ahead + (abs(left) - radius) ** 2 < radius * radius


def back_off_target(heading: np.ndarray, to_goal: np.ndarray) -> np.ndarray:
    """Normalised target actions ``(..., 2)`` of backing off: full reverse, steering against
    the goal's side (``heading (...)`` [rad], ``to_goal (..., 2)`` [m] in the world frame)."""
    c, s = np.cos(heading), np.sin(heading)
    side = -s * to_goal[..., 0] + c * to_goal[..., 1]  # > 0: the goal is on the left
    steer = np.where(side > 0.0, -1.0, 1.0)
    return np.stack([steer, -np.ones_like(steer)], axis=-1)

"""What a run measures, tick by tick: contacts, clearance, arrivals, deadlock, smoothness.

One :class:`RunMetrics` watches the states after every step and returns the events the step
caused. It knows nothing of how the states were produced, so the in-process simulator and
the networked world share it.

Definitions (all distances between disc centres; ``r`` the disc radius):

* **contact** (``collisions``): a pair whose discs start to overlap, centre distance
  < r_i + r_j, counts once for as long as the overlap lasts;
* **clearance**: centre distance minus r_i + r_j; ``min_clearance`` is its smallest value
  over the run (negative: overlap);
* **arrival**: the centre comes within ``arrival_radius`` of the goal; it is final, the time
  is that of the first such tick;
* **deadlock**: an agent that has not arrived and has not come ``deadlock_progress`` closer
  to its goal for ``deadlock_window`` seconds is *stuck*: closer, that is, than the farthest
  it has been since it last made progress, so an agent that was pushed away and is coming
  back makes progress again (measured against the closest it had ever been, an agent on
  its way back after a detour counted as stuck until it was within 0.25 m of its best).
  It stops being stuck when it makes that progress. The run ends early when every agent
  has arrived or is stuck;
* **extra time**: arrival time minus the straight-line time at top speed, d_0 / v_max;
* **path length ratio**: distance driven until arrival over d_0 (arrived agents);
* **smoothness**: mean absolute change of steering [rad/s] and of acceleration [m/s^3] per
  second, over the ticks before each agent's arrival;
* with static obstacles, agent-obstacle contacts and clearance apart from the agents' own
  (:class:`ObstacleContacts`: ``obstacle_collisions``, ``min_obstacle_clearance``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rlorca.neighbours import close_pairs
from rlorca.obstacles import ObstacleMap


@dataclass(frozen=True)
class MetricParams:
    arrival_radius: float = 0.25
    """[m] an agent has arrived when its centre is this close to its goal."""
    deadlock_window: float = 10.0
    """[s] no progress for this long makes an agent stuck."""
    deadlock_progress: float = 0.25
    """[m] how much closer to the goal than ever before counts as progress."""

    def __post_init__(self) -> None:
        for name in ("arrival_radius", "deadlock_window", "deadlock_progress"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MetricParams.{name} must be positive, got {getattr(self, name)!r}")


@dataclass
class Event:
    tick: int
    time: float  #: [s] simulated
    kind: str  #: "contact", "contact_end", "arrival", "stuck", "unstuck", "obstacle_contact", "obstacle_contact_end"
    agents: tuple[int, ...]
    value: float | None = None  #: contact: the clearance [m]; arrival: the arrival time [s]
    obstacle: int | None = None  #: obstacle contacts: the polygon's index in the map

    def to_dict(self) -> dict[str, Any]:
        out = {"tick": self.tick, "time": self.time, "kind": self.kind,
               "agents": list(self.agents), "value": self.value}
        if self.obstacle is not None:
            out["obstacle"] = self.obstacle
        return out


class RunMetrics:
    """Accumulates the metrics of one run of N agents with discs of ``radius`` [m] (one for
    all, or ``(N,)``: a contact is a centre distance below r_i + r_j)."""

    def __init__(
        self,
        starts: np.ndarray,
        goals: np.ndarray,
        radius: float | np.ndarray,
        max_speed: float | np.ndarray,
        dt: float,
        params: MetricParams = MetricParams(),
        contact_cutoff: float | None = None,
        obstacles: ObstacleMap | None = None,
    ) -> None:
        self.starts = np.asarray(starts, dtype=float)
        self.goals = np.asarray(goals, dtype=float)
        self.dt = float(dt)
        self.params = params
        n = len(self.starts)
        self.n = n
        self.radii = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()  #: (N,) [m]
        self.radius = float(self.radii.max()) if n else 0.0  #: [m] the largest
        self.max_speeds = np.broadcast_to(np.asarray(max_speed, dtype=float), (n,)).copy()  #: (N,) [m/s]
        # Pairs are looked for within this distance; farther pairs have clearance above it.
        self.cutoff = max(contact_cutoff or 0.0, 8.0 * self.radius)
        self.d0 = np.linalg.norm(self.goals - self.starts[:, :2], axis=1)
        self.arrived = self.d0 < params.arrival_radius
        self.arrival_times: list[float | None] = [0.0 if a else None for a in self.arrived]
        self.path_length = np.zeros(n)
        self.peak_dist = self.d0.copy()  #: (N,) [m] farthest from the goal since the last progress
        self.last_progress = np.zeros(n)
        self.stuck = np.zeros(n, dtype=bool)
        self.contacts: set[tuple[int, int]] = set()
        self.collisions = 0
        self.min_clearance = np.inf
        self._prev_positions = self.starts[:, :2].copy()
        self._prev_actions: np.ndarray | None = None
        self._steer_change = np.zeros(n)
        self._accel_change = np.zeros(n)
        self._change_ticks = np.zeros(n)
        self.tick = 0
        self.time = 0.0
        self.obstacles = ObstacleContacts(obstacles, self.radii, n) if obstacles else None
        self._measure_contacts(self.starts[:, :2], [])
        if self.obstacles is not None:
            self.obstacles.observe(0, 0.0, self.starts[:, :2], [])

    # -- per tick ---------------------------------------------------------------------
    def observe(self, tick: int, states: np.ndarray, actions: np.ndarray) -> list[Event]:
        """Take the states ``(N, 4)`` reached at ``tick`` under ``actions (N, 2)``; return
        the events of that step."""
        self.tick = int(tick)
        self.time = tick * self.dt
        positions = np.asarray(states, dtype=float)[:, :2]
        actions = np.asarray(actions, dtype=float)
        events: list[Event] = []
        moving = ~self.arrived
        step_len = np.linalg.norm(positions - self._prev_positions, axis=1)
        self.path_length += np.where(moving, step_len, 0.0)
        if self._prev_actions is not None:
            change = np.abs(actions - self._prev_actions) / self.dt
            self._steer_change += np.where(moving, change[:, 0], 0.0)
            self._accel_change += np.where(moving, change[:, 1], 0.0)
            self._change_ticks += moving
        self._prev_actions = actions.copy()
        self._prev_positions = positions.copy()

        dist = np.linalg.norm(self.goals - positions, axis=1)
        for i in np.flatnonzero(moving & (dist < self.params.arrival_radius)):
            self.arrived[i] = True
            self.arrival_times[i] = self.time
            self.stuck[i] = False
            events.append(Event(self.tick, self.time, "arrival", (int(i),), self.time))

        self.peak_dist = np.maximum(self.peak_dist, dist)
        improved = dist < self.peak_dist - self.params.deadlock_progress
        self.peak_dist = np.where(improved, dist, self.peak_dist)
        self.last_progress = np.where(improved, self.time, self.last_progress)
        idle = (self.time - self.last_progress) >= self.params.deadlock_window - 1e-9
        now_stuck = ~self.arrived & idle
        for i in np.flatnonzero(now_stuck & ~self.stuck):
            events.append(Event(self.tick, self.time, "stuck", (int(i),), float(dist[i])))
        for i in np.flatnonzero(~now_stuck & self.stuck & ~self.arrived):
            events.append(Event(self.tick, self.time, "unstuck", (int(i),), float(dist[i])))
        self.stuck = now_stuck

        self._measure_contacts(positions, events)
        if self.obstacles is not None:
            self.obstacles.observe(self.tick, self.time, positions, events)
        return events

    def _measure_contacts(self, positions: np.ndarray, events: list[Event]) -> None:
        if self.n < 2:
            return
        i, j, d = close_pairs(positions, self.cutoff)
        if len(d) == 0:
            # Nobody within the cutoff: the nearest pair is farther. Widen the search until
            # it finds one; the smallest distance among those found is the smallest of all.
            reach = self.cutoff
            while len(d) == 0:
                reach *= 4.0
                i, j, d = close_pairs(positions, reach)
            self.min_clearance = min(self.min_clearance, float((d - self.radii[i] - self.radii[j]).min()))
            overlapping: set[tuple[int, int]] = set()
        else:
            clearance = d - (self.radii[i] + self.radii[j])
            self.min_clearance = min(self.min_clearance, float(clearance.min()))
            hit = clearance < 0.0
            overlapping = set(zip(i[hit].tolist(), j[hit].tolist()))
            by_pair = dict(zip(zip(i[hit].tolist(), j[hit].tolist()), clearance[hit].tolist()))
            for pair in sorted(overlapping - self.contacts):
                self.collisions += 1
                events.append(Event(self.tick, self.time, "contact", pair, by_pair[pair]))
        for pair in sorted(self.contacts - overlapping):
            events.append(Event(self.tick, self.time, "contact_end", pair, None))
        self.contacts = overlapping

    # -- status -----------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """Every agent has arrived."""
        return bool(np.all(self.arrived))

    @property
    def deadlocked(self) -> bool:
        """Some agent is still driving and every one that is, is stuck."""
        active = ~self.arrived
        return bool(np.any(active) and np.all(self.stuck[active]))

    def stop_reason(self, max_ticks: int) -> str | None:
        """Why a run watched by these metrics is over at the current tick: "arrived",
        "deadlock" or "max_time" (after ``max_ticks`` ticks); None while it goes on."""
        if self.done:
            return "arrived"
        if self.deadlocked:
            return "deadlock"
        if self.tick >= max_ticks:
            return "max_time"
        return None

    def snapshot(self) -> dict[str, Any]:
        """The live figures a dashboard or a metrics line shows."""
        return {
            "tick": self.tick,
            "sim_time": round(self.time, 6),
            "arrived": int(self.arrived.sum()),
            "agents": self.n,
            "collisions": self.collisions,
            "in_contact": len(self.contacts),
            "stuck": int(self.stuck.sum()),
            "min_clearance": _finite_or_none(self.min_clearance),
            **({} if self.obstacles is None else {
                "obstacle_collisions": self.obstacles.collisions,
                "in_obstacle_contact": len(self.obstacles.contacts),
                "min_obstacle_clearance": _finite_or_none(self.obstacles.min_clearance)}),
        }

    def summary(self) -> dict[str, Any]:
        """The end-of-run metrics (the run-time fields of summary.json)."""
        arrived = self.arrived
        times = np.array([np.nan if t is None else t for t in self.arrival_times])
        extra = times - self.d0 / self.max_speeds
        moved = arrived & (self.d0 > 0)
        ratio = self.path_length[moved] / self.d0[moved]
        ticks = np.maximum(self._change_ticks, 1)
        counted = self._change_ticks > 0
        return {
            "arrived": int(arrived.sum()),
            "arrival_rate": float(arrived.mean()) if self.n else 0.0,
            "arrival_times": [None if t is None else round(t, 6) for t in self.arrival_times],
            "collisions": int(self.collisions),
            "min_clearance": _finite_or_none(self.min_clearance),
            "stuck": int(self.stuck.sum()),
            "mean_extra_time": _mean_or_none(extra[arrived]),
            "max_extra_time": _max_or_none(extra[arrived]),
            "path_length_ratio": _mean_or_none(ratio),
            "steer_rate": _mean_or_none((self._steer_change / ticks)[counted]),
            "jerk": _mean_or_none((self._accel_change / ticks)[counted]),
            **({} if self.obstacles is None else self.obstacles.summary()),
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _mean_or_none(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if len(x) else None


def _max_or_none(x: np.ndarray) -> float | None:
    return float(np.max(x)) if len(x) else None


class ObstacleContacts:
    """Agent-obstacle contacts of a run, apart from the agents' own (summary.json
    ``obstacle_collisions`` and ``min_obstacle_clearance``).

    * **obstacle contact**: an agent's disc starts to overlap a polygon (its centre closer
      than its radius to the polygon, or inside it); counts once per agent and polygon for
      as long as the overlap lasts, as an event ``obstacle_contact`` of that agent whose
      value is the clearance and whose ``obstacle`` is the polygon's index;
    * **obstacle clearance**: distance from the centre to the nearest polygon minus the
      radius (negative: overlap); ``min_obstacle_clearance`` is its smallest over the run.
    """

    def __init__(self, obstacles: ObstacleMap, radii: np.ndarray | float, agents: int) -> None:
        self.obstacles = obstacles
        self.radii = np.broadcast_to(np.asarray(radii, dtype=float), (agents,)).copy()
        self.contacts: set[tuple[int, int]] = set()  #: (agent, polygon) pairs overlapping now
        self.collisions = 0
        self.min_clearance = np.inf

    def observe(self, tick: int, time: float, positions: np.ndarray, events: list[Event]) -> None:
        """Measure ``positions (N, 2)``; append the contact events of this tick to ``events``."""
        if not self.obstacles or len(self.radii) == 0:
            return
        clearance = self.obstacles.polygon_distances(np.asarray(positions, dtype=float)[:, :2]) \
            - self.radii[:, None]
        self.min_clearance = min(self.min_clearance, float(clearance.min()))
        agent, polygon = np.nonzero(clearance < 0.0)
        overlapping = set(zip(agent.tolist(), polygon.tolist()))
        for i, k in sorted(overlapping - self.contacts):
            self.collisions += 1
            events.append(Event(tick, time, "obstacle_contact", (i,), float(clearance[i, k]), obstacle=k))
        for i, k in sorted(self.contacts - overlapping):
            events.append(Event(tick, time, "obstacle_contact_end", (i,), None, obstacle=k))
        self.contacts = overlapping

    def summary(self) -> dict[str, Any]:
        return {"obstacle_collisions": int(self.collisions),
                "min_obstacle_clearance": _finite_or_none(self.min_clearance)}

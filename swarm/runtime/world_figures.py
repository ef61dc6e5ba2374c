"""What the world measures of its own run and how it reports it: the metrics message
(docs/protocol.md, ``metrics``; what the dashboard shows) and summary.json's ``runtime``.

:class:`WorldFigures` keeps the running figures (tick latency, view bytes, overruns, the
recent events) and builds both reports from the world's parts; plain data in, plain dicts
out, no Zenoh.
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np

from swarm.net.messages import SCHEMA_VERSION
from swarm.runtime.stats import LatencyWindow, percentiles

RECENT_EVENTS = 10  # events the metrics message carries
LATENCY_WINDOW = 200  # [ticks] the recent window of the metrics' latency percentiles


class WorldFigures:
    """The world's running figures for a run of ``n`` agents whose starts and goals lie in
    ``points (M, 2)`` [m] (the arena is their box with a metre round it)."""

    def __init__(self, n: int, points: np.ndarray, fleet: str = "") -> None:
        self.n = n
        self.fleet = fleet  #: what the fleet is made of (swarm.fleet_label), "" for default bicycles
        self.tick_latency = LatencyWindow(LATENCY_WINDOW)  #: [s] publication -> last action, recent
        self.all_latencies: list[float] = []  #: [s] the same, every tick of the run
        #: [s] realtime, every tick: the tick's start on the world's schedule to its views' `sent`
        #: (the world's own work between: stepping, the log, the neighbourhoods)
        self.publish_lags: list[float] = []
        self.view_bytes = 0  #: view payload bytes sent
        self.world_overruns = 0  #: realtime ticks the world itself fell a period behind
        self.events: collections.deque = collections.deque(maxlen=RECENT_EVENTS)
        lo, hi = points.min(axis=0) - 1.0, points.max(axis=0) + 1.0  # [m] a margin round it
        self.arena = [round(float(v), 3) for v in (*lo, *hi)]

    def tick_answered(self, latency: float) -> None:
        """A tick's latency [s]: the world starting to publish its views to its last action."""
        self.tick_latency.add(latency)
        self.all_latencies.append(latency)

    def snapshot(self, header: dict[str, Any], sim: Any, roster: Any, book: Any, *, wall: float,
                 invalid_messages: int, drops_injected: int, stop_reason: str | None) -> dict[str, Any]:
        """The metrics message: ``header`` (run_id, scenario, method, clock, agents,
        max_time, resumed_at_tick), the simulator's metrics, each agent's row, and the network's figures."""
        m = sim.metrics
        positions = sim.states[:, :2]
        dist = np.linalg.norm(sim.goals - positions, axis=1)
        progress = np.clip(1.0 - dist / np.maximum(m.d0, 1e-9), 0.0, 1.0)
        progress[m.arrived] = 1.0
        braking = book.braking & roster.alive
        status = np.where(m.arrived, "arrived", np.where(m.stuck, "stuck", "driving")).astype(object)
        status[braking] = "braking"
        status[roster.dead] = "dead"
        status[~roster.joined] = "waiting"
        p50, p99 = percentiles(self.tick_latency.values(), (50, 99))
        return {
            "v": SCHEMA_VERSION, "type": "metrics", **header,
            **m.snapshot(),
            "wall_time": round(wall, 3),
            "real_time_factor": round(sim.time / wall, 3) if wall > 0 else None,
            "live": int(roster.alive.sum()), "braking": int(braking.sum()), "dead": int(roster.dead.sum()),
            "deadline_misses": book.deadline_misses, "invalid_messages": invalid_messages,
            "drops_injected": drops_injected,
            "latency_ms": {"p50": _ms(p50), "p99": _ms(p99)},
            "radius": sim.fleet.radius,
            "fleet": self.fleet,
            "arena": self.arena,
            "agent_table": {
                "x": positions[:, 0].round(4).tolist(), "y": positions[:, 1].round(4).tolist(),
                "heading": sim.states[:, 2].round(4).tolist(), "speed": sim.states[:, 3].round(4).tolist(),
                "goal_x": sim.goals[:, 0].round(4).tolist(), "goal_y": sim.goals[:, 1].round(4).tolist(),
                "progress": progress.round(4).tolist(), "status": status.tolist(),
            },
            "events": [plain(e) for e in self.events],
            "stop_reason": stop_reason,
        }

    def runtime(self, sim: Any, roster: Any, book: Any, *, inbox_overflow: int, resumed_at: int | None,
                faults: dict[str, Any]) -> dict[str, Any]:
        """summary.json's ``runtime`` (docs/run-directory.md)."""
        lat = np.array(self.all_latencies)
        p50, p99 = percentiles(lat, (50, 99))
        c50, c99 = percentiles(np.array(book.compute_us), (50, 99))
        return {
            "tick_latency_ms": {"p50": _ms(p50), "p99": _ms(p99),
                                "max": _ms(float(lat.max())) if len(lat) else None},
            "decision_us": {"p50": None if c50 is None else round(c50, 1),
                            "p99": None if c99 is None else round(c99, 1)},
            "late_actions": book.late_actions,
            "held_braked": book.held_braked,
            "lead_ticks": book.lead_figures(),
            "beyond_reach": book.beyond_reach,
            "inbox_overflow": inbox_overflow,
            "world_overruns": self.world_overruns,
            "publish_lag_ms": _lag_figures(self.publish_lags),
            # per simulated second: the same as per wall second in realtime
            "view_bytes_per_agent_per_s": (round(self.view_bytes / self.n / sim.time, 1)
                                           if sim.time > 0 else None),
            "agents_died": roster.deaths,
            "agents_gone_at_end": int((~roster.alive).sum()),
            "resumed_at_tick": resumed_at,
            "faults": faults,
        }


def _lag_figures(lags: list[float]) -> dict[str, float | None] | None:
    """p50, p99 and max [ms] of the realtime publication lags (None in lockstep)."""
    if not lags:
        return None
    p50, p99 = percentiles(np.array(lags), (50, 99))
    return {"p50": _ms(p50), "p99": _ms(p99), "max": _ms(max(lags))}


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(seconds * 1e3, 3)


def plain(value: Any) -> Any:
    """``value`` with numpy scalars and tuples turned into msgpack-friendly types."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value

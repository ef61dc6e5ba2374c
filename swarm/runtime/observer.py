"""Following a run read-only: the world's metrics, its summary and its liveliness.

What ``swarm launch`` and ``swarm watch`` show comes from here, so both show the same
thing. :class:`RunFeed` declares three subscribers on an open session (five with
``ticks``: every tick's states and every event too, for the Foxglove viewer); their
callbacks only store and wake. The main loop calls :meth:`RunFeed.poll`, which decodes what
arrived and returns it. A feed never publishes anything.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm.net import keys
from swarm.net.messages import InvalidMessage, unpack_map


@dataclass
class Update:
    snapshot: dict[str, Any] | None = None  #: the newest metrics, stamped ``received_at``
    summary: dict[str, Any] | None = None  #: the run's summary, once it ended
    world_alive: bool | None = None  #: a change of the world's presence, if any
    ticks: list[TickStates] = field(default_factory=list)  #: with ``ticks``: in arrival order
    events: list[dict[str, Any]] = field(default_factory=list)  #: with ``ticks``: the events


@dataclass(frozen=True)
class TickStates:
    """The world's ``states`` message of one tick (docs/protocol.md)."""

    tick: int
    time: float  #: [s] simulated
    states: np.ndarray  #: (N, 4) [x m, y m, heading rad, speed m/s]
    velocities: np.ndarray  #: (N, 2) [m/s]
    flags: np.ndarray | None  #: (N,) swarm.conditions.Flag bits (None from an older world)
    safety: np.ndarray | None  #: (N,) safety status codes (None from an older world)


def unpack_states(payload: bytes) -> TickStates:
    """Decode a ``states`` message; :class:`InvalidMessage` when it is not one."""
    m = unpack_map(payload)
    try:
        tick, time_ = int(m["tick"]), float(m["time"])
        states = np.frombuffer(m["states"], dtype="<f8").reshape(-1, 4)
        velocities = np.frombuffer(m["vel"], dtype="<f8").reshape(len(states), 2)
        flags = safety = None
        if "flags" in m:
            flags = np.frombuffer(m["flags"], dtype=np.uint8).reshape(len(states))
            safety = np.frombuffer(m["safety"], dtype=np.uint8).reshape(len(states))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidMessage(f"not a states message: {exc}") from None
    return TickStates(tick, time_, states, velocities, flags, safety)


MAP_TRIES = 5  # how many metrics messages may pass before the feed stops asking for the map


class RunFeed:
    """The metrics, summary and world presence of run ``run_id`` on ``session``. The static
    map (``obstacles``) comes once, from the world's configuration, and goes into every
    snapshot, so the metrics message need not repeat it. With ``ticks``, also every tick's
    states and every event (at most ``backlog`` of each wait between polls; older ones are
    dropped, counted in :attr:`dropped`)."""

    def __init__(self, session: Any, run_id: str, clock: Callable[[], float] = time.monotonic,
                 *, ticks: bool = False, backlog: int = 4096) -> None:
        self.run_id = run_id
        self.clock = clock
        self._session = session
        self._obstacles: list | None = None
        self._robots: list | None = None  # [model name, radius [m]] per agent, from the configuration
        self._config: bytes | None = None  #: the world's configuration, once it answered
        self._map_tries = 0
        self._metrics: bytes | None = None
        self._summary: bytes | None = None
        self._presence: list[bool] = []
        self._states: collections.deque = collections.deque(maxlen=backlog)
        self._events: collections.deque = collections.deque(maxlen=backlog)
        self.dropped = 0
        self._wake = threading.Event()
        self._declared = [
            session.declare_subscriber(keys.world(run_id, "metrics"), self._on_metrics),
            session.declare_subscriber(keys.world(run_id, "summary"), self._on_summary),
            session.liveliness().declare_subscriber(keys.alive_world(run_id), self._on_world,
                                                    history=True),
        ]
        if ticks:
            self._declared += [
                session.declare_subscriber(keys.world(run_id, "states"),
                                           lambda sample: self._keep(self._states, sample)),
                session.declare_subscriber(keys.world(run_id, "events"),
                                           lambda sample: self._keep(self._events, sample)),
            ]

    def _keep(self, queue: collections.deque, sample: Any) -> None:
        if len(queue) == queue.maxlen:
            self.dropped += 1  # the append pushes the oldest out
        queue.append(sample.payload.to_bytes())
        self._wake.set()

    def _on_metrics(self, sample: Any) -> None:
        self._metrics = sample.payload.to_bytes()
        self._wake.set()

    def _on_summary(self, sample: Any) -> None:
        self._summary = sample.payload.to_bytes()
        self._wake.set()

    def _on_world(self, sample: Any) -> None:
        self._presence.append(str(sample.kind).endswith("PUT"))
        self._wake.set()

    def _map(self) -> list:
        """The run's obstacles (polygons as vertex lists), asked of the world without waiting
        once it is publishing (the answer lands in :meth:`_on_config`); [] until it answers,
        or for a run without any."""
        if self._obstacles is None and self._config is not None:
            try:
                config = unpack_map(self._config)
                obstacles, robots = config.get("obstacles", []), config.get("robots")
                self._obstacles = obstacles if isinstance(obstacles, list) else []
                self._robots = robots if isinstance(robots, list) else None
            except InvalidMessage:
                self._config = None
        if self._obstacles is None and self._config is None and self._map_tries < MAP_TRIES:
            self._map_tries += 1
            try:
                self._session.get(keys.config(self.run_id), self._on_config, timeout=2.0)
            except Exception:  # a session that cannot ask now: ask again with the next metrics
                pass
        return self._obstacles or []

    def _on_config(self, reply: Any) -> None:
        ok = getattr(reply, "ok", None)
        if ok is not None:
            self._config = ok.payload.to_bytes()

    def poll(self, timeout: float) -> Update:
        """Wait up to ``timeout`` [s] for news; what arrived (fields None when nothing)."""
        self._wake.wait(timeout)
        self._wake.clear()
        update = Update()
        # The summary is taken before the metrics: the world publishes its final metrics
        # before its summary, so an update with the summary holds the final metrics too (or
        # an earlier update did). Taken the other way round, the final metrics could come in
        # between and be left behind by a caller that stops at the summary.
        summary_payload, self._summary = self._summary, None
        payload, self._metrics = self._metrics, None
        if payload is not None:
            try:
                snapshot = unpack_map(payload)
                snapshot.pop("v", None)
                snapshot["received_at"] = self.clock()
                snapshot["obstacles"] = self._map()
                if self._robots is not None:
                    snapshot["robots"] = self._robots  # each agent's model and radius
                update.snapshot = snapshot
            except InvalidMessage:
                pass
        if summary_payload is not None:
            try:
                summary = unpack_map(summary_payload)
                summary.pop("v", None)
                update.summary = summary
            except InvalidMessage:
                pass
        while self._presence:
            update.world_alive = self._presence.pop(0)
        while self._states:
            try:
                update.ticks.append(unpack_states(self._states.popleft()))
            except InvalidMessage:
                pass
        while self._events:
            try:
                event = unpack_map(self._events.popleft())
                event.pop("v", None)
                update.events.append(event)
            except InvalidMessage:
                pass
        return update

    def close(self) -> None:
        for entity in self._declared:
            entity.undeclare()

    def __enter__(self) -> RunFeed:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def live_runs(session: Any, timeout: float = 1.0) -> list[str]:
    """The ids of the runs whose world is alive now."""
    replies = session.liveliness().get(keys.ALL_ALIVE_WORLDS, timeout=timeout)
    return sorted({keys.run_of(str(r.ok.key_expr)) for r in replies if r.ok} - {None})


class Display:
    """Where a feed is shown: the dashboard on a terminal, JSON lines when ``headless``
    or when stdout is not a terminal."""

    def __init__(self, headless: bool, clock: Callable[[], float] = time.monotonic) -> None:
        import sys

        from rich.console import Console

        self.console = Console()
        self.headless = headless or not self.console.is_terminal
        self.clock = clock
        self.dashboard = None
        self.lines = None
        if self.headless:
            from swarm.dashboard.headless import JsonLines

            self.lines = JsonLines(sys.stdout, clock=clock, interval=0.2)
        else:
            from swarm.dashboard.live import Dashboard

            self.dashboard = Dashboard(self.console, clock=clock)

    def __enter__(self) -> Display:
        if self.dashboard is not None:
            self.dashboard.__enter__()
        return self

    def show(self, snapshot: dict[str, Any] | None) -> None:
        """Show a new snapshot (None: nothing new, just keep the age counting)."""
        if self.dashboard is not None:
            if snapshot is not None:
                self.dashboard.update(snapshot)
            else:
                self.dashboard.refresh()
        elif snapshot is not None:
            self.lines.update({k: v for k, v in snapshot.items() if k != "received_at"})

    def end(self, summary: dict[str, Any], run_dir: Any = None) -> None:
        """The end-of-run summary: a table, or a ``summary`` JSON line."""
        if self.lines is not None:
            self.lines.summary(summary)
            return
        from swarm.dashboard.summary import summary_table

        self.console.print(summary_table(summary, run_dir))

    def __exit__(self, *exc_info: object) -> None:
        if self.dashboard is not None:
            self.dashboard.__exit__(*exc_info)

"""Injected network faults: latency, jitter and drops on the messages between the world and
the agents (``--latency MS``, ``--jitter MS``, ``--drop P``).

Each sender owns one :class:`FaultyLink`: a message is dropped with probability ``drop``,
otherwise delivered after ``latency + u`` with ``u`` uniform in ``[-jitter, +jitter]``
(never below zero), so jitter can reorder messages as a real network does. The draws come
from a generator seeded by the run's ``--seed`` and the sender, so a run's faults are
reproducible. Delayed messages wait in a heap served by one daemon thread, which calls the
publisher's ``put`` when they are due (not a Zenoh callback; calling Zenoh there is fine).
With no fault configured, :meth:`FaultyLink.send` calls ``put`` at once.
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinkFaults:
    latency: float = 0.0
    """[s] mean one-way delay added to every message."""
    jitter: float = 0.0
    """[s] half-width of the uniform spread around ``latency``."""
    drop: float = 0.0
    """Probability that a message is dropped, in [0, 1]."""

    def __post_init__(self) -> None:
        for name in ("latency", "jitter"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"--{name} must be 0 or more milliseconds, got {value * 1e3:g}")
        if not 0.0 <= self.drop <= 1.0:
            raise ValueError(f"--drop must be a probability in [0, 1], got {self.drop:g}")

    @property
    def active(self) -> bool:
        return self.latency > 0 or self.jitter > 0 or self.drop > 0

    def describe(self) -> dict[str, float]:
        return {"latency_ms": self.latency * 1e3, "jitter_ms": self.jitter * 1e3, "drop": self.drop}


class FaultyLink:
    """Sends through ``put`` callables with the faults of ``faults``; ``seed`` a sequence
    of integers naming the sender (``[run seed, role, id]``)."""

    def __init__(self, faults: LinkFaults, seed: list[int], clock: Callable[[], float] = time.monotonic) -> None:
        self.faults = faults
        self.rng = np.random.default_rng(seed)
        self.clock = clock
        self.sent = 0
        self.dropped = 0
        self._heap: list[tuple[float, int, Callable[[bytes], None], bytes]] = []
        self._cv = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None

    def send(self, put: Callable[[bytes], None], payload: bytes) -> bool:
        """Send ``payload`` with ``put`` now, later, or never; False when dropped."""
        f = self.faults
        self.sent += 1
        if not f.active:
            put(payload)
            return True
        if f.drop > 0 and self.rng.random() < f.drop:
            self.dropped += 1
            return False
        delay = max(0.0, f.latency + (self.rng.uniform(-f.jitter, f.jitter) if f.jitter > 0 else 0.0))
        if delay == 0.0:
            put(payload)
            return True
        with self._cv:
            heapq.heappush(self._heap, (self.clock() + delay, self.sent, put, payload))
            if self._thread is None:
                self._thread = threading.Thread(target=self._deliver, name="faulty-link", daemon=True)
                self._thread.start()
            self._cv.notify()
        return True

    def _deliver(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap or self._heap[0][0] > self.clock()):
                    timeout = None if not self._heap else max(self._heap[0][0] - self.clock(), 0.0)
                    self._cv.wait(timeout)
                if self._closed:
                    return
                _, _, put, payload = heapq.heappop(self._heap)
            try:
                put(payload)
            except Exception:  # the session may be closing; a lost message is a drop
                self.dropped += 1

    def close(self) -> None:
        """Stop delivering; what is still in flight is lost (the run is over)."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=1.0)

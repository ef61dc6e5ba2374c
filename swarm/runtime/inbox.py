"""What the Zenoh callback threads hand the world's main loop: raw action samples
(:class:`ActionInbox`) and liveliness changes (:class:`Presence`).

A callback only appends and returns (no Zenoh call, no blocking, no decoding); the main
loop drains and decides. Both are plain objects, tested without Zenoh.
"""

from __future__ import annotations

import collections
import threading
from typing import Any, Callable

from swarm.net import keys


class ActionInbox:
    """Where the Zenoh callback thread leaves the raw action samples for the main loop.

    The callback only appends ``(key, payload, arrival time)`` and sets an event; the main
    loop decodes and validates. Memory stays bounded under a flood: a payload larger than
    ``MAX_ACTION_BYTES`` is not even kept (it is counted in :attr:`oversize` and reported as
    invalid), and at most ``capacity`` samples of at most ``max_bytes`` in all wait; beyond
    that the oldest are pushed out, counted in :attr:`overflow`.
    """

    def __init__(self, capacity: int, clock: Callable[[], float], max_bytes: int = 16 << 20) -> None:
        self._queue: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._clock = clock
        self.capacity = capacity
        self.max_bytes = max_bytes
        self._bytes = 0
        self.overflow = 0
        self.oversize = 0

    def __call__(self, sample: Any) -> None:  # the Zenoh callback: no Zenoh calls, no blocking
        self.put(str(sample.key_expr), sample.payload.to_bytes(), self._clock())

    def put(self, key: str, payload: bytes, at: float) -> None:
        """As the callback, for tests and for in-process senders."""
        from swarm.net.messages import MAX_ACTION_BYTES

        with self._lock:
            if len(payload) > MAX_ACTION_BYTES:
                self.oversize += 1
            else:
                self._queue.append((key, payload, at))
                self._bytes += len(payload)
                while len(self._queue) > self.capacity or self._bytes > self.max_bytes:
                    self._bytes -= len(self._queue.popleft()[1])
                    self.overflow += 1
        # Appended before the flag is looked at, and drain() clears the flag before it
        # takes: a set flag means a wake-up is due that will find this sample.
        if not self._event.is_set():
            self._event.set()

    def drain(self) -> list[tuple[str, bytes, float]]:
        self._event.clear()
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
            self._bytes = 0
        return out

    def wait(self, timeout: float) -> None:
        if timeout > 0:
            self._event.wait(timeout)


class Presence:
    """Which agent processes are alive, from their liveliness tokens (callback thread ->
    main loop, as :class:`ActionInbox`)."""

    def __init__(self) -> None:
        self._changes: collections.deque = collections.deque(maxlen=65536)

    def __call__(self, sample: Any) -> None:
        alive = str(sample.kind).endswith("PUT")
        self._changes.append((keys.agent_of(str(sample.key_expr)), alive))

    def drain(self) -> list[tuple[int | None, bool]]:
        out = []
        while self._changes:
            out.append(self._changes.popleft())
        return out

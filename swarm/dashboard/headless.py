"""The dashboard without a terminal: one JSON object per line, for scripts and CI logs.

:class:`JsonLines` writes ``{"type": "metrics", ...}`` for a metrics snapshot at most once
every ``interval`` seconds of the injected ``clock`` (the run's last snapshot, with its
``stop_reason`` set, always), and ``{"type": "summary", ...}`` at the end. By default a
metrics line holds the scalar figures only: the per-agent ``agent_table`` and the list of
recent ``events`` are left out (``full=True`` keeps them). Non-finite numbers are written as
``null``, so every line is valid JSON. Each line is flushed at once.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from typing import Any, TextIO

BULKY = ("agent_table", "events")  # left out of a metrics line unless ``full``


def _plain(value: Any) -> Any:
    """``value`` with non-finite floats as None (json would write NaN, which is not JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _numpy_scalar(value: Any) -> Any:
    """json's fallback: numpy scalars and arrays (if a caller passes any) as plain values."""
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


class JsonLines:
    """Writes the run's updates on ``stream`` as JSON lines, paced by ``clock`` [s]."""

    def __init__(self, stream: TextIO, *, clock: Callable[[], float] = time.monotonic,
                 interval: float = 1.0, full: bool = False) -> None:
        self.stream = stream
        self.clock = clock
        self.interval = interval  # [s] of ``clock`` between two metrics lines, at least
        self.full = full
        self._last = -float("inf")  # [s] of ``clock``: the last metrics line

    def _write(self, kind: str, fields: Mapping[str, Any]) -> None:
        record = {"type": kind, **{k: v for k, v in fields.items() if k != "type"}}
        self.stream.write(json.dumps(_plain(record), default=_numpy_scalar) + "\n")
        self.stream.flush()

    def update(self, snapshot: Mapping[str, Any]) -> bool:
        """Write a metrics line for ``snapshot`` if ``interval`` has passed since the last
        one, or if the run stopped (``stop_reason`` set); returns whether it wrote."""
        now = self.clock()
        if snapshot.get("stop_reason") is None and now - self._last < self.interval - 1e-9:
            return False
        self._last = now
        self._write("metrics", {k: v for k, v in snapshot.items()
                                if self.full or k not in BULKY})
        return True

    def summary(self, summary: Mapping[str, Any]) -> None:
        """Write the end-of-run summary (the summary.json fields) as one line."""
        self._write("summary", summary)

"""Small running statistics for the runtime's figures (latency windows, percentiles)."""

from __future__ import annotations

import collections
from typing import Iterable

import numpy as np


class LatencyWindow:
    """The last ``size`` samples [s]."""

    def __init__(self, size: int) -> None:
        self._values: collections.deque = collections.deque(maxlen=size)

    def add(self, value: float) -> None:
        self._values.append(float(value))

    def values(self) -> np.ndarray:
        return np.array(self._values)


def percentiles(values: Iterable[float], qs: tuple[float, ...]) -> tuple[float | None, ...]:
    """The ``qs`` percentiles of ``values`` (numpy's linear interpolation); Nones when empty."""
    values = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    if values.size == 0:
        return tuple(None for _ in qs)
    return tuple(float(v) for v in np.percentile(values, qs))

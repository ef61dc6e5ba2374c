"""How the dashboard writes numbers and which style marks what: the small shared helpers.

Every formatter takes ``None`` (a figure not measured yet, or a key the snapshot lacks) and
writes it as ``-``.
"""

from __future__ import annotations

import math
from typing import Any

from rich.text import Text

MISSING = "-"

# The style of each agent status, in the progress rows, the compact grid and the map.
STATUS_STYLE = {
    "driving": "cyan",
    "arrived": "green",
    "braking": "yellow",
    "dead": "bold red",
    "stuck": "magenta",
    "waiting": "dim",
}
ALARM = "bold red"  # collisions, deaths: what must stand out
WARNING = "yellow"  # deadline misses, invalid messages, a stale snapshot


def number(value: Any) -> float | None:
    """``value`` as a finite float, or None (missing, null, NaN or infinite)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        result = float(value)
    except (TypeError, ValueError):
        return None
    return result if math.isfinite(result) else None


def count(value: Any) -> str:
    """An integer figure, ``-`` when missing."""
    result = number(value)
    return MISSING if result is None else str(int(result))


def metres(value: Any, signed: bool = False) -> str:
    """A distance [m] to the millimetre (``signed``: with its sign, as for a clearance)."""
    result = number(value)
    if result is None:
        return MISSING
    return f"{result:+.3f} m" if signed else f"{result:.3f} m"


def seconds(value: Any, digits: int = 2) -> str:
    """A duration or time [s]."""
    result = number(value)
    return MISSING if result is None else f"{result:.{digits}f} s"


def milliseconds(value: Any) -> str:
    """A latency [ms]."""
    result = number(value)
    return MISSING if result is None else f"{result:.1f} ms"


def alarm_count(value: Any, style: str = ALARM) -> Text:
    """A count that is styled ``style`` when it is not zero, so that it stands out."""
    text = count(value)
    result = Text()  # the style on a span, not the whole Text, so appended words stay plain
    result.append(text, style=style if text not in (MISSING, "0") else None)
    return result


def bar(fraction: float, width: int, style: str) -> Text:
    """A horizontal bar ``width`` characters long, ``fraction`` (0..1) of it filled in
    ``style``, with a half-cell step (``╸``); the rest drawn dim (``─``)."""
    halves = round(min(max(fraction, 0.0), 1.0) * width * 2)
    full, half = divmod(halves, 2)
    text = Text()
    text.append("━" * full + "╸" * half, style=style)
    text.append("─" * (width - full - half), style="dim")
    return text


def run_state(stop_reason: Any) -> Text:
    """``running``, or how the run ended: ``finished: arrived`` (or ``deadlock``,
    ``max_time``), ``stopped: interrupted``, ``stopped: error``."""
    if stop_reason is None:
        return Text("running", style="green")
    if stop_reason in ("interrupted", "error"):
        return Text(f"stopped: {stop_reason}", style=ALARM if stop_reason == "error" else WARNING)
    return Text(f"finished: {stop_reason}", style="bold")

"""The small live view of a run on a terminal, and the one-line result.

:func:`render_status` is a pure function of a plain snapshot dict, so tests compare its text
from ``Console(width=60, color_system=None, record=True)``. The snapshot keys:

    run_id, scenario, method, agents      what runs
    sim_time, max_time                    [s] simulated, and its limit
    arrived, collisions, in_contact       counts
    min_clearance                         [m] or None before any pair was measured
    stuck                                 agents without progress
    wall_time                             [s] since the run started
    stop_reason                           None while running, then why it stopped

:class:`LiveStatus` redraws it at most every ``interval`` seconds of the injected clock.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Mapping

from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

BAR_WIDTH = 30  # [characters]


def _clearance(value: float | None) -> str:
    return "-" if value is None else f"{value:+.3f} m"


def render_status(snapshot: Mapping[str, Any]) -> RenderableType:
    """The live view of ``snapshot`` (see the module docstring for its keys)."""
    sim_time, max_time = float(snapshot["sim_time"]), float(snapshot["max_time"])
    wall = float(snapshot["wall_time"])
    stop = snapshot.get("stop_reason")
    progress = Table.grid(padding=(0, 1))
    progress.add_row(
        ProgressBar(total=max_time, completed=min(sim_time, max_time), width=BAR_WIDTH),
        Text(f"{sim_time:5.1f} / {max_time:.1f} s"),
    )
    figures = Table.grid(padding=(0, 2))
    figures.add_column(style="bold")
    figures.add_column()
    figures.add_row("arrived", f"{snapshot['arrived']} / {snapshot['agents']}")
    figures.add_row("collisions", f"{snapshot['collisions']} ({snapshot['in_contact']} in contact now)")
    figures.add_row("min clearance", _clearance(snapshot.get("min_clearance")))
    figures.add_row("stuck", str(snapshot["stuck"]))
    speed = f" ({sim_time / wall:.1f}x real time)" if wall > 0 else ""
    figures.add_row("wall time", f"{wall:.1f} s{speed}")
    figures.add_row("state", "running" if stop is None else f"stopped: {stop}")
    title = f"{snapshot['scenario']} · {snapshot['method']} · {snapshot['agents']} agents"
    return Panel(Group(progress, figures), title=title, subtitle=str(snapshot["run_id"]),
                 expand=False)


def result_line(summary: Mapping[str, Any]) -> str:
    """One line saying how a run ended, from its summary.json fields."""
    return (
        f"{summary['scenario']} · {summary['method']} · {summary['agents']} agents: "
        f"{summary['arrived']}/{summary['agents']} arrived, {summary['collisions']} collisions, "
        f"min clearance {_clearance(summary.get('min_clearance'))}, "
        f"stopped ({summary['stop_reason']}) at {summary['sim_time']:.2f} s simulated "
        f"in {summary['wall_time']:.1f} s"
    )


class LiveStatus:
    """Shows :func:`render_status` on ``console``; ``clock`` [s] paces the redraws."""

    def __init__(self, console: Console, clock: Callable[[], float] = time.monotonic,
                 interval: float = 0.1) -> None:
        self.console = console
        self.clock = clock
        self.interval = interval  # [s] of ``clock`` between redraws
        self._live: Live | None = None
        self._last = -float("inf")

    def __enter__(self) -> "LiveStatus":
        self._live = Live(console=self.console, auto_refresh=False, transient=False)
        self._live.start()
        return self

    def update(self, snapshot: Mapping[str, Any], force: bool = False) -> bool:
        """Redraw if ``interval`` has passed (or ``force``); returns whether it did."""
        now = self.clock()
        if self._live is None or not (force or now - self._last >= self.interval - 1e-9):
            return False
        self._last = now
        self._live.update(render_status(snapshot), refresh=True)
        return True

    def __exit__(self, *exc_info: object) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

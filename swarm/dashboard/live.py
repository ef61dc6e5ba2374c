"""The dashboard on a terminal, redrawn as snapshots arrive but no faster than ``interval``.

:class:`Dashboard` keeps the latest snapshot and draws :func:`render_dashboard` of it
through :class:`rich.live.Live` (no automatic refresh thread, no alternate screen). The
injected ``clock`` [s] paces the redraws and is the ``now`` the snapshot's age is measured
against, so ``received_at`` must come from the same clock. Typical use::

    with Dashboard(console) as dashboard:
        for snapshot in snapshots:        # stamped with received_at = time.monotonic()
            dashboard.update(snapshot)
            ...
            dashboard.refresh()           # now and then, so the age keeps counting
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any, Self

from rich.console import Console
from rich.live import Live

from swarm.dashboard.render import render_dashboard


class Dashboard:
    """Shows the latest snapshot on ``console`` (a new stdout console if None), at most
    once every ``interval`` seconds of ``clock``; ``width`` [characters] defaults to the
    console's."""

    def __init__(self, console: Console | None = None, *,
                 clock: Callable[[], float] = time.monotonic, interval: float = 0.25,
                 width: int | None = None) -> None:
        self.console = console if console is not None else Console()
        self.clock = clock
        self.interval = interval  # [s] of ``clock`` between two redraws, at least
        self.width = width
        self.snapshot: Mapping[str, Any] | None = None
        self._live: Live | None = None
        self._last = -float("inf")  # [s] of ``clock``: the last redraw

    def __enter__(self) -> Self:
        self._live = Live(self._render(), console=self.console, auto_refresh=False,
                          screen=False, transient=False)
        self._live.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._live is not None:
            self._live.update(self._render(), refresh=True)  # the final state stays on screen
            self._live.stop()
            self._live = None

    def _render(self):
        return render_dashboard(self.snapshot, now=self.clock(),
                                width=self.width or self.console.width)

    def update(self, snapshot: Mapping[str, Any]) -> bool:
        """Keep ``snapshot`` as the latest and redraw if due; the run's last snapshot (its
        ``stop_reason`` set) is drawn at once. Returns whether it redrew."""
        self.snapshot = snapshot
        return self.refresh(force=snapshot.get("stop_reason") is not None)

    def refresh(self, force: bool = False) -> bool:
        """Redraw if ``interval`` has passed since the last redraw (or ``force``); returns
        whether it did. Outside the ``with`` block it never does."""
        now = self.clock()
        if self._live is None or not (force or now - self._last >= self.interval - 1e-9):
            return False
        self._last = now
        self._live.update(render_dashboard(self.snapshot, now=now,
                                           width=self.width or self.console.width), refresh=True)
        return True

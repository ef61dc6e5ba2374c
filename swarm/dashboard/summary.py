"""The table printed when a run ends, from its summary.json fields.

The rows follow the run-directory contract (docs/run-directory.md): what ran, how long,
how it went, and what the network lost; ``mean_extra_time`` and ``max_extra_time`` only when
the summary has them. Above the table the run id and how the run ended, under it the run
directory.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from swarm.dashboard.figures import (
    ALARM,
    MISSING,
    WARNING,
    alarm_count,
    count,
    metres,
    number,
    run_state,
    seconds,
)


def summary_table(summary: Mapping[str, Any],
                  run_dir: str | os.PathLike[str] | None = None) -> RenderableType:
    """``run <run id> · <how it ended>``, the end-of-run table of ``summary``, then the line
    ``run directory  <run_dir>`` (left out when ``run_dir`` is None)."""
    clearance = number(summary.get("min_clearance"))
    rows: list[tuple[str, Text | str]] = [
        ("scenario", str(summary.get("scenario", MISSING))),
        ("method", str(summary.get("method", MISSING))),
        ("agents", count(summary.get("agents"))),
        ("seed", count(summary.get("seed"))),
        ("clock", str(summary.get("clock", MISSING))),
        ("ticks", count(summary.get("ticks"))),
        ("simulated time", seconds(summary.get("sim_time"))),
        ("arrived", f"{count(summary.get('arrived'))} / {count(summary.get('agents'))}"),
        ("collisions", alarm_count(summary.get("collisions"))),
        ("min clearance", Text(metres(clearance, signed=True),
                               style=ALARM if clearance is not None and clearance < 0 else "")),
    ]
    for key in ("mean_extra_time", "max_extra_time"):
        if key in summary:
            rows.append((key.replace("_", " "), seconds(summary[key])))
    rows += [
        ("deadline misses", alarm_count(summary.get("deadline_misses"), style=WARNING)),
        ("invalid messages", alarm_count(summary.get("invalid_messages"), style=WARNING)),
        ("wall time", seconds(summary.get("wall_time"), digits=1)),
    ]
    title = Text(f"run {summary.get('run_id', MISSING)}", style="bold")
    if "stop_reason" in summary:
        title.append(" · ")
        title.append_text(run_state(summary["stop_reason"]))
    table = Table(show_header=False, box=None, padding=(0, 1), pad_edge=False)
    table.add_column(style="bold")
    table.add_column()
    for name, value in rows:
        table.add_row(name, value)
    parts: list[RenderableType] = [title, table]
    if run_dir is not None:
        line = Text()
        line.append("run directory  ", style="bold")
        line.append(os.fspath(run_dir))
        parts.append(line)
    return Group(*parts)

"""The live dashboard of a networked run, as a pure function of a metrics snapshot.

:func:`render_dashboard` takes the plain dict the world publishes about 4 times a second
(its schema: docs/dashboard.md) and the wall clock ``now`` [s], and returns what rich
prints, top to bottom:

    header           run id, what runs, tick, simulated time, real-time factor, staleness
    at a glance      agent counts, collisions, clearance, deadlines, messages, latency
    progress         each agent's way to its goal (a compact grid past 24 agents)
    arena | events   the arena drawn in text, beside the latest events

``now`` is used only for the age of the snapshot, ``now - snapshot["received_at"]``, so
both must come from the same clock. A key the snapshot lacks is written ``-``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from swarm.dashboard.arena_map import PANEL_HEIGHT, PANEL_WIDTH, map_section
from swarm.dashboard.events import events_section
from swarm.dashboard.figures import (
    ALARM,
    MISSING,
    STATUS_STYLE,
    WARNING,
    alarm_count,
    bar,
    count,
    metres,
    milliseconds,
    number,
    run_state,
)
from swarm.dashboard.progress import progress_section

WIDTH = 100  # [characters] the default width of the dashboard
EVENTS_MIN = 40  # [characters] the narrowest events panel beside the map; below, it goes under
TIME_BAR = 24  # [characters] the simulated-time bar in the header
STALE_AFTER = 2.0  # [s] a snapshot older than this, while the run goes on, is marked stale


def _age(snapshot: Mapping[str, Any], now: float) -> Text:
    received = number(snapshot.get("received_at"))
    if received is None:
        return Text(f"last update {MISSING}")
    age = max(now - received, 0.0)  # [s]
    if age > STALE_AFTER and snapshot.get("stop_reason") is None:
        return Text(f"last update {age:.1f} s ago (stale)", style=WARNING)
    return Text(f"last update {age:.1f} s ago")


def header(snapshot: Mapping[str, Any], now: float, width: int) -> RenderableType:
    """Which run, where it is in simulated time, how fast, how fresh."""
    what = " · ".join(str(snapshot.get(key, MISSING)) for key in ("scenario", "method"))
    factor = number(snapshot.get("real_time_factor"))
    first = Text(f"{what} · {count(snapshot.get('agents'))} agents · "
                 f"clock {snapshot.get('clock', MISSING)} · tick {count(snapshot.get('tick'))} · "
                 f"{MISSING if factor is None else f'{factor:.2f}'}x real time")
    sim_time, max_time = number(snapshot.get("sim_time")), number(snapshot.get("max_time"))
    second = bar(sim_time / max_time if sim_time is not None and max_time else 0.0, TIME_BAR,
                 "cyan")
    second.append(f" {MISSING if sim_time is None else f'{sim_time:.2f}'}"
                  f" / {MISSING if max_time is None else f'{max_time:.1f}'} s simulated · ")
    second.append_text(_age(snapshot, now))
    fleet = snapshot.get("fleet")
    lines = (first, Text(f"robots: {fleet}"), second) if isinstance(fleet, str) and fleet else (first, second)
    return Panel(Group(*lines), title=f"swarm · {snapshot.get('run_id', MISSING)}",
                 title_align="left", subtitle=run_state(snapshot.get("stop_reason")),
                 subtitle_align="right", width=width)


def _figures(*parts: tuple[str, Text | str]) -> Text:
    """``name value · name value ...``."""
    text = Text()
    for k, (name, value) in enumerate(parts):
        text.append(" · " if k else "")
        text.append(f"{name} ")
        text.append_text(value if isinstance(value, Text) else Text(value))
    return text


def glance(snapshot: Mapping[str, Any], width: int) -> RenderableType:
    """The run in four lines: agents, safety, network, action latency."""
    agents = Text()
    for k, status in enumerate(("live", "arrived", "braking", "dead", "stuck")):
        agents.append(" · " if k else "")
        style = STATUS_STYLE[status] if status != "live" else "green"
        agents.append_text(alarm_count(snapshot.get(status), style=style))
        agents.append(f" {status}")
    agents.append(f" (of {count(snapshot.get('agents'))})")
    clearance = number(snapshot.get("min_clearance"))
    collisions = alarm_count(snapshot.get("collisions"))
    collisions.append(f" ({count(snapshot.get('in_contact'))} in contact now)")
    safety = _figures(
        ("collisions", collisions),
        ("min clearance", Text(metres(clearance, signed=True),
                               style=ALARM if clearance is not None and clearance < 0 else "")))
    network = _figures(
        ("deadline misses", alarm_count(snapshot.get("deadline_misses"), style=WARNING)),
        ("invalid messages", alarm_count(snapshot.get("invalid_messages"), style=WARNING)),
        ("injected drops", count(snapshot.get("drops_injected"))))
    latency = snapshot.get("latency_ms") or {}
    action_latency = _figures(("p50", milliseconds(latency.get("p50"))),
                              ("p99", milliseconds(latency.get("p99"))))
    action_latency.append(" (state published → action received, recent window)", style="dim")
    lines = []
    for name, figures in [("agents", agents), ("safety", safety), ("network", network),
                          ("latency", action_latency)]:
        line = Text()
        line.append(f"{name:<9}", style="bold")
        line.append_text(figures)
        lines.append(line)
    return Panel(Group(*lines), title="at a glance", title_align="left", width=width)


def waiting(width: int) -> RenderableType:
    """The screen before the first snapshot."""
    return Panel(Group(Text("waiting for the run ..."),
                       Text("no metrics snapshot received yet", style="dim")),
                 title="swarm", title_align="left", width=width)


def render_dashboard(snapshot: Mapping[str, Any] | None, *, now: float,
                     width: int = WIDTH) -> RenderableType:
    """The dashboard of ``snapshot`` (None: not received yet), ``width`` characters wide,
    as seen at ``now`` [s] (the clock of the snapshot's ``received_at``)."""
    if snapshot is None:
        return waiting(width)
    sections = [header(snapshot, now, width), glance(snapshot, width),
                progress_section(snapshot, width)]
    if width - PANEL_WIDTH >= EVENTS_MIN:
        side_by_side = Table.grid()
        side_by_side.add_row(map_section(snapshot),
                             events_section(snapshot, width - PANEL_WIDTH, height=PANEL_HEIGHT))
        sections.append(side_by_side)
    else:
        sections += [map_section(snapshot), events_section(snapshot, width)]
    return Group(*sections)

"""The progress section: how far each agent is on its way to its goal.

Up to :data:`ROWS_MAX` agents each get a row (a bar, the speed and the status). Past that a
screen could not hold them, so every agent becomes one cell of a compact grid (a glyph for
its status, or for a driving agent a block as tall as its progress) and only the
:data:`LAGGARDS` agents furthest from their goals keep a row.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.text import Text

from swarm.dashboard.agent_table import AgentTable
from swarm.dashboard.figures import MISSING, STATUS_STYLE, bar
from swarm.dashboard.lines import StyledLines

ROWS_MAX = 24  # [agents] shown one row each; more get the compact grid
LAGGARDS = 8  # [agents] given a row under the compact grid
BAR_MAX = 50  # [characters] the longest progress bar
GROUP = 10  # [cells] of the grid between two spaces
# A driving agent's grid cell: a block as tall as its progress (0 → ▁, 1 → █).
LEVELS = "▁▂▃▄▅▆▇█"
# Every other status has its own glyph in the grid.
GLYPHS = {"arrived": "✓", "braking": "!", "dead": "#", "stuck": "?", "waiting": "·"}
LEGEND = "▁…█ progress  ✓ arrived  ! braking  ? stuck  # dead  · waiting"


def cell(status: str, progress: float) -> tuple[str, str]:
    """One agent's glyph in the compact grid, and its style."""
    glyph = GLYPHS.get(status) or LEVELS[min(int(progress * len(LEVELS)), len(LEVELS) - 1)]
    return glyph, STATUS_STYLE.get(status, "")


def agent_row(agents: AgentTable, agent: int, bar_width: int) -> Text:
    """`` id ━━━━╸─── 47%  1.23 m/s  driving``."""
    status = agents.status(agent)
    style = STATUS_STYLE.get(status, "")
    progress = agents.number("progress", agent)
    speed = agents.number("speed", agent)
    row = Text(f"{agent:>4} ")
    row.append_text(bar(agents.progress(agent), bar_width, style))
    row.append(f" {MISSING if progress is None else f'{agents.progress(agent):.0%}':>4}")
    row.append(f"  {MISSING if speed is None else f'{speed:.2f}':>5} m/s  ")
    row.append(status, style=style)
    return row


def laggards(agents: AgentTable, how_many: int = LAGGARDS) -> list[int]:
    """The ``how_many`` agents with the lowest progress among those still on their way (not
    arrived, not dead), lowest first; ties by id."""
    on_the_way = [i for i, s in enumerate(agents.statuses) if s not in ("arrived", "dead")]
    return sorted(on_the_way, key=lambda i: (agents.progresses[i], i))[:how_many]


def grid(agents: AgentTable, inner_width: int) -> StyledLines:
    """Every agent as one cell, rows labelled with their first agent id, groups of
    :data:`GROUP` cells apart."""
    label = len(f"{agents.size - 1:>4} ")
    groups = max((inner_width - label + 1) // (GROUP + 1), 1)
    per_row = groups * GROUP
    rows = []
    for start in range(0, agents.size, per_row):
        row = [(f"{start:>4} ", "")]
        for i in range(start, min(start + per_row, agents.size)):
            if i > start and (i - start) % GROUP == 0:
                row.append((" ", ""))
            row.append(cell(agents.statuses[i], agents.progresses[i]))
        rows.append(row)
    return StyledLines.from_cells(rows)


def progress_section(snapshot: Mapping[str, Any], width: int) -> RenderableType:
    """The progress panel, ``width`` characters wide."""
    agents = AgentTable(snapshot.get("agent_table"), snapshot.get("agents"))
    inner = width - 4  # the panel's border and padding
    bar_width = max(min(inner - len(" 0000  100%  00.00 m/s  arrived"), BAR_MAX), 5)
    if agents.size == 0 or not agents.table:
        body: RenderableType = Text("no agents yet", style="dim")
    elif agents.size <= ROWS_MAX:
        body = Group(*(agent_row(agents, i, bar_width) for i in range(agents.size)))
    else:
        lagging = laggards(agents)
        parts: list[RenderableType] = [grid(agents, inner), Text(LEGEND, style="dim")]
        if lagging:
            parts.append(Text(f"lagging most ({len(lagging)} lowest progress, not arrived):"))
            parts.extend(agent_row(agents, i, bar_width) for i in lagging)
        body = Group(*parts)
    return Panel(body, title="progress", title_align="left", width=width)

"""The arena drawn in text: agents as arrows pointing where they head, goals as dots,
static obstacles (the snapshot's ``obstacles``, polygons as vertex lists) as shaded cells.

The snapshot's ``arena`` box [m] is scaled into a :data:`COLUMNS` x :data:`ROWS` character
box keeping its proportions (a terminal cell is :data:`CELL_ASPECT` times as tall as it is
wide, so a circle stays round), centred, with y pointing up. Where several things fall in
one cell the most telling wins: an agent in contact, then a dead agent, then any agent,
then a goal, then a wall. A cell is a wall where its centre lies inside a polygon or an
edge passes through it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.text import Text

from swarm.dashboard.agent_table import AgentTable
from swarm.dashboard.figures import ALARM, STATUS_STYLE, number
from swarm.dashboard.lines import StyledLines

COLUMNS = 48  # [characters] the map's width
ROWS = 16  # [characters] the map's height
CELL_ASPECT = 2.0  # a character cell's height over its width
# Heading arrows by octant, counter-clockwise from +x (heading 0 [rad], east).
ARROWS = "→↗↑↖←↙↓↘"
GOAL, DEAD, CONTACT, WALL, EMPTY = "·", "#", "*", "░", " "
LEGEND = "→ agent heading  · goal  # dead  * in contact"
WALL_LEGEND = "  ░ wall"
PANEL_WIDTH = COLUMNS + 4  # [characters] with the panel's border and padding
PANEL_HEIGHT = ROWS + 3  # [lines] with the legend and the border

# Cell priority, highest wins.
_WALL, _GOAL, _AGENT, _DEAD, _CONTACT = 1, 2, 3, 4, 5


def arrow(heading: float) -> str:
    """The arrow nearest to ``heading`` [rad]."""
    return ARROWS[round(heading / (math.pi / 4)) % 8]


def contacts_now(events: Iterable[Mapping[str, Any]]) -> set[int]:
    """The agents of the pairs whose latest ``contact`` event has no ``contact_end`` after it
    (as far as the snapshot's recent events reach)."""
    pairs: set[tuple[int, ...]] = set()
    for event in events:
        pair = tuple(sorted(event.get("agents") or ()))
        if event.get("kind") == "contact":
            pairs.add(pair)
        elif event.get("kind") == "contact_end":
            pairs.discard(pair)
    return {agent for pair in pairs for agent in pair}


class Scale:
    """Metres to character cells for the box ``arena`` = [xmin, ymin, xmax, ymax] [m]."""

    def __init__(self, arena: Iterable[float], columns: int = COLUMNS, rows: int = ROWS) -> None:
        xmin, ymin, xmax, ymax = (float(v) for v in arena)
        span_x, span_y = max(xmax - xmin, 1e-9), max(ymax - ymin, 1e-9)
        self.columns, self.rows = columns, rows
        self.metres_per_column = max(span_x / columns, span_y / (rows * CELL_ASPECT))  # [m]
        self.metres_per_row = self.metres_per_column * CELL_ASPECT  # [m]
        self.left = xmin - (columns * self.metres_per_column - span_x) / 2  # [m]
        self.top = ymax + (rows * self.metres_per_row - span_y) / 2  # [m]

    def inside(self, x: float, y: float) -> bool:
        """Whether (``x``, ``y``) [m] falls in the box (not clipped onto its border)."""
        column = (x - self.left) / self.metres_per_column
        row = (self.top - y) / self.metres_per_row
        return 0 <= column < self.columns and 0 <= row < self.rows

    def centre(self, row: int, column: int) -> tuple[float, float]:
        """[m] the centre of cell (``row``, ``column``)."""
        return (self.left + (column + 0.5) * self.metres_per_column,
                self.top - (row + 0.5) * self.metres_per_row)

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, column) of the point (``x``, ``y``) [m], clipped into the box."""
        column = math.floor((x - self.left) / self.metres_per_column)
        row = math.floor((self.top - y) / self.metres_per_row)
        return min(max(row, 0), self.rows - 1), min(max(column, 0), self.columns - 1)


def draw(snapshot: Mapping[str, Any], columns: int = COLUMNS, rows: int = ROWS) -> StyledLines:
    """The map alone: ``rows`` lines of ``columns`` characters (blank without an arena)."""
    glyphs = [[EMPTY] * columns for _ in range(rows)]
    styles = [[""] * columns for _ in range(rows)]
    ranks = [[0] * columns for _ in range(rows)]
    arena = snapshot.get("arena")
    if arena is not None and len(arena) == 4 and all(number(v) is not None for v in arena):
        scale = Scale(arena, columns, rows)

        def put(x: float | None, y: float | None, glyph: str, style: str, rank: int) -> None:
            if x is None or y is None:
                return
            row, column = scale.cell(x, y)
            if rank >= ranks[row][column]:
                glyphs[row][column], styles[row][column], ranks[row][column] = glyph, style, rank

        for polygon in polygons(snapshot):
            for row, column in wall_cells(polygon, scale):
                put(*scale.centre(row, column), WALL, "dim", _WALL)
        agents = AgentTable(snapshot.get("agent_table"), snapshot.get("agents"))
        touching = contacts_now(snapshot.get("events") or ()) if snapshot.get("in_contact") else set()
        for x, y in zip(agents.numbers("goal_x"), agents.numbers("goal_y")):
            put(x, y, GOAL, "dim", _GOAL)
        headings = agents.numbers("heading")
        for i, (x, y, status) in enumerate(zip(agents.numbers("x"), agents.numbers("y"),
                                                agents.statuses)):
            if i in touching:
                put(x, y, CONTACT, ALARM + " reverse", _CONTACT)
            elif status == "dead":
                put(x, y, DEAD, STATUS_STYLE["dead"], _DEAD)
            else:
                put(x, y, arrow(headings[i] or 0.0), STATUS_STYLE.get(status, ""), _AGENT)
    return StyledLines.from_cells(zip(row_glyphs, row_styles)
                                  for row_glyphs, row_styles in zip(glyphs, styles))


def polygons(snapshot: Mapping[str, Any]) -> list[list[tuple[float, float]]]:
    """The snapshot's obstacles that are lists of at least 3 finite [x, y] pairs."""
    found = []
    for polygon in snapshot.get("obstacles") or ():
        try:
            points = [(float(x), float(y)) for x, y in polygon]
        except (TypeError, ValueError):
            continue
        if len(points) >= 3 and all(math.isfinite(v) for p in points for v in p):
            found.append(points)
    return found


def _contains(polygon: list[tuple[float, float]], x: float, y: float) -> bool:
    inside = False
    for (ax, ay), (bx, by) in zip(polygon, polygon[1:] + polygon[:1]):
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


def wall_cells(polygon: list[tuple[float, float]], scale: Scale) -> set[tuple[int, int]]:
    """The cells of ``polygon`` in the box: centres inside it, and cells its edges cross
    (sampled at a quarter of a column)."""
    cells = set()
    xs, ys = [p[0] for p in polygon], [p[1] for p in polygon]
    for row in range(scale.rows):
        for column in range(scale.columns):
            x, y = scale.centre(row, column)
            if min(xs) <= x <= max(xs) and min(ys) <= y <= max(ys) and _contains(polygon, x, y):
                cells.add((row, column))
    step = scale.metres_per_column / 4
    for (ax, ay), (bx, by) in zip(polygon, polygon[1:] + polygon[:1]):
        samples = max(1, math.ceil(math.hypot(bx - ax, by - ay) / step))
        for k in range(samples + 1):
            x, y = ax + (bx - ax) * k / samples, ay + (by - ay) * k / samples
            if scale.inside(x, y):
                cells.add(scale.cell(x, y))
    return cells


def map_section(snapshot: Mapping[str, Any]) -> RenderableType:
    """The map panel, :data:`PANEL_WIDTH` x :data:`PANEL_HEIGHT`, the arena's extent in its
    subtitle."""
    arena = snapshot.get("arena")
    extent = ""
    if arena is not None and len(arena) == 4 and all(number(v) is not None for v in arena):
        xmin, ymin, xmax, ymax = (float(v) for v in arena)
        extent = f"x {xmin:.1f}…{xmax:.1f} m, y {ymin:.1f}…{ymax:.1f} m"
    legend = LEGEND + (WALL_LEGEND if polygons(snapshot) else "")
    return Panel(Group(draw(snapshot), Text(legend, style="dim")), title="arena",
                 title_align="left", subtitle=extent, subtitle_align="right", width=PANEL_WIDTH)

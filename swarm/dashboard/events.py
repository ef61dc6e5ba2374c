"""The latest events of the run, one line each, newest last.

The snapshot carries at most 10; their kinds and what ``value`` holds:

    contact          the pair [i, j]; value = clearance [m], negative = overlap depth
    contact_end      the pair
    arrival          [i]; value = arrival time [s]
    stuck, unstuck   [i]; value = distance to the goal [m]
    agent_joined     [i]
    agent_died       [i]
    agent_braking    [i]: it missed its deadline and brakes
    fault            the agents a fault injection hit; detail says what it did

Any other kind is written as it comes. ``detail``, when present, follows in brackets. A line
too long for the panel ends in an ellipsis rather than wrapping, so the panel keeps its
height.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.text import Text

from swarm.dashboard.figures import ALARM, MISSING, STATUS_STYLE, WARNING, number

SHOWN = 10  # [events] at most


def _who(agents: Sequence[int]) -> str:
    return "–".join(str(int(a)) for a in agents) if agents else MISSING


def describe(event: Mapping[str, Any]) -> Text:
    """What happened, in words, styled by how much it matters."""
    kind = str(event.get("kind"))
    agents = list(event.get("agents") or ())
    value = number(event.get("value"))
    who = _who(agents)
    if kind == "contact":
        if value is None:
            text = Text(f"contact {who}", style=ALARM)
        elif value < 0:
            text = Text(f"contact {who}, {-value:.3f} m deep", style=ALARM)
        else:
            text = Text(f"contact {who}, clearance {value:.3f} m", style=ALARM)
    elif kind == "contact_end":
        text = Text(f"contact {who} ended")
    elif kind == "arrival":
        text = Text(f"agent {who} arrived", style=STATUS_STYLE["arrived"])
    elif kind == "stuck":
        where = "" if value is None else f", {value:.2f} m to goal"
        text = Text(f"agent {who} stuck{where}", style=STATUS_STYLE["stuck"])
    elif kind == "unstuck":
        text = Text(f"agent {who} moving again")
    elif kind == "agent_joined":
        text = Text(f"agent {who} joined")
    elif kind == "agent_died":
        text = Text(f"agent {who} died", style=ALARM)
    elif kind == "agent_braking":
        text = Text(f"agent {who} late, braking", style=STATUS_STYLE["braking"])
    elif kind == "fault":
        text = Text(f"fault on {who}" if agents else "fault", style=WARNING)
    else:
        text = Text(f"{kind} {who}" + ("" if value is None else f" {value:g}"))
    detail = event.get("detail")
    if detail:
        text.append(f" ({detail})")
    return text


def event_line(event: Mapping[str, Any]) -> Text:
    """``  time s  what`` (the simulated time of the event; its tick is left out for room)."""
    time = number(event.get("time"))
    line = Text(no_wrap=True, overflow="ellipsis")
    line.append(f"{MISSING if time is None else f'{time:.2f}':>7} s  ", style="dim")
    line.append_text(describe(event))
    return line


def events_section(snapshot: Mapping[str, Any], width: int, height: int | None = None) -> RenderableType:
    """The events panel, ``width`` characters wide (and ``height`` lines high if given)."""
    events = list(snapshot.get("events") or ())[-SHOWN:]
    if events:
        body: RenderableType = Group(*(event_line(event) for event in events))
    else:
        body = Text("no events yet", style="dim")
    return Panel(body, title="latest events", title_align="left", width=width, height=height)

"""Drawing a run's trajectories like the paper's figures (Figs. 3-5).

One colour per agent; along each path, discs of the agent's true radius every
``disc_interval`` seconds, fading from light (early) to solid (late); the start drawn as an
outlined disc with a heading tick (its outline solid for a bicycle, dashed for a unicycle,
dotted for a double integrator), the goal as a cross, contacts as red stars; static
obstacles as grey polygons, agent-obstacle contacts as orange stars; equal aspect.
matplotlib is imported inside :func:`draw_trajectories` and drawn without pyplot on the Agg
canvas, so no display is needed and nothing global changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from swarm.fleet_label import fleet_label
from swarm.runlog import RunLog


@dataclass(frozen=True)
class PlotStyle:
    disc_interval: float = 0.5
    """[s] simulated time between drawn discs (raised so no agent gets more than max_discs)."""
    max_discs: int = 60
    """Most discs drawn per agent."""
    alpha_oldest: float = 0.06
    """Opacity of the earliest disc."""
    alpha_newest: float = 0.55
    """Opacity of the last disc."""
    size: float = 7.0
    """[in] width and height of the figure."""
    dpi: int = 150


def _colours(n: int) -> np.ndarray:
    """(n, 4) RGBA, one distinct colour per agent."""
    from matplotlib import colormaps

    if n <= 10:
        return colormaps["tab10"](np.arange(n))
    if n <= 20:
        return colormaps["tab20"](np.arange(n))
    return colormaps["hsv"](np.arange(n) / n)


def _arrival_ticks(log: RunLog) -> dict[int, int]:
    return {e["agents"][0]: int(e["tick"]) for e in log.events if e["kind"] == "arrival"}


def _title(log: RunLog, summary: Mapping[str, Any] | None) -> str:
    sc = log.scenario
    n = log.agents
    if summary is not None:
        arrived, collisions = summary["arrived"], summary["collisions"]
        end = f"{summary['sim_time']:.1f} s simulated, stopped: {summary['stop_reason']}"
    else:
        arrived = len(_arrival_ticks(log))
        collisions = sum(1 for e in log.events if e["kind"] == "contact")
        t = float(log.times[-1]) if len(log.times) else 0.0
        end = f"log ends at {t:.1f} s: the run did not finish"
    walls = ""
    if log.obstacles:
        hits = (summary or {}).get("obstacle_collisions")
        if hits is None:
            hits = sum(1 for e in log.events if e["kind"] == "obstacle_contact")
        walls = f" · {hits} obstacle contacts"
    fleet = fleet_label(log.dynamics, log.radii)
    return (f"{sc['scenario']} · {sc['method']} · {n} agents · arrived {arrived}/{n} · "
            f"{collisions} collisions{walls}\n{fleet + ' · ' if fleet else ''}{end}")



def draw_trajectories(log: RunLog, out: Path, summary: Mapping[str, Any] | None = None,
                      style: PlotStyle = PlotStyle()) -> Path:
    """Draw ``log`` (with its ``summary``, if the run wrote one) to the PNG ``out``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import EllipseCollection
    from matplotlib.figure import Figure

    n, r = log.agents, log.radius
    radii, dynamics = log.radii, log.dynamics
    dt = float(log.scenario["dt"])
    fig = Figure(figsize=(style.size, style.size), dpi=style.dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = _colours(n)
    ticks_total = len(log.ticks)
    step = max(1, round(style.disc_interval / dt), math.ceil(ticks_total / style.max_discs))
    arrival = _arrival_ticks(log)
    starts, goals = log.starts, log.goals
    # Row 0 is the start, row k the state after tick k.
    paths = np.concatenate([starts[None, :, :2], log.states[:, :, :2]], axis=0)
    t_end = max(ticks_total, 1)
    for i in range(n):
        last = min(ticks_total, arrival.get(i, ticks_total))
        path = paths[: last + 1, i]
        ax.plot(path[:, 0], path[:, 1], color=colours[i], lw=0.8, alpha=0.8, zorder=2)
        rows = np.unique(np.r_[np.arange(0, last + 1, step), last])
        fade = rows / t_end
        face = np.tile(colours[i], (len(rows), 1))
        face[:, 3] = style.alpha_oldest + (style.alpha_newest - style.alpha_oldest) * fade
        ri = float(radii[i])
        ax.add_collection(EllipseCollection(
            2 * ri, 2 * ri, 0.0, units="xy", offsets=paths[rows, i],
            offset_transform=ax.transData, facecolors=face, edgecolors="none", zorder=1))
        x, y, psi = starts[i, 0], starts[i, 1], starts[i, 2]
        ax.add_patch(_circle(x, y, ri, colours[i], OUTLINES.get(dynamics[i], "dashdot")))
        ax.plot([x, x + ri * math.cos(psi)], [y, y + ri * math.sin(psi)], color=colours[i],
                lw=1.2, zorder=3)
        ax.plot(goals[i, 0], goals[i, 1], marker="x", ms=7, mew=1.6, color=colours[i], zorder=4)
    for polygon in log.obstacles:
        ax.add_patch(_polygon(polygon))
    for e in log.events:
        if e["kind"] == "obstacle_contact":
            row = int(np.searchsorted(log.ticks, e["tick"])) + 1
            at = paths[row, e["agents"][0]]
            ax.plot(at[0], at[1], marker="*", ms=11, color="orange", mec="black", mew=0.5, zorder=5)
        if e["kind"] == "contact":
            row = int(np.searchsorted(log.ticks, e["tick"])) + 1
            a, b = e["agents"]
            mid = 0.5 * (paths[row, a] + paths[row, b])
            ax.plot(mid[0], mid[1], marker="*", ms=11, color="red", mec="black", mew=0.5,
                    zorder=5)
    everything = np.vstack([paths.reshape(-1, 2), goals, *log.obstacles])
    lo, hi = everything.min(axis=0) - 2 * r, everything.max(axis=0) + 2 * r
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(_title(log, summary), fontsize=10)
    from rlorca.dynamics import MODELS

    kinds = sorted(set(dynamics), key=list(MODELS).index)
    fig.text(0.01, 0.005, f"discs every {step * dt:.2f} s, lighter = earlier; "
             "outlined disc = start, x = goal, red star = contact"
             + ("\nstart outline: " + ", ".join(f"{OUTLINES.get(k, 'dashdot')} {k}" for k in kinds) if kinds != ["bicycle"] else "")
             + (", grey = obstacle, orange star = obstacle contact" if log.obstacles else ""),
             fontsize=7, alpha=0.7)
    fig.savefig(out, format="png")
    return Path(out)


OUTLINES = {"bicycle": "solid", "unicycle": "dashed", "double-integrator": "dotted"}
"""The start disc's outline by robot model (another model's: dash-dotted)."""


def _circle(x: float, y: float, r: float, colour: np.ndarray, linestyle: str = "solid"):
    from matplotlib.patches import Circle

    return Circle((x, y), r, fill=False, edgecolor=colour, lw=1.2, zorder=3, linestyle=linestyle)


def _polygon(vertices: np.ndarray):
    from matplotlib.patches import Polygon

    return Polygon(vertices, closed=True, facecolor="0.55", edgecolor="0.25", lw=0.8, zorder=1.5)

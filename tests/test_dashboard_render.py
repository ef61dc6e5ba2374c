"""The dashboard is a pure function of a snapshot: its text is compared exactly.

The expected screens of the bigger snapshots are committed in tests/data/dashboard/*.txt.
After an intended change to the layout, rewrite them and read the diff before committing:

    PYTHONPATH=. python tests/test_dashboard_render.py --regenerate
"""

from __future__ import annotations

import io
import math
import sys
from pathlib import Path

from rich.console import Console
from rich.panel import Panel

from swarm.dashboard import render_dashboard
from swarm.dashboard.agent_table import AgentTable
from swarm.dashboard.arena_map import Scale, arrow, contacts_now, draw, map_section
from swarm.dashboard.events import describe
from swarm.dashboard.figures import bar
from swarm.dashboard.lines import StyledLines
from swarm.dashboard.progress import cell, laggards
from swarm.net.messages import SCHEMA_VERSION

DATA = Path(__file__).resolve().parent / "data" / "dashboard"
WIDTH = 100  # [characters]
NOW = 1000.4  # [s] the injected wall clock, 0.4 s after every snapshot's received_at


def run_fields(**changes) -> dict:
    """The scalar part of a snapshot of a 4-agent swap, 6.5 s in."""
    fields = {
        "v": SCHEMA_VERSION, "type": "metrics", "run_id": "20261213-041500-swap-rlorca-s0",
        "scenario": "swap", "method": "rl-orca", "clock": "realtime", "agents": 4,
        "tick": 130, "sim_time": 6.5, "max_time": 40.0, "wall_time": 6.63,
        "real_time_factor": 0.98, "live": 4, "arrived": 1, "braking": 1, "dead": 0,
        "stuck": 0, "collisions": 0, "in_contact": 0, "min_clearance": 0.153,
        "deadline_misses": 2, "invalid_messages": 0, "drops_injected": 3,
        "latency_ms": {"p50": 1.8, "p99": 7.25}, "radius": 0.2, "arena": [-5.0, -3.0, 5.0, 3.0],
        "events": [], "stop_reason": None, "received_at": 1000.0,
    }
    fields.update(changes)
    return fields


def collision_snapshot() -> dict:
    """Agents 0 and 1 overlap 12.3 mm head-on at the centre; 2 arrived; 3 brakes, late."""
    return run_fields(
        collisions=1, in_contact=1, min_clearance=-0.0123,
        agent_table={
            "x": [-0.2, 0.1877, 0.0, 1.5], "y": [0.05, 0.05, 2.5, -1.2],
            "heading": [0.0, math.pi, math.pi / 2, -math.pi / 2 - 0.3],
            "speed": [1.21, 1.18, 0.0, 0.35],
            "goal_x": [4.0, -4.0, 0.0, 1.5], "goal_y": [0.0, 0.0, 2.5, -2.5],
            "progress": [0.475, 0.4531, 1.0, 0.62],
            "status": ["driving", "driving", "arrived", "braking"],
        },
        events=[
            {"tick": 102, "time": 5.1, "kind": "arrival", "agents": [2], "value": 5.1,
             "detail": None},
            {"tick": 118, "time": 5.9, "kind": "fault", "agents": [3], "value": None,
             "detail": "drop 3 actions"},
            {"tick": 121, "time": 6.05, "kind": "agent_braking", "agents": [3], "value": None,
             "detail": None},
            {"tick": 129, "time": 6.45, "kind": "contact", "agents": [0, 1], "value": -0.0123,
             "detail": None},
        ])


def all_arrived_snapshot() -> dict:
    """Every agent at its goal; the run finished."""
    return run_fields(
        tick=251, sim_time=12.55, wall_time=12.8, real_time_factor=0.98, arrived=4, braking=0,
        min_clearance=0.081, stop_reason="arrived", received_at=999.0,
        agent_table={
            "x": [4.0, -4.0, 0.0, 1.5], "y": [0.0, 0.0, 2.5, -2.5],
            "heading": [0.02, math.pi - 0.02, math.pi / 2, -math.pi / 2],
            "speed": [0.0] * 4, "goal_x": [4.0, -4.0, 0.0, 1.5], "goal_y": [0.0, 0.0, 2.5, -2.5],
            "progress": [1.0] * 4, "status": ["arrived"] * 4,
        },
        events=[{"tick": 200 + 10 * i, "time": 10.0 + 0.5 * i, "kind": "arrival", "agents": [i],
                 "value": 10.0 + 0.5 * i, "detail": None} for i in range(4)])


def circle_status(i: int, progress: float) -> str:
    if i >= 196:
        return "waiting"
    if i % 50 == 7:
        return "dead"
    if i % 40 == 3:
        return "stuck"
    if i % 30 == 11:
        return "braking"
    return "arrived" if progress >= 1.0 else "driving"


def circle_snapshot(agents: int = 200, circle: float = 20.0) -> dict:
    """``agents`` on a circle of radius ``circle`` [m], each bound for the opposite point,
    spread over every status and progress."""
    table = {key: [] for key in ("x", "y", "heading", "speed", "goal_x", "goal_y", "progress",
                                 "status")}
    for i in range(agents):
        angle = 2 * math.pi * i / agents
        progress = min(((i * 37) % 101) / 90, 1.0)
        start = (circle * math.cos(angle), circle * math.sin(angle))
        goal = (-start[0], -start[1])
        status = circle_status(i, progress)
        table["x"].append(start[0] + progress * (goal[0] - start[0]))
        table["y"].append(start[1] + progress * (goal[1] - start[1]))
        table["heading"].append(angle + math.pi)
        table["speed"].append(0.0 if status in ("arrived", "dead", "waiting") else 1.5 - progress)
        table["goal_x"].append(goal[0])
        table["goal_y"].append(goal[1])
        table["progress"].append(round(progress, 4))
        table["status"].append(status)
    counts = {s: table["status"].count(s) for s in ("arrived", "braking", "dead", "stuck")}
    return run_fields(
        run_id="20261213-050000-circle-rlorca-s3", scenario="circle", agents=agents,
        tick=412, sim_time=20.6, max_time=120.0, wall_time=31.0, real_time_factor=0.66,
        live=agents - counts["dead"], **counts, collisions=0, in_contact=0, min_clearance=0.042,
        deadline_misses=17, invalid_messages=1, drops_injected=0,
        latency_ms={"p50": 4.2, "p99": 23.9}, arena=[-21.0, -21.0, 21.0, 21.0],
        agent_table=table,
        events=[
            {"tick": 380, "time": 19.0, "kind": "agent_died", "agents": [157], "value": None,
             "detail": "process exited 1"},
            {"tick": 395, "time": 19.75, "kind": "stuck", "agents": [43], "value": 6.12,
             "detail": None},
            {"tick": 401, "time": 20.05, "kind": "agent_joined", "agents": [199], "value": None,
             "detail": None},
            {"tick": 411, "time": 20.55, "kind": "arrival", "agents": [61], "value": 20.55,
             "detail": None},
        ])


SNAPSHOTS = {"collision": collision_snapshot, "all_arrived": all_arrived_snapshot,
             "agents_200": circle_snapshot}


def text_of(renderable, width: int = WIDTH) -> str:
    console = Console(width=width, color_system=None, record=True, file=io.StringIO())
    console.print(renderable)
    return console.export_text()


def screen(name: str) -> str:
    return text_of(render_dashboard(SNAPSHOTS[name](), now=NOW, width=WIDTH))


def expected(name: str) -> str:
    return (DATA / f"{name}.txt").read_text(encoding="utf-8")


def styled_text_of(renderable, width: int = WIDTH) -> str:
    """The text with its styles as ANSI codes."""
    console = Console(width=width, color_system="standard", force_terminal=True, record=True,
                      file=io.StringIO())
    console.print(renderable)
    return console.export_text(styles=True)


def test_waiting_screen_before_the_first_snapshot():
    assert text_of(render_dashboard(None, now=NOW), width=60) == text_of(
        render_dashboard(None, now=NOW, width=60), width=60)
    assert text_of(render_dashboard(None, now=NOW, width=60), width=60) == (
        "╭─ swarm ──────────────────────────────────────────────────╮\n"
        "│ waiting for the run ...                                  │\n"
        "│ no metrics snapshot received yet                         │\n"
        "╰──────────────────────────────────────────────────────────╯\n"
    )


def test_collision_screen():
    """The count (1), the pair in contact drawn ``*`` on the map, the contact event with its
    pair and depth."""
    text = screen("collision")
    assert text == expected("collision")
    assert "collisions 1 (1 in contact now) · min clearance -0.012 m" in text
    assert "6.45 s  contact 0–1, 0.012 m deep" in text
    assert "**" in text


def test_all_arrived_screen():
    text = screen("all_arrived")
    assert text == expected("all_arrived")
    assert "finished: arrived" in text
    assert "4 live · 4 arrived · 0 braking · 0 dead · 0 stuck (of 4)" in text


def test_200_agents_screen_has_the_compact_grid_and_the_laggards():
    text = screen("agents_200")
    assert text == expected("agents_200")
    assert "lagging most (8 lowest progress, not arrived):" in text
    assert len(text.splitlines()) <= 50, "200 agents must fit one screen"


def test_the_collision_count_stands_out_and_zero_does_not():
    styled = styled_text_of(render_dashboard(collision_snapshot(), now=NOW))
    assert "collisions \x1b[1;31m1\x1b[0m (1 in contact now)" in styled
    calm = styled_text_of(render_dashboard(all_arrived_snapshot(), now=NOW))
    assert "collisions 0 (0 in contact now)" in calm


def test_agents_in_contact_are_highlighted_on_the_map():
    styled = styled_text_of(render_dashboard(collision_snapshot(), now=NOW))
    assert "│" + " " * 24 + "\x1b[1;7;31m**\x1b[0m" + " " * 24 + "│" in styled


def test_styled_lines_merge_cells_and_crop_in_a_narrow_box():
    lines = StyledLines.from_cells([[("a", "red"), ("b", "red"), ("c", "")], [("d", "")]])
    assert lines.lines == [[("ab", "red"), ("c", "")], [("d", "")]]
    assert lines.plain == "abc\nd"
    assert text_of(Panel(lines, width=6), width=20) == "╭────╮\n│ ab │\n│ d  │\n╰────╯\n"


def header_line(snapshot, now: float) -> str:
    return text_of(render_dashboard(snapshot, now=now)).splitlines()[2]


def test_staleness_is_measured_on_the_injected_clock():
    running = collision_snapshot()  # received_at 1000.0
    assert header_line(running, 1000.0) == \
        f"│ {'━━━━──────────────────── 6.50 / 40.0 s simulated · last update 0.0 s ago':<96} │"
    assert "last update 0.4 s ago" in header_line(running, 1000.4)
    assert "last update 3.5 s ago (stale)" in header_line(running, 1003.5)
    assert "last update 0.0 s ago" in header_line(running, 999.0), "a clock behind is not negative"
    finished = all_arrived_snapshot()  # received_at 999.0, stopped: old is not stale
    assert header_line(finished, 1059.0).endswith("last update 60.0 s ago" + " " * 23 + "│")
    unstamped = {k: v for k, v in running.items() if k != "received_at"}
    assert "last update - " in header_line(unstamped, 1003.5)


def test_stop_reason_in_the_header():
    for reason, shown in [(None, "running"), ("arrived", "finished: arrived"),
                          ("deadlock", "finished: deadlock"), ("max_time", "finished: max_time"),
                          ("interrupted", "stopped: interrupted"), ("error", "stopped: error")]:
        lines = text_of(render_dashboard(run_fields(stop_reason=reason), now=NOW)).splitlines()
        assert lines[3].endswith(f" {shown} ─╯"), lines[3]


def test_missing_figures_are_dashes():
    text = text_of(render_dashboard({"run_id": "r1"}, now=NOW))
    assert "- · - · - agents · clock - · tick - · -x real time" in text
    assert "- / - s simulated · last update -" in text
    assert "- live · - arrived · - braking · - dead · - stuck (of -)" in text
    assert "collisions - (- in contact now) · min clearance -" in text
    assert "p50 - · p99 -" in text
    assert "no agents yet" in text and "no events yet" in text


def test_narrow_screens_put_the_events_under_the_map():
    lines = text_of(render_dashboard(collision_snapshot(), now=NOW, width=80), width=80).splitlines()
    assert max(len(line) for line in lines) == 80
    arena = next(i for i, line in enumerate(lines) if line.startswith("╭─ arena "))
    assert lines[arena + 19].startswith("╭─ latest events ")


def test_map_cells_by_hand():
    """A 48 m x 32 m arena fills the 48 x 16 box exactly: 1 m per column, 2 m per row."""
    snapshot = {
        "arena": [0.0, 0.0, 48.0, 32.0], "agents": 3, "in_contact": 0,
        "agent_table": {"x": [0.5, 24.2, 10.0], "y": [31.0, 16.1, 1.0],
                        "heading": [0.0, 0.0, math.pi / 2], "goal_x": [47.5, 24.5, 10.5],
                        "goal_y": [0.5, 16.5, 1.5], "status": ["driving", "dead", "arrived"]},
    }
    rows = draw(snapshot).plain.split("\n")
    assert len(rows) == 16 and {len(row) for row in rows} == {48}
    assert rows[0] == "→" + " " * 47
    assert rows[7] == " " * 24 + "#" + " " * 23, "a dead agent covers its goal"
    assert rows[15] == " " * 10 + "↑" + " " * 36 + "·"


def test_the_map_keeps_the_arena_proportions():
    """A square arena is 32 columns wide (16 rows of 2 cells' height), centred."""
    scale = Scale([-1.0, -1.0, 1.0, 1.0])
    assert scale.metres_per_column == 1 / 16 and scale.metres_per_row == 1 / 8
    assert scale.cell(-1.0, 1.0) == (0, 8)
    assert scale.cell(0.999, -0.999) == (15, 39)
    assert scale.cell(-50.0, 50.0) == (0, 0), "outside the box: clipped to its edge"


def test_walls_on_the_map_by_hand():
    """1 m per column, 2 m per row: a 4 m x 4 m block at x 10..14, y 20..24 covers columns
    10 to 14 (its right edge runs down column 14) of rows 4 to 6 (y 24 is the top of row 4);
    a wall thinner than a cell still shows along its edges; an agent drawn over a wall wins."""
    snapshot = {"arena": [0.0, 0.0, 48.0, 32.0], "agents": 1, "in_contact": 0,
                "agent_table": {"x": [11.5], "y": [21.0], "heading": [0.0], "status": ["driving"]},
                "obstacles": [[[10, 20], [14, 20], [14, 24], [10, 24]],
                              [[30, 1.2], [40, 1.2], [40, 1.3], [30, 1.3]],
                              [[1, 1], ["x", 2], [2, 2]]]}  # garbage is ignored
    rows = draw(snapshot).plain.split("\n")
    assert rows[3] == " " * 48
    assert rows[4][9:16] == " ░░░░░ "
    assert rows[5][9:16] == " ░→░░░ "
    assert rows[6][9:16] == " ░░░░░ "
    assert rows[7].strip() == ""
    assert rows[15][29:42] == " ░░░░░░░░░░░ "
    assert "░ wall" in str(map_section(snapshot).renderable.renderables[1])
    assert "wall" not in str(map_section(dict(snapshot, obstacles=[])).renderable.renderables[1])


def test_contacts_on_the_map():
    events = [{"kind": "contact", "agents": [0, 1]}, {"kind": "contact", "agents": [2, 3]},
              {"kind": "contact_end", "agents": [1, 0]}]
    assert contacts_now(events) == {2, 3}
    snapshot = {"arena": [0.0, 0.0, 48.0, 32.0], "agents": 4, "in_contact": 1, "events": events,
                "agent_table": {"x": [0.5, 2.5, 4.5, 6.5], "y": [31.0] * 4, "heading": [0.0] * 4,
                                "status": ["driving"] * 4}}
    assert draw(snapshot).plain.split("\n")[0].startswith("→ → * *   ")
    assert draw(dict(snapshot, in_contact=0)).plain.split("\n")[0].startswith("→ → → →   ")


def test_heading_arrows():
    assert [arrow(k * math.pi / 4) for k in range(8)] == list("→↗↑↖←↙↓↘")
    assert arrow(-math.pi / 2) == "↓" and arrow(2 * math.pi + 0.3) == "→"


def test_grid_cells_and_bars():
    assert [cell("driving", p) for p in (0.0, 0.13, 0.5, 0.99, 1.0)] == [
        (glyph, "cyan") for glyph in "▁▂▅██"]
    assert [cell(s, 0.5)[0] for s in ("arrived", "braking", "dead", "stuck", "waiting")] == \
        list("✓!#?·")
    assert bar(0.5, 10, "cyan").plain == "━━━━━─────"
    assert bar(0.25, 10, "cyan").plain == "━━╸───────"
    assert bar(1.7, 4, "cyan").plain == "━━━━"


def test_laggards_leave_out_the_arrived_and_the_dead():
    agents = AgentTable({"progress": [0.5, 0.1, 0.0, 0.1, 1.0, 0.3],
                         "status": ["driving", "stuck", "dead", "braking", "arrived", "driving"]},
                        6)
    assert laggards(agents, 3) == [1, 3, 5]


def test_event_descriptions():
    def said(**event) -> str:
        return describe(event).plain

    assert said(kind="contact", agents=[3, 7], value=-0.0042) == "contact 3–7, 0.004 m deep"
    assert said(kind="contact", agents=[3, 7], value=0.01) == "contact 3–7, clearance 0.010 m"
    assert said(kind="contact_end", agents=[3, 7]) == "contact 3–7 ended"
    assert said(kind="stuck", agents=[4], value=2.5) == "agent 4 stuck, 2.50 m to goal"
    assert said(kind="agent_died", agents=[9], detail="killed") == "agent 9 died (killed)"
    assert said(kind="fault", agents=[], detail="partition") == "fault (partition)"
    assert said(kind="teleport", agents=[1], value=2.0) == "teleport 1 2"


if __name__ == "__main__" and "--regenerate" in sys.argv:
    DATA.mkdir(parents=True, exist_ok=True)
    for name in SNAPSHOTS:
        (DATA / f"{name}.txt").write_text(screen(name), encoding="utf-8")
        print(f"wrote {DATA / name}.txt")


def test_a_mixed_fleet_shows_what_it_is_made_of_under_the_header():
    from swarm.dashboard.render import header
    from swarm.fleet_label import fleet_label

    fleet = fleet_label(["bicycle", "unicycle", "double-integrator", "bicycle"], [0.2, 0.31, 0.4, 0.25])
    assert fleet == "2 bicycle, 1 double-integrator, 1 unicycle, r 0.20-0.40 m"
    text = text_of(header({**collision_snapshot(), "fleet": fleet}, 0.0, WIDTH))
    assert "robots: 2 bicycle, 1 double-integrator, 1 unicycle, r 0.20-0.40 m" in text
    assert "robots" not in text_of(header(collision_snapshot(), 0.0, WIDTH))  # bicycles of 0.25 m: as before
    assert fleet_label(["bicycle"] * 3, [0.25] * 3) == ""
    assert fleet_label(["unicycle"] * 3, [0.25] * 3) == "3 unicycle, r 0.25 m"

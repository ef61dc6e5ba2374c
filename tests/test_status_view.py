"""The live view is a pure function of a snapshot: its text is compared exactly; the
redraw pacing and the headless lines are driven by hand."""

from __future__ import annotations

import io
import json

from rich.console import Console

from swarm.commands.eval import HeadlessLines
from swarm.status_view import LiveStatus, render_status, result_line

SNAPSHOT = {
    "run_id": "20261213-041500-swap-orca-s0", "scenario": "swap", "method": "orca",
    "agents": 4, "sim_time": 6.5, "max_time": 40.0, "arrived": 1, "collisions": 2,
    "in_contact": 1, "min_clearance": -0.0123, "stuck": 0, "wall_time": 0.5,
    "stop_reason": None,
}


def text_of(renderable) -> str:
    console = Console(width=60, color_system=None, record=True, file=io.StringIO())
    console.print(renderable)
    return console.export_text()


def test_running_view():
    assert text_of(render_status(SNAPSHOT)) == (
        "╭─────────── swap · orca · 4 agents ────────────╮\n"
        "│ ━━━━╸                            6.5 / 40.0 s │\n"
        "│ arrived        1 / 4                          │\n"
        "│ collisions     2 (1 in contact now)           │\n"
        "│ min clearance  -0.012 m                       │\n"
        "│ stuck          0                              │\n"
        "│ wall time      0.5 s (13.0x real time)        │\n"
        "│ state          running                        │\n"
        "╰──────── 20261213-041500-swap-orca-s0 ─────────╯\n"
    )


def test_finished_view_before_any_clearance_and_at_time_zero():
    snapshot = dict(SNAPSHOT, sim_time=40.0, arrived=4, collisions=0, in_contact=0,
                    min_clearance=None, wall_time=0.0, stop_reason="max_time")
    assert text_of(render_status(snapshot)) == (
        "╭─────────── swap · orca · 4 agents ────────────╮\n"
        "│ ━━━━━━━━━━━━━━━━━━━━━━━━━━━━━━  40.0 / 40.0 s │\n"
        "│ arrived        4 / 4                          │\n"
        "│ collisions     0 (0 in contact now)           │\n"
        "│ min clearance  -                              │\n"
        "│ stuck          0                              │\n"
        "│ wall time      0.0 s                          │\n"
        "│ state          stopped: max_time              │\n"
        "╰──────── 20261213-041500-swap-orca-s0 ─────────╯\n"
    )


def test_result_line():
    summary = dict(SNAPSHOT, arrived=3, collisions=0, min_clearance=0.1, sim_time=12.35,
                   wall_time=0.84, stop_reason="deadlock")
    assert result_line(summary) == (
        "swap · orca · 4 agents: 3/4 arrived, 0 collisions, min clearance +0.100 m, "
        "stopped (deadlock) at 12.35 s simulated in 0.8 s")


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_live_view_redraws_at_most_every_interval_of_its_clock():
    clock = FakeClock()
    console = Console(width=60, color_system=None, force_terminal=True, file=io.StringIO())
    drawn = []
    with LiveStatus(console, clock=clock, interval=0.1) as view:
        for now, force in [(100.0, False), (100.05, False), (100.1, False), (100.15, False),
                           (100.16, True), (100.3, False)]:
            clock.now = now
            drawn.append(view.update(SNAPSHOT, force=force))
    assert drawn == [True, False, True, False, True, True]
    assert "swap · orca · 4 agents" in console.file.getvalue()


def test_headless_lines_one_per_simulated_second():
    stream = io.StringIO()
    lines = HeadlessLines(stream)
    for tick in range(1, 70):
        lines(dict(SNAPSHOT, tick=tick, sim_time=round(tick * 0.05, 6)))
    lines(dict(SNAPSHOT, tick=70, sim_time=3.5, stop_reason="arrived"))  # the end: no line
    printed = [json.loads(line) for line in stream.getvalue().splitlines()]
    assert [(p["type"], p["tick"]) for p in printed] == [("metrics", 20), ("metrics", 40),
                                                         ("metrics", 60)]

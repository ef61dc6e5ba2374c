"""The end-of-run table: the contract's figures in order, the extra times only when the
summary has them, the run directory under it."""

from __future__ import annotations

import io
from pathlib import Path

from rich.console import Console

from swarm.dashboard import summary_table

SUMMARY = {
    "run_id": "20261213-041500-swap-rlorca-s0", "scenario": "swap", "method": "rl-orca",
    "agents": 4, "seed": 0, "clock": "realtime", "ticks": 251, "sim_time": 12.55,
    "arrived": 3, "collisions": 1, "min_clearance": -0.0123, "mean_extra_time": 1.234,
    "max_extra_time": 2.5, "deadline_misses": 2, "invalid_messages": 0, "wall_time": 12.81,
    "stop_reason": "max_time", "arrival_times": [10.0, 10.5, None, 11.0],
}


def text_of(renderable, styles: bool = False) -> str:
    console = Console(width=60, color_system="standard" if styles else None,
                      force_terminal=styles, record=True, file=io.StringIO())
    console.print(renderable)
    return console.export_text(styles=styles)


def test_summary_table():
    run_dir = Path("runs/20261213-041500-swap-rlorca-s0")
    assert text_of(summary_table(SUMMARY, run_dir=run_dir)) == (
        "run 20261213-041500-swap-rlorca-s0 · finished: max_time\n"
        "scenario          swap    \n"
        "method            rl-orca \n"
        "agents            4       \n"
        "seed              0       \n"
        "clock             realtime\n"
        "ticks             251     \n"
        "simulated time    12.55 s \n"
        "arrived           3 / 4   \n"
        "collisions        1       \n"
        "min clearance     -0.012 m\n"
        "mean extra time   1.23 s  \n"
        "max extra time    2.50 s  \n"
        "deadline misses   2       \n"
        "invalid messages  0       \n"
        "wall time         12.8 s  \n"
        "run directory  runs/20261213-041500-swap-rlorca-s0\n"
    )


def row(text: str, name: str) -> str:
    """The line of the table that starts with ``name``, without its trailing blanks."""
    return next(line.rstrip() for line in text.splitlines() if name in line)


def test_extra_times_only_when_present_and_dashes_for_nulls():
    summary = {k: v for k, v in SUMMARY.items() if not k.endswith("extra_time")}
    text = text_of(summary_table(dict(summary, min_clearance=None)))
    assert "extra time" not in text and "run directory" not in text
    assert row(text, "min clearance") == "min clearance     -"
    text = text_of(summary_table(dict(SUMMARY, mean_extra_time=None)))
    assert row(text, "mean extra time") == "mean extra time   -"


def test_collisions_stand_out():
    styled = row(text_of(summary_table(SUMMARY), styles=True), "collisions")
    assert styled.endswith(" \x1b[1;31m1\x1b[0m")
    calm = row(text_of(summary_table(dict(SUMMARY, collisions=0)), styles=True), "collisions")
    assert calm.endswith(" 0") and "\x1b[1;31m" not in calm

"""Fault schedules: the TOML file is checked entry by entry, and a scheduled run does what
the file says, when it says."""

from __future__ import annotations

import json

import pytest

from cli_support import run_swarm
from swarm.errors import UsageError
from swarm.runlog import read_run_log
from swarm.runtime.schedule import load_schedule


def _write(tmp_path, text):
    path = tmp_path / "faults.toml"
    path.write_text(text)
    return path


def test_a_schedule_is_read_in_time_order(tmp_path):
    path = _write(tmp_path, """
[[fault]]
at = 3.0
latency = 80
drop = 0.2

[[fault]]
at = 1.0
kill = [3, 4]
pause = [5]
for = 1.5
""")
    schedule = load_schedule(path, agents=8)
    kinds = [(f.at, f.kind, f.agents) for f in schedule.faults]
    assert kinds == [(1.0, "kill", (3, 4)), (1.0, "pause", (5,)), (3.0, "link", ())]
    assert schedule.faults[2].latency == pytest.approx(0.08) and schedule.faults[2].jitter is None
    assert [f.kind for f in schedule.due(0.5)] == []
    assert [f.kind for f in schedule.due(2.0)] == ["kill", "pause"]
    assert [f.kind for f in schedule.due(2.0)] == []  # each once
    assert [f.kind for f in schedule.due(10.0)] == ["link"]


@pytest.mark.parametrize("text, message", [
    ("[[fault]]\nat = 1\nkil = [1]\n", "unknown key"),
    ("[[fault]]\nat = -1\nkill = [1]\n", "`at`"),
    ("[[fault]]\nkill = [1]\n", "`at`"),
    ("[[fault]]\nat = 1\nkill = [8]\n", "agent ids 0 to 7"),
    ("[[fault]]\nat = 1\npause = [1]\n", "`for`"),
    ("[[fault]]\nat = 1\ndrop = 1.5\n", "probability"),
    ("[[fault]]\nat = 1\n", "says nothing happens"),
    ("[[fault]]\nat = 1\nkill = [1]\nfor = 2\n", "`for` goes with"),
    ("[[faults]]\nat = 1\n", "unknown table"),
    ("[[fault]\nat = 1", "not valid TOML"),
])
def test_a_bad_schedule_names_the_entry_and_the_problem(tmp_path, text, message):
    with pytest.raises(UsageError, match=message):
        load_schedule(_write(tmp_path, text), agents=8)


def test_launch_refuses_a_bad_schedule_before_starting_anything(tmp_path):
    path = _write(tmp_path, "[[fault]]\nat = 1\nkill = [9]\n")
    ran = run_swarm("launch", "--scenario", "swap", "--agents", "4", "--faults", path, "--out", tmp_path / "x",
                    cwd=tmp_path, timeout=60)
    assert ran.returncode == 2 and "fault 1" in ran.stderr
    assert not (tmp_path / "x").exists()


def test_a_scheduled_run_kills_pauses_cuts_and_changes_the_link_on_time(tmp_path):
    path = _write(tmp_path, """
[[fault]]
at = 1.0
kill = [1]

[[fault]]
at = 1.5
pause = [3]
for = 0.5

[[fault]]
at = 2.0
cut = [5]
for = 0.5

[[fault]]
at = 2.5
latency = 20
jitter = 4
drop = 0.05
""")
    out = tmp_path / "run"
    ran = run_swarm("launch", "--scenario", "flower", "--agents", "8", "--restart", "--faults", path,
                    "--headless", "--out", out, cwd=tmp_path, timeout=120)
    assert ran.returncode == 0, ran.stderr
    summary = json.loads((out / "summary.json").read_text())
    events = read_run_log(out).events
    faults = [(e["tick"], e["agents"], e["detail"]) for e in events if e["kind"] == "fault"]
    assert [f[1] for f in faults] == [[1], [3], [5], []]
    assert [f[0] for f in faults] == [21, 31, 41, 51]  # applied as tick 20, 30, 40, 50 began
    died = [e for e in events if e["kind"] == "agent_died"]
    assert died and died[0]["agents"] == [1] and died[0]["tick"] <= 21 + 20
    braking = {e["agents"][0] for e in events if e["kind"] == "agent_braking"}
    assert {3, 5} <= braking  # the paused and the cut-off agents' vehicles braked
    rt = summary["runtime"]["faults"]
    assert (rt["latency_ms"], rt["jitter_ms"], rt["drop"]) == (20.0, 4.0, 0.05)
    assert rt["drops_injected"] >= 10  # 0.5 s of agent 5's views and actions, at least
    # Whether the swarm stays out of contact through all of this is measured, not promised,
    # here: see scripts/robustness.py (docs/robustness.md).
    assert summary["ticks"] > 60 and summary["min_clearance"] is not None


def test_launch_carries_out_the_process_faults_when_their_time_comes(tmp_path):
    import signal

    from swarm.commands.launch import _ProcessFaults

    class Launcher:
        def __init__(self):
            self.sent = []

        def signal(self, name, signum):
            self.sent.append((name, signum))

    path = _write(tmp_path, "[[fault]]\nat = 1.0\nkill = [1]\npause = [2]\nfor = 60\n\n"
                            "[[fault]]\nat = 1.5\nkill_world = true\n")
    launcher = Launcher()
    faults = _ProcessFaults(launcher, load_schedule(path, agents=4))
    faults.step(None)
    faults.step(0.9)
    assert launcher.sent == []
    faults.step(1.2)
    assert launcher.sent == [("agent-1", signal.SIGKILL), ("agent-2", signal.SIGSTOP)]
    faults.step(1.5)
    assert launcher.sent[2:] == [("world", signal.SIGKILL)]
    faults.step(5.0)
    assert len(launcher.sent) == 3  # each once; the pause lasts its 60 s

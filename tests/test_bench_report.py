"""scripts/bench_runtime.py's document (scripts/runtime_bench/report.py and template.md):
rendered from a kept results.json, it is exactly the text the script wrote before its prose
moved into the template (tests/data/bench_runtime_render.md, written by that version; its
targets since rewritten for the echo floor's, its view sizes and sweep for the view's
reach), and the script runs on a tiny size; the page's hand-written part outlives a rerun."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from runtime_bench.report import fill, render, sections  # noqa: E402

DATA = Path(__file__).parent / "data"


def test_the_document_is_the_one_the_script_wrote_before_the_template():
    saved = json.loads((DATA / "bench_runtime_results.json").read_text())
    text = render(saved["results"], saved["sweep"], argparse.Namespace(**saved["args"]), saved["facts"],
                  saved["started"], tuple(saved["code"]))
    assert text == (DATA / "bench_runtime_render.md").read_text()


def test_template_paragraphs_become_one_line_and_tables_stay_as_they_are():
    parts = sections("comment\n@@ a\nOne\nparagraph $x.\n\n| t |\n| --- |\n\n- item\n- $x\n@@ b\nB\n")
    assert parts == {"a": "One\nparagraph $x.\n\n| t |\n| --- |\n\n- item\n- $x\n", "b": "B\n"}
    assert fill(parts["a"], {"x": 2}) == "One paragraph 2.\n\n| t |\n| --- |\n\n- item\n- 2"


def test_the_cpu_target_says_not_measured_when_the_samples_saw_no_cpu():
    """A run too short for /proc's 10 ms clock ticks reads 0 ms of CPU a tick: the target's
    line says it was not measured rather than dropping out of the page; with figures it
    gives the ratio."""
    from runtime_bench.analysis import verdicts

    real = {"n": 2, "failed": False, "cpu_ms_per_tick": 0.0, "view_bytes": 100.0}
    echo = {"n": 2, "failed": False, "cpu_ms_per_tick": 0.0}
    lines = [line for line in verdicts([real], {2: echo}) if "the echo agent's" in line]
    assert len(lines) == 1 and "not measured" in lines[0]
    lines = [line for line in verdicts([dict(real, cpu_ms_per_tick=0.65)], {2: dict(echo, cpu_ms_per_tick=0.5)})
             if "the echo agent's" in line]
    assert lines == ["- An agent's CPU per tick at most 1.3 x the echo agent's: **met**: x1.30 at 2."]


def test_the_real_time_factor_is_of_the_stepping_not_of_the_wait_after_it():
    """The benchmark divides by the world's stepping_wall_time; a summary written before
    that figure existed falls back on its wall_time."""
    from runtime_bench.analysis import stepping_wall_time

    assert stepping_wall_time({"wall_time": 17.0, "runtime": {"stepping_wall_time": 15.1}}) == 15.1
    assert stepping_wall_time({"wall_time": 17.0, "runtime": {}}) == 17.0
    assert stepping_wall_time({"wall_time": 17.0, "runtime": {"stepping_wall_time": None}}) == 17.0


def test_the_runtime_benchmark_runs_echo_and_real_agents_on_a_tiny_size():
    """Two agents for 1 s, echo floor then real agents (nothing timed: the machine's load
    and the figures may be anything, the document must come out whole)."""
    ran = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "bench_runtime.py"), "--agents", "2", "--seconds", "1",
         "--sweep", "3", "--run-views", "3", "--no-write", "--max-load", "1000", "--load-wait", "0", "--max-busy", "100000",
         "--busy-wait", "0", "--reruns", "0", "--sample-interval", "0.2", "--join-timeout", "120"],
        capture_output=True, text=True, cwd=ROOT, timeout=400, check=False)
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert "## Against the echo floor" in ran.stdout, ran.stdout
    section = ran.stdout.split("## Against the echo floor")[1]
    echo_row = next(line for line in section.splitlines() if line.startswith("| 2 |"))
    assert len(echo_row.split("|")) == 11  # agents and the eight figures, real / echo
    assert "An agent's CPU per tick at most 1.3 x the echo agent's" in ran.stdout
    assert "- A view 100 ms old answered" in ran.stdout
    assert "## View sizes over a run, in process" in ran.stdout


def test_the_agent_profile_sorts_main_thread_samples_into_the_parts_of_an_answer(tmp_path):
    """scripts/profile_agent.py on py-spy's collapsed stacks: Zenoh's threads are left
    out, a stack inside the view's decoding counts there though answer() is above it."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import profile_agent

    top = "0x1 (libc.so.6);_run_module_as_main (<frozen runpy>:198)"
    main = f"{top};Agent._loop (swarm/runtime/agent.py:289)"
    raw = tmp_path / "raw.txt"
    raw.write_text(f"{main};Agent.answer (a.py:1);unpack_view (m.py:2);unpackb (c:3) 5\n"
                   f"{main};Agent.answer (a.py:1);decide (rlorca/decision.py:9) 3\n"
                   f"{top};Agent._loop (swarm/runtime/agent.py:274);recv (zenoh) 7\n"
                   "Thread._bootstrap (threading.py:1002);Thread.run (threading.py:982) 11\n")
    total, parts = profile_agent.summarise(raw)
    assert total == 15
    assert parts == {"decoding and checking the view": 5, "the decision (rlorca.decision.decide)": 3,
                     "waiting for a view (blocked in Zenoh's channel)": 7}


def test_a_rerun_keeps_the_hand_written_part_of_the_page(tmp_path, monkeypatch):
    import bench_runtime

    page = tmp_path / "runtime.md"
    monkeypatch.setattr(bench_runtime, "DOC", page)
    assert bench_runtime.with_hand_written("# new\n") == "# new\n"  # no page yet
    page.write_text(f"# old figures\n\n{bench_runtime.HAND_WRITTEN}\n\n## A profile (by hand)\n")
    assert bench_runtime.with_hand_written("# new figures\n") == (
        f"# new figures\n\n{bench_runtime.HAND_WRITTEN}\n\n## A profile (by hand)\n")


def test_the_agent_cpu_profile_runs_on_a_tiny_size():
    """scripts/profile_agent.py --cpu: two real agents for 1 s, every part's CPU timed in the
    agent processes (nothing timed here: the figures may be anything, the table must come)."""
    ran = subprocess.run([sys.executable, str(ROOT / "scripts" / "profile_agent.py"), "--cpu", "--agents", "2",
                          "--seconds", "1"], capture_output=True, text=True, cwd=ROOT, timeout=300, check=False)
    assert ran.returncode == 0, ran.stderr[-3000:]
    rows = {line.split("|")[1].strip() for line in ran.stdout.splitlines() if line.startswith("| ")}
    assert {"decide", "decode the view", "answer()", "answer(): its own lines", "put the action"} <= rows, ran.stdout

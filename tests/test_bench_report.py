"""scripts/bench_runtime.py's document (scripts/runtime_bench/report.py and template.md):
rendered from a kept results.json, it is exactly the text the script wrote before its prose
moved into the template (tests/data/bench_runtime_render.md, written by that version; its
targets since rewritten for the echo floor's), and the script runs on a tiny size."""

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


def test_the_runtime_benchmark_runs_echo_and_real_agents_on_a_tiny_size():
    """Two agents for 1 s, echo floor then real agents (nothing timed: the machine's load
    and the figures may be anything, the document must come out whole)."""
    ran = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "bench_runtime.py"), "--agents", "2", "--seconds", "1",
         "--sweep", "3", "--no-write", "--max-load", "1000", "--load-wait", "0", "--max-busy", "100000",
         "--busy-wait", "0", "--reruns", "0", "--sample-interval", "0.2", "--join-timeout", "120"],
        capture_output=True, text=True, cwd=ROOT, timeout=400, check=False)
    assert ran.returncode == 0, ran.stderr[-3000:]
    assert "## Against the echo floor" in ran.stdout, ran.stdout
    section = ran.stdout.split("## Against the echo floor")[1]
    echo_row = next(line for line in section.splitlines() if line.startswith("| 2 |"))
    assert len(echo_row.split("|")) == 11  # agents and the eight figures, real / echo
    assert "An agent's CPU per tick at most 1.3 x the echo agent's" in ran.stdout
    assert "- A view 100 ms old answered" in ran.stdout

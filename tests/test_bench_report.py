"""scripts/bench_runtime.py's document (scripts/runtime_bench/report.py and template.md):
rendered from a kept results.json, it is exactly the text the script wrote before its prose
moved into the template (tests/data/bench_runtime_render.md, written by that version)."""

from __future__ import annotations

import argparse
import json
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

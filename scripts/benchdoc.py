"""Keeps docs/benchmarks.md as named sections that each benchmark script rewrites in place."""

from __future__ import annotations

import datetime as _dt
import re
from pathlib import Path

HEADER = """# Benchmarks

Measured on this project's machine by the scripts in `scripts/`; each section names the
command that produced it. Rerun a script to refresh its section.
"""


def update_section(path: Path, key: str, title: str, body: str) -> None:
    """Replace (or append) the section ``key`` of the markdown file ``path``."""
    text = path.read_text() if path.exists() else HEADER
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    block = f"<!-- section:{key} -->\n## {title}\n\nMeasured {stamp}.\n\n{body.strip()}\n<!-- /section:{key} -->\n"
    pattern = re.compile(rf"<!-- section:{re.escape(key)} -->.*?<!-- /section:{re.escape(key)} -->\n", re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _: block, text)
    else:
        text = text.rstrip() + "\n\n" + block
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)

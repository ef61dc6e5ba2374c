"""The run directory: its name (the run id), ``summary.json`` and where the log goes.

A run id reads ``<UTC date>-<UTC time>-<scenario>-<method>-s<seed>``, e.g.
``20261213-041500-flower-rlorca-s0`` (the method without its dash, so the id is also a
clean Zenoh key chunk). Runs started in the same second get ``-2``, ``-3``, ... appended.

``summary.json`` is written once, when the run ends, atomically (a temporary file renamed
into place), so a reader never sees half of it. See docs/run-directory.md for its fields.
"""

from __future__ import annotations

import json
import os
import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

SUMMARY_FILE = "summary.json"
DEFAULT_ROOT = Path("runs")

VOLATILE_FIELDS = ("run_id", "started_at", "wall_time")
"""summary.json fields that differ between two runs of the same seed."""

CONTRACT_FIELDS = (
    "scenario", "method", "agents", "seed", "clock", "ticks", "sim_time", "arrived",
    "arrival_times", "collisions", "min_clearance", "final_states", "invalid_messages",
    "deadline_misses", "wall_time",
)
"""The fields the contract promises in every summary.json."""

_ID_UNSAFE = re.compile(r"[^A-Za-z0-9_]+")


def make_run_id(scenario: str, method: str, seed: int, now: datetime) -> str:
    """The run id for a run started at ``now`` (converted to UTC)."""
    stamp = now.astimezone(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return f"{stamp}-{_ID_UNSAFE.sub('', scenario)}-{_ID_UNSAFE.sub('', method)}-s{seed}"


class RunDirectoryTaken(Exception):
    """The directory asked for already holds a run."""


def create_run_dir(run_id: str, out: Path | None = None, root: Path = DEFAULT_ROOT
                   ) -> tuple[str, Path]:
    """Create the run directory and return ``(run_id, path)``.

    With ``out``: that directory, which may exist but must not hold a run already
    (:class:`RunDirectoryTaken`). Without: ``root/<run_id>``, suffixed ``-2``, ``-3``, ...
    (and the run id with it) when taken; creation is atomic, so two runs never share one.
    """
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise RunDirectoryTaken(f"{out} exists and is not a directory")
        if out.is_dir() and any(out.iterdir()):
            raise RunDirectoryTaken(f"{out} is not empty")
        out.mkdir(parents=True, exist_ok=True)
        return run_id, out
    root.mkdir(parents=True, exist_ok=True)
    candidate, n = run_id, 1
    while True:
        try:
            (root / candidate).mkdir()
            return candidate, root / candidate
        except FileExistsError:
            n += 1
            candidate = f"{run_id}-{n}"


def write_summary(run_dir: Path, summary: Mapping[str, Any]) -> Path:
    """Write ``summary.json`` in ``run_dir`` atomically; returns its path."""
    path = Path(run_dir) / SUMMARY_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)
    return path


def read_summary(run_dir: Path) -> dict[str, Any] | None:
    """The run's summary, or None when it was never written (a killed run)."""
    path = Path(run_dir) / SUMMARY_FILE
    if not path.exists():
        return None
    return json.loads(path.read_text())


def build_summary(
    setup: Mapping[str, Any],
    metrics: Mapping[str, Any],
    *,
    wall_time: float,
    invalid_messages: int = 0,
    deadline_misses: int = 0,
) -> dict[str, Any]:
    """summary.json: the run's ``setup`` (run_id, scenario, method, agents, seed, clock and
    its parameters), the run-time ``metrics`` (:meth:`rlorca.simulator.Simulator.summary`
    or the world's equivalent), the message counters and ``wall_time`` [s]."""
    summary: dict[str, Any] = {key: setup[key] for key in
                               ("run_id", "scenario", "method", "agents", "seed", "clock")}
    summary.update(metrics)
    summary["invalid_messages"] = int(invalid_messages)
    summary["deadline_misses"] = int(deadline_misses)
    summary["wall_time"] = round(float(wall_time), 3)
    for key, value in setup.items():
        summary.setdefault(key, value)
    missing = [key for key in CONTRACT_FIELDS if key not in summary]
    assert not missing, f"summary lacks contract fields {missing}"
    return summary

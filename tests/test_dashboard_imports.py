"""``import swarm.dashboard`` loads rich and nothing of Zenoh (nor numpy, msgpack or the other
heavy packages): checked in a fresh interpreter, since this one may have loaded them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("zenoh", "numpy", "msgpack", "mcap", "matplotlib", "torch", "rlorca")

PROBE = """
import importlib, json, pkgutil, sys
import swarm.dashboard
for info in pkgutil.walk_packages(swarm.dashboard.__path__, "swarm.dashboard."):
    importlib.import_module(info.name)
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
"""


def loaded_by(code: str) -> list[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=ROOT, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_dashboard_loads_rich_and_no_heavy_package():
    loaded = loaded_by(PROBE)
    assert "rich" in loaded
    heavy = sorted(set(HEAVY) & set(loaded))
    assert not heavy, f"swarm.dashboard loaded {heavy}; the dashboard renders plain dicts only"


def test_the_probe_sees_a_heavy_import():
    """The check itself can fail: a process that did load one is caught."""
    assert "numpy" in loaded_by("import numpy\n" + PROBE)

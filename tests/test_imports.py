"""``import rlorca`` stays light: no torch, zenoh, rich or matplotlib (checked in a fresh
interpreter, since this one may have loaded them for other tests)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("torch", "zenoh", "rich", "matplotlib")
ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import importlib, json, pkgutil, sys
import rlorca
after_package = sorted({m.split(".")[0] for m in sys.modules})
# Every core module too (the training code may need torch; it is not imported by rlorca).
for info in pkgutil.walk_packages(rlorca.__path__, "rlorca."):
    if not info.name.startswith("rlorca.training"):
        importlib.import_module(info.name)
after_modules = sorted({m.split(".")[0] for m in sys.modules})
print(json.dumps({"package": after_package, "modules": after_modules}))
"""


def probe(prelude: str = "") -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", prelude + PROBE], capture_output=True, text=True, env=env,
                         cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def loaded():
    return probe()


def test_import_rlorca_loads_no_heavy_dependency(loaded):
    heavy = sorted(set(HEAVY) & set(loaded["package"]))
    assert not heavy, f"`import rlorca` loaded {heavy}; import them lazily inside the function that needs them"


def test_core_modules_load_no_heavy_dependency(loaded):
    heavy = sorted(set(HEAVY) & set(loaded["modules"]))
    assert not heavy, f"importing the rlorca core modules loaded {heavy}"


def test_the_probe_sees_a_heavy_import():
    """The check itself can fail: a process that did load one is caught."""
    pytest.importorskip("rich")
    assert "rich" in probe("import rich.console\n")["package"]

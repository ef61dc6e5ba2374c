"""scripts/obstacle_sets.py: the sets docs/obstacles.md names, and bad --params refused."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

import obstacle_sets  # noqa: E402


def test_the_sets_are_the_documented_ones():
    cases, seeds = obstacle_sets.SETS["tuning"]
    assert cases == (("blocks", 100), ("corridor", 12), ("doorway", 12), ("crossing", 16)) and seeds == (0, 1, 2, 3)
    cases, seeds = obstacle_sets.SETS["held-out"]
    assert seeds == (10, 11, 12, 13)
    assert {n for n, _ in cases} == {"doorway", "crossing", "corridor", "blocks"}
    assert sum(a for _, a in cases) * len(seeds) == 800  # the "of 800" of docs/obstacles.md


@pytest.mark.parametrize("text", ["{\"nope\": 1}", "[1]", "not json"])
def test_bad_params_exit_2_with_a_message(tmp_path, capsys, text):
    path = tmp_path / "p.json"
    path.write_text(text)
    with pytest.raises(SystemExit) as exc:
        obstacle_sets.main(["--params", str(path)])
    assert exc.value.code == 2
    assert str(path) in capsys.readouterr().err

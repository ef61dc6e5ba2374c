"""scripts/density_sweep.py: the sets it promises, reuse only of what the same code made,
and the page's figures from the runs' rows, by hand."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
sys.path.insert(0, str(SCRIPTS))

import density_sweep as ds  # noqa: E402


def members(set_name):
    return {(f.scenario, n, seed) for f in ds.SETS[set_name] for n in f.sizes for seed in f.seeds}


def test_the_report_set_is_the_one_the_issue_names():
    report = {f.scenario: f for f in ds.SETS["report"]}
    assert report["circle"].spacings == (2.0, 2.5, 3.0, 4.0)
    assert min(report["circle"].sizes) == 4 and max(report["circle"].sizes) == 64
    assert report["flower"].spacings == (2.5, 3.0, 4.0)
    assert min(report["flower"].sizes) == 12 and max(report["flower"].sizes) == 60
    assert report["random"].sizes == (20, 40, 80) and report["random"].seeds == tuple(range(10))
    assert report["random"].spacings == (2.5, 3.0, 4.0)


def test_tuning_shares_no_size_or_seed_with_the_report():
    tuning, report = members("tuning"), members("report")
    assert not tuning & report
    for family in ds.SETS["tuning"]:
        held_out = next(f for f in ds.SETS["report"] if f.scenario == family.scenario)
        assert not set(family.sizes) & set(held_out.sizes)
        if family.scenario == "random":
            assert not set(family.seeds) & set(held_out.seeds)
    assert members("quick") <= tuning and members("ablation") <= tuning  # never the report


def test_the_fresh_set_shares_no_size_or_seed_with_the_other_two():
    """A third set, for checking a choice once more on members neither of the others names:
    circles and flowers (one start each) of other sizes, random crowds on other seeds."""
    fresh = members("fresh")
    assert not fresh & members("tuning") and not fresh & members("report")
    for family in ds.SETS["fresh"]:
        others = [f for name in ("tuning", "report") for f in ds.SETS[name] if f.scenario == family.scenario]
        if family.scenario == "random":
            assert not any(set(family.seeds) & set(f.seeds) for f in others)
        else:
            assert not any(set(family.sizes) & set(f.sizes) for f in others)


def test_finished_runs_are_reused_only_when_the_same_code_made_them(tmp_path, monkeypatch):
    run = ds.Run("rl-orca", "swap", 2, 4.0, 0)
    calls = []

    def fake_execute(r, policy_path):
        calls.append(r)
        return {"run": {}, "arrived": 2, "agents": 2, "collisions": 0, "min_clearance": 0.1,
                "stop_reason": "arrived", "sim_time": 3.0, "max_time": 20.0, "wall_time": 0.1}

    monkeypatch.setattr(ds, "execute", fake_execute)
    policy = tmp_path / "policy.npz"
    policy.write_bytes(b"one policy")
    first = ds.run_all([run], policy, tmp_path / "cache", jobs=1, log=lambda m: None)
    again = ds.run_all([run], policy, tmp_path / "cache", jobs=1, log=lambda m: None)
    assert len(calls) == 1 and again[run] == first[run]
    policy.write_bytes(b"another policy")  # other code (here: another policy): run again
    ds.run_all([run], policy, tmp_path / "cache", jobs=1, log=lambda m: None)
    assert len(calls) == 2
    other = ds.Run("rl-orca", "swap", 2, 4.0, 1)  # another run: not the first one's row
    ds.run_all([other], policy, tmp_path / "cache", jobs=1, log=lambda m: None)
    assert calls[-1] == other


def test_the_fingerprint_follows_the_sources_and_the_way_a_run_is_made(tmp_path, monkeypatch):
    policy = tmp_path / "p.npz"
    policy.write_bytes(b"x")
    base = ds.code_fingerprint(policy)
    assert ds.code_fingerprint(policy) == base
    monkeypatch.setattr(ds.inspect, "getsource", lambda obj: "def execute(): other")
    assert ds.code_fingerprint(policy) != base


def test_a_real_run_gives_the_row_the_page_reads():
    row = ds.execute(ds.Run("rl-orca", "swap", 2, 4.0, 0), str(_policy()))
    assert row["agents"] == 2 and row["arrived"] == 2 and row["collisions"] == 0
    assert row["stop_reason"] == "arrived" and row["min_clearance"] > 0


def _policy():
    from rlorca.policy import default_policy_path

    return default_policy_path()


def _row(arrived, agents, contacts=0, clearance=0.05):
    return {"arrived": arrived, "agents": agents, "collisions": contacts, "min_clearance": clearance,
            "stop_reason": "arrived" if arrived == agents else "deadlock", "sim_time": 10.0, "max_time": 30.0,
            "wall_time": 1.0}


def test_the_page_counts_by_hand():
    results = {
        ds.Run("rl-orca", "random", 30, 3.0, 100): _row(28, 30),
        ds.Run("rvo2", "random", 30, 3.0, 100): _row(30, 30, contacts=3, clearance=-0.001),
        ds.Run("rl-orca", "random", 30, 3.0, 101): _row(30, 30),
        ds.Run("rvo2", "random", 30, 3.0, 101): _row(30, 30),
        ds.Run("rl-orca", "circle", 10, 2.0, 0): _row(10, 10),
        ds.Run("rvo2", "circle", 10, 2.0, 0): _row(0, 10),
    }
    page = ds.render(results, "quick", "defaults", ["header"])
    assert "| rl-orca, random | 1/2 | 58/60 | 0 in 0 runs | 0.0500 m |" in page
    assert "| rvo2, random | 1/2 | 60/60 | 3 in 1 runs | -0.0010 m |" in page
    assert "| **rl-orca, all** | 2/3 | 68/70 | 0 in 0 runs | 0.0500 m |" in page
    assert "missed in 1 runs: `rl-orca-random30-sp3-s100`" in page
    assert "| 30 | **58/60** · 60/60, **3 contacts** |" in page
    assert ds.worst(results, "defaults", 5) == [ds.Run("rl-orca", "random", 30, 3.0, 100)]


def test_bad_options_are_refused_with_exit_status_2(capsys):
    with pytest.raises(SystemExit) as exc:
        ds.main(["--jobs", "0"])
    assert exc.value.code == 2
    assert "--jobs must be at least 1" in capsys.readouterr().err

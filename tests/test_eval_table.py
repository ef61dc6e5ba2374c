"""scripts/eval_table.py: the page's numbers are the runs' summaries; the RVO2 adapter puts
agents where pyrvo says; aggregates and words by hand."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
sys.path.insert(0, str(SCRIPTS))

import eval_table  # noqa: E402
import results_table  # noqa: E402
import rvo2_reference  # noqa: E402
from rlorca.scenarios import make_scenario  # noqa: E402
from swarm.rundir import VOLATILE_FIELDS, read_summary  # noqa: E402
from swarm.runlog import read_run_log  # noqa: E402

HAVE_PYRVO = rvo2_reference.available()
needs_pyrvo = pytest.mark.skipif(not HAVE_PYRVO, reason="pyrvo (RVO2's wrapper) not installed")
QUICK_METHODS = ["orca", "rvo2"] if HAVE_PYRVO else ["orca"]


def section_rows(page: str, title: str) -> list[list[str]]:
    """The body rows of the first table under heading ``### title``."""
    section = page.split(f"### {title}\n", 1)[1].split("\n### ", 1)[0]
    lines = [line for line in section.splitlines() if line.startswith("| ")]
    return [[cell.strip() for cell in line.strip("|").split(" | ")] for line in lines[2:]]


def test_the_page_shows_the_numbers_of_the_run_summaries(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "results.md"
    status = eval_table.main(["--scenarios", "swap3", "--methods", *QUICK_METHODS,
                              "--max-time", "3", "--jobs", "1", "--runs-dir", str(runs),
                              "--out", str(out)])
    assert status == 0
    page = out.read_text()
    rows = {row[0]: row for row in section_rows(page, "swap, 3 agents")}
    assert sorted(rows) == sorted(QUICK_METHODS)
    assert "cut at 3 s" in page
    for method, row in rows.items():
        summary = read_summary(runs / f"swap3-{method}-s0")
        assert summary["method"] == method and summary["sim_time"] == pytest.approx(3.0)
        assert row == results_table.run_cells(summary)
        # ... and read back by hand, without the formatting code:
        cells = dict(zip(results_table.COLUMNS, row))
        assert cells["arrived"] == f"{summary['arrived']}/3"
        assert cells["contacts"] == str(summary["collisions"])
        assert float(cells["min clearance [m]"]) == pytest.approx(summary["min_clearance"], abs=5e-5)
        assert cells["stop"] == "max_time at 3.00 s"
        if summary["arrived"] < 3:
            assert f"max_time: {summary['arrived']}/3 arrived" in cells["outcome"]
    if HAVE_PYRVO:
        assert rows["rvo2"][7] == rows["rvo2"][8] == "n/a (holonomic)"


def test_a_worker_pool_gives_the_same_runs_as_one_process(tmp_path):
    summaries = []
    for jobs in (1, 2):
        runs = tmp_path / f"runs{jobs}"
        assert eval_table.main(["--scenarios", "swap3", "--methods", *QUICK_METHODS,
                                "--max-time", "1", "--jobs", str(jobs), "--runs-dir", str(runs),
                                "--out", str(tmp_path / f"r{jobs}.md")]) == 0
        summaries.append({p.name: {k: v for k, v in read_summary(p).items()
                                   if k not in VOLATILE_FIELDS} for p in runs.iterdir()})
    assert summaries[0] == summaries[1]


def test_a_table_of_a_mixed_fleet_runs_every_method_with_the_fleets_models_and_radii(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "mix.md"
    assert eval_table.main(["--scenarios", "swap3", "--methods", *QUICK_METHODS, "--max-time", "1", "--jobs", "1",
                            "--dynamics", "mix", "--radius", "0.2:0.4", "--runs-dir", str(runs),
                            "--out", str(out)]) == 0
    orca = read_summary(runs / "swap3-orca-s0")
    assert orca["dynamics"] == ["bicycle", "unicycle", "double-integrator"]
    assert all(0.2 <= r <= 0.4 for r in orca["radii"])
    if HAVE_PYRVO:
        rvo2 = read_summary(runs / "swap3-rvo2-s0")
        assert rvo2["radii"] == orca["radii"]  # RVO2's discs are the fleet's
    assert "--dynamics mix --radius 0.2:0.4" in out.read_text()
    assert eval_table.main(["--dynamics", "tank", "--methods", "orca", "--out", str(out)]) == 2


def test_bad_options_exit_2_and_write_nothing(tmp_path, capsys):
    params = tmp_path / "params.json"
    params.write_text(json.dumps({"time_horizn": 3}))
    out = tmp_path / "results.md"
    assert eval_table.main(["--params", str(params), "--methods", "orca", "--out", str(out)]) == 2
    assert "time_horizn" in capsys.readouterr().err
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "x").write_text("")
    assert eval_table.main(["--runs-dir", str(taken), "--methods", "orca", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert not out.exists()


# -- the RVO2 adapter ----------------------------------------------------------------------
def test_preferred_velocity_by_hand():
    goals = np.array([[3.0, 4.0], [0.0, 0.5], [1.0, 0.0]])
    arrived = np.array([False, False, True])
    pref = rvo2_reference.preferred_velocities(np.zeros((3, 2)), goals, arrived, 1.0, 1.0)
    np.testing.assert_allclose(pref, [[0.6, 0.8], [0.0, 0.5], [0.0, 0.0]])


@needs_pyrvo
def test_rvo2_agents_are_where_pyrvo_puts_them():
    import pyrvo

    scenario = make_scenario("swap", 4)
    run = rvo2_reference.Rvo2Run(scenario)
    # The same agents set up by hand with pyrvo's own calls, driven at 1 m/s at their goals.
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(0.05)
    sim.set_agent_defaults(5.0, 10, 2.0, 2.0, 0.25, 1.0)
    for x, y in scenario.starts[:, :2]:
        sim.add_agent((float(x), float(y)))
    for _ in range(30):  # 1.5 s: nobody arrives (each is 2.8 m from its goal)
        for i in range(4):
            p = np.array(sim.get_agent_position(i).to_tuple())
            to_goal = scenario.goals[i] - p
            v = to_goal / max(1.0, np.linalg.norm(to_goal))
            sim.set_agent_pref_velocity(i, (float(v[0]), float(v[1])))
        sim.do_step()
        run.step()
        by_hand = np.array([sim.get_agent_position(i).to_tuple() for i in range(4)])
        np.testing.assert_allclose(run.states[:, :2], by_hand, atol=1e-6)
        np.testing.assert_allclose(run.states[:, :2], run.positions())
        np.testing.assert_allclose(run.velocities, run.pyrvo_velocities())
    speed = np.linalg.norm(run.velocities, axis=1)
    np.testing.assert_allclose(run.states[:, 3], speed)


@needs_pyrvo
def test_rvo2_run_directory_holds_pyrvos_positions_and_no_smoothness(tmp_path):
    scenario = make_scenario("swap", 3, max_time=2.0)
    summary = rvo2_reference.run_rvo2(scenario, tmp_path, run_id="t")
    log = read_run_log(tmp_path)
    assert summary == read_summary(tmp_path)
    assert summary["method"] == "rvo2" and summary["ticks"] == len(log.ticks) == 40
    np.testing.assert_allclose(log.states[-1], summary["final_states"], atol=1e-6)
    assert summary["steer_rate"] is None and summary["jerk"] is None
    assert "holonomic" in summary["smoothness"]
    assert np.isnan(log.actions).all()
    assert summary["params"]["rvo2"]["time_horizon"] == 2.0


# -- aggregates and words, by hand ---------------------------------------------------------
def fake(seed, arrived, collisions, clearance, mean_extra, max_extra, ratio, steer, stop):
    return {"method": "rl-orca", "seed": seed, "agents": 20, "arrived": arrived,
            "collisions": collisions, "min_clearance": clearance, "stuck": 20 - arrived,
            "mean_extra_time": mean_extra, "max_extra_time": max_extra,
            "path_length_ratio": ratio, "steer_rate": steer, "jerk": steer,
            "stop_reason": stop, "sim_time": 10.0}


def test_aggregate_over_seeds_by_hand():
    runs = [fake(0, 20, 0, 0.10, 1.0, 2.0, 1.1, 0.2, "arrived"),
            fake(1, 10, 3, -0.02, 4.0, 9.0, 1.4, 0.4, "deadlock"),
            fake(2, 0, 0, 0.05, None, None, None, 0.3, "deadlock")]
    agg = results_table.aggregate(runs)
    assert (agg["arrived"], agg["agents"], agg["collisions"]) == (30, 60, 3)
    assert agg["min_clearance"] == -0.02
    assert agg["mean_extra_time"] == pytest.approx((20 * 1.0 + 10 * 4.0) / 30)  # 2.0
    assert agg["max_extra_time"] == 9.0
    assert agg["path_length_ratio"] == pytest.approx((20 * 1.1 + 10 * 1.4) / 30)  # 1.2
    assert agg["steer_rate"] == pytest.approx(0.3)
    assert dict(agg["stops"]) == {"arrived": 1, "deadlock": 2}
    cells = dict(zip(results_table.COLUMNS, results_table.aggregate_cells(agg)))
    assert cells["arrived"] == "30/60 (50.0%)" and cells["contacts"] == "3"
    assert cells["min clearance [m]"] == "-0.0200" and cells["stop"] == "arrived ×1, deadlock ×2"
    words = results_table.aggregate_outcome(agg)
    assert words == ("**2/3 seeds failed** (s1: deadlock 10/20, 3 contacts; "
                     "s2: deadlock 0/20)")


def test_outcome_says_what_failed():
    assert results_table.outcome(fake(0, 20, 0, 0.1, 1, 1, 1, 0, "arrived")) == \
        "all 20 arrived, no contact"
    assert results_table.outcome(fake(0, 0, 1, -0.1, None, None, None, 0, "deadlock")) == \
        "**deadlock: 0/20 arrived, 20 stuck**, **1 contact**"
    assert results_table.number(None, "mean_extra_time") == results_table.NONE
    assert math.isclose(float(results_table.number(-0.01384, "min_clearance")), -0.0138)


def test_the_models_page_gathers_each_fleets_overview_rows(tmp_path):
    import models_table

    for k, (name, _) in enumerate(models_table.FLEETS):
        (tmp_path / name).write_text(
            f"# Results\n\n- command: `python scripts/eval_table.py --k {k}`\n\n## Overview\n\n"
            "| method | what it is | runs | everyone arrived | runs with contacts | contacts | deadlocks | "
            "stopped at the time limit | smallest clearance [m] |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
            f"| rl-orca | the paper | 18 | {k}/18 | 0 | 0 | 0 | 1 | 0.0340 |\n\n## What this shows\n")
    out = tmp_path / "models.md"
    assert models_table.main(["--docs", str(tmp_path), "--out", str(out)]) == 0
    page = out.read_text()
    for k, (name, what) in enumerate(models_table.FLEETS):
        assert f"## {what}" in page and f"--k {k}" in page and f"| rl-orca | 18 | {k}/18 | 0 | 0 | 0 | 1 | 0.0340 |" in page
    (tmp_path / models_table.FLEETS[1][0]).unlink()
    assert models_table.main(["--docs", str(tmp_path), "--out", str(out)]) == 2

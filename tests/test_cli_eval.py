"""``swarm`` and ``swarm eval`` run as a user runs them: a subprocess, its exit status, its
output and the run directory it leaves."""

from __future__ import annotations

import hashlib
import json
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from cli_support import (
    finish, random_policy, read_line, run_swarm, started_swarm, swarm_env,
)
from swarm.rundir import CONTRACT_FIELDS, SUMMARY_FILE, VOLATILE_FIELDS
from swarm.runlog import LOG_FILE, read_run_log
from swarm.runsetup import SETUP_FILE

SWAP4 = ("eval", "--scenario", "swap", "--agents", "4", "--method", "orca", "--max-time", "6")
RUN_ID = re.compile(r"^\d{8}-\d{6}-swap-orca-s0(-\d+)?$")


def summary_of(run_dir):
    return json.loads((run_dir / SUMMARY_FILE).read_text())


def test_help_lists_the_commands_that_exist(tmp_path):
    result = run_swarm("--help", cwd=tmp_path)
    assert result.returncode == 0
    commands = re.findall(r"^    (\w+)\s", result.stdout, flags=re.M)
    assert commands == ["launch", "eval", "watch", "router", "world", "agent", "deploy", "train", "plot",
                        "explain"]


def test_building_the_parser_imports_nothing_heavy(tmp_path):
    # rlorca itself (numpy, piqp) may load: `train` takes its option defaults from
    # rlorca.training's config. torch, plotting, logging and networking must not.
    code = ("import sys; from swarm.cli import build_parser; build_parser(); "
            "print(' '.join(m for m in ('torch', 'matplotlib', 'mcap', 'rich', 'zenoh') "
            "if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=swarm_env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ""


def test_option_names_match_rlorca():
    from rlorca.decision import Method
    from rlorca.scenarios import SCENARIOS
    from swarm.options import METHOD_NAMES, SCENARIO_NAMES

    assert SCENARIO_NAMES == SCENARIOS
    assert METHOD_NAMES == tuple(m.value for m in Method)


def test_eval_writes_the_contract_run_directory(tmp_path):
    out = tmp_path / "run"
    result = run_swarm(*SWAP4, "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert str(out) in result.stdout
    assert sorted(p.name for p in out.iterdir()) == [SETUP_FILE, SUMMARY_FILE, LOG_FILE]
    summary = summary_of(out)
    assert [f for f in CONTRACT_FIELDS if f not in summary] == []
    assert (summary["scenario"], summary["method"], summary["agents"], summary["seed"]) == (
        "swap", "orca", 4, 0)
    assert summary["clock"] == "lockstep"
    assert summary["ticks"] == 120 and summary["sim_time"] == pytest.approx(6.0)
    assert summary["stop_reason"] == "max_time"
    assert len(summary["arrival_times"]) == 4
    assert summary["arrived"] == sum(t is not None for t in summary["arrival_times"])
    assert isinstance(summary["collisions"], int)
    assert isinstance(summary["min_clearance"], float)
    assert [len(s) for s in summary["final_states"]] == [4, 4, 4, 4]
    assert summary["invalid_messages"] == 0 and summary["deadline_misses"] == 0
    assert 0 < summary["wall_time"] < 60
    for extra in ("stop_reason", "arrival_rate", "stuck", "mean_extra_time", "max_extra_time",
                  "path_length_ratio", "steer_rate", "jerk", "spacing", "max_time", "dt",
                  "radius", "policy", "policy_sha256", "versions", "params"):
        assert extra in summary, extra
    assert summary["policy"] is None and summary["dt"] == 0.05 and summary["max_time"] == 6.0


def test_default_run_directories_are_named_by_run_id_and_never_shared(tmp_path):
    for _ in range(2):
        result = run_swarm(*SWAP4, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2
    for run_dir in runs:
        assert RUN_ID.match(run_dir.name), run_dir.name
        assert summary_of(run_dir)["run_id"] == run_dir.name


def test_out_refuses_a_directory_that_holds_a_run(tmp_path):
    out = tmp_path / "run"
    assert run_swarm(*SWAP4, "--out", out, cwd=tmp_path).returncode == 0
    before = (out / SUMMARY_FILE).read_text()
    result = run_swarm(*SWAP4, "--out", out, cwd=tmp_path)
    assert result.returncode == 2
    assert "--out" in result.stderr and "Traceback" not in result.stderr
    assert (out / SUMMARY_FILE).read_text() == before


@pytest.mark.parametrize("args, hint", [
    (("--scenario", "swap", "--agents", "1"), "--agents 2 or more"),
    (("--scenario", "flower", "--agents", "3"), "--agents 4 or more"),
    (("--scenario", "swap", "--spacing", "0"), "--spacing"),
    (("--scenario", "swap", "--spacing", "0.5"), "--spacing 1 or more"),
    (("--scenario", "swap", "--spacing", "nan"), "--spacing"),
    (("--scenario", "swap", "--max-time", "0"), "--max-time"),
    (("--scenario", "swap", "--max-time", "-3"), "--max-time"),
    (("--scenario", "swap", "--seed", "-1"), "--seed"),
    (("--scenario", "random", "--agents", "30", "--spacing", "0.1"), "--spacing"),
    (("--scenario", "swap", "--method", "magic"), "choose from"),
    (("--scenario", "swirl",), "neither a scenario"),
    (("--scenario", "no-such-map.toml",), "no-such-map.toml: cannot read the scenario file"),
    (("--agents", "4",), "--scenario"),
    (("--scenario", "swap", "--agents", "four"), "--agents"),
    (("--scenario", "swap", "--policy", "no-such.npz"), "--policy no-such.npz: no such file"),
    (("--scenario", "swap", "--dynamics", "tank"), "--dynamics: unknown robot model 'tank'; choose one of bicycle"),
    (("--scenario", "swap", "--radius", "0"), "--radius: radius '0' must be a positive number of metres"),
    (("--scenario", "swap", "--radius", "-0.3"), "--radius: radius '-0.3' must be a positive number"),
    (("--scenario", "swap", "--radius", "big"), "--radius: radius 'big' must be a positive number"),
    (("--scenario", "swap", "--radius", "0.4:0.2"), "LO must not exceed HI"),
])
def test_bad_arguments_exit_2_with_a_helpful_message(tmp_path, args, hint):
    result = run_swarm("eval", *args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert hint in result.stderr
    assert "Traceback" not in result.stderr
    assert result.stdout == ""
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("content, problem", [
    (lambda path: path.write_text("not a policy"), "its 12 bytes are not a .npz archive"),
    (lambda path: path.write_bytes(np.random.default_rng(0).bytes(4096)), "its 4,096 bytes are not a .npz archive"),
    (lambda path: np.savez(path, w1=np.zeros((3, 3))), "it has no layer0, obs_scale, goal_clip (it holds w1)"),
    (lambda path: np.savez(path, layer0=np.zeros((3, 3)), layer1=np.zeros(3), obs_scale=np.ones(8), goal_clip=1.0),
     "policy layers have shapes [(3, 3), (3,)]"),
])
def test_an_unreadable_policy_file_exits_2_naming_it_and_what_was_expected(tmp_path, content, problem):
    bad = tmp_path / "bad.npz"
    content(bad)
    if not bad.exists():  # np.savez adds .npz only to a name without it
        bad = tmp_path / "bad.npz"
    result = run_swarm("eval", "--scenario", "swap", "--policy", bad, cwd=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert f"--policy: {bad} is not a policy file: {problem}" in lines[0]
    assert "expected a .npz archive (numpy.savez) holding layer0, layer1, ..." in lines[0]
    assert "swarm train" in lines[0] and "pickle" not in lines[0]


def test_missing_shipped_policy_exits_1_and_says_to_train(tmp_path):
    from rlorca.policy import default_policy_path

    if default_policy_path().exists():
        pytest.skip("a policy is shipped")
    result = run_swarm("eval", "--scenario", "swap", "--agents", "3", cwd=tmp_path)
    assert result.returncode == 1
    assert "swarm train" in result.stderr and "--policy" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("method", ["rl-orca", "rl"])
def test_policy_methods_run_with_a_given_policy(tmp_path, method):
    policy = random_policy(tmp_path / "policy.npz")
    out = tmp_path / "run"
    result = run_swarm("eval", "--scenario", "swap", "--agents", "3", "--method", method,
                       "--max-time", "2", "--policy", policy, "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = summary_of(out)
    assert summary["method"] == method and summary["ticks"] == 40
    assert summary["policy"] == str(policy.resolve())
    assert summary["policy_sha256"] == hashlib.sha256(policy.read_bytes()).hexdigest()


def test_same_seed_gives_the_same_run(tmp_path):
    policy = random_policy(tmp_path / "policy.npz")
    args = ("eval", "--scenario", "random", "--agents", "5", "--seed", "3", "--method",
            "rl-orca", "--policy", policy, "--max-time", "4")
    runs = []
    for name in ("a", "b", "c"):
        seed = ("--seed", "4") if name == "c" else ()
        result = run_swarm(*args, *seed, "--out", tmp_path / name, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        runs.append(summary_of(tmp_path / name))
    a, b, c = ({k: v for k, v in s.items() if k not in VOLATILE_FIELDS} for s in runs)
    assert a == b
    assert a["final_states"] != c["final_states"]
    log_a, log_b = read_run_log(tmp_path / "a"), read_run_log(tmp_path / "b")
    assert (log_a.states == log_b.states).all() and (log_a.actions == log_b.actions).all()
    assert log_a.events == log_b.events


def test_headless_prints_only_json_lines(tmp_path):
    out = tmp_path / "run"
    result = run_swarm(*SWAP4, "--headless", "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    metrics = [line for line in lines if line["type"] == "metrics"]
    assert [m["sim_time"] for m in metrics] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert {"arrived", "collisions", "min_clearance", "stuck", "tick"} <= set(metrics[0])
    assert lines[-1]["type"] == "summary" and len(lines) == len(metrics) + 1
    final = {k: v for k, v in lines[-1].items() if k != "type"}
    assert final == summary_of(out)


def test_clock_is_accepted_and_recorded_as_lockstep(tmp_path):
    out = tmp_path / "run"
    result = run_swarm(*SWAP4, "--clock", "realtime", "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "ignored" in result.stderr
    assert summary_of(out)["clock"] == "lockstep"


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_writes_what_exists(tmp_path, signum, status):
    out = tmp_path / "run"
    with started_swarm("eval", "--scenario", "circle", "--method", "orca", "--max-time", "900",
                       "--headless", "--out", out, cwd=tmp_path) as proc:
        first = json.loads(read_line(proc))
        assert first["type"] == "metrics"
        proc.send_signal(signum)
        stdout, stderr = finish(proc)
    assert proc.returncode == status, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    summary = summary_of(out)
    assert summary["stop_reason"] == "interrupted"
    assert json.loads(stdout.splitlines()[-1])["stop_reason"] == "interrupted"
    log = read_run_log(out)
    assert log.complete and len(log.ticks) == summary["ticks"] >= 20


def test_no_command_exits_2_with_usage(tmp_path):
    result = run_swarm(cwd=tmp_path)
    assert result.returncode == 2 and "usage: swarm" in result.stderr


def test_missing_command_modules_are_left_out_and_broken_ones_say_why(tmp_path, monkeypatch,
                                                                      capsys):
    import swarm.cli
    import swarm.commands

    (tmp_path / "broken.py").write_text("import no_such_package_for_swarm_tests\n")
    monkeypatch.setattr(swarm.commands, "__path__", [*swarm.commands.__path__, str(tmp_path)])
    monkeypatch.setattr(swarm.cli, "COMMANDS", ("eval", "no_such_command", "broken"))
    parser = swarm.cli.build_parser()
    help_text = parser.format_help()
    assert "no_such_command" not in help_text and "broken" in help_text
    assert swarm.cli.main(["broken", "--anything"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm broken: error: this command is unavailable")
    assert "no_such_package_for_swarm_tests" in err


def test_params_file_overrides_decision_params_and_is_recorded(tmp_path):
    params = tmp_path / "params.json"
    params.write_text(json.dumps({"safety_margin": 0.05, "time_horizon": 3.0}))
    out = tmp_path / "run"
    result = run_swarm(*SWAP4, "--params", params, "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    decision = summary_of(out)["params"]["decision"]
    assert decision["safety_margin"] == 0.05 and decision["time_horizon"] == 3.0
    assert decision["max_neighbours"] == 10  # the fields not in the file keep their defaults


def test_params_file_sets_recovery_params_too_and_both_are_recorded(tmp_path):
    params = tmp_path / "params.json"
    params.write_text(json.dumps({"stall_time": 3.5, "escape": False, "safety_margin": 0.04}))
    out = tmp_path / "run"
    result = run_swarm(*SWAP4, "--params", params, "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    recorded = summary_of(out)["params"]
    assert recorded["recovery"]["stall_time"] == 3.5 and recorded["recovery"]["escape"] is False
    assert recorded["recovery"]["back_off_time"] == 2.5 and recorded["decision"]["safety_margin"] == 0.04
    setup = json.loads((out / SETUP_FILE).read_text())
    assert setup["recovery"] == recorded["recovery"] and setup["decision"] == recorded["decision"]


@pytest.mark.parametrize("text, hint", [
    ('{"safety_marign": 0.05}', "unknown key(s) ['safety_marign']"),
    ('{"time_horizon": -1}', "time_horizon must be positive"),
    ('{"steer_weight": "8"}', "Expected `float`, got `str` - at `$.steer_weight`"),
    ('{"max_neighbours": 2.5}', "Expected `int`, got `float` - at `$.max_neighbours`"),
    ('{"safety_margin": ">=0"}', "Expected `float`, got `str` - at `$.safety_margin`"),
    ('{"enabled": "no"}', "Expected `bool`, got `str` - at `$.enabled`"),
    ('{"stall_time": 0}', "RecoveryParams.stall_time must be positive"),
    ('{"time_horizon": ', "not valid JSON"),
    ('[0.05]', "not an object"),
])
def test_bad_params_files_exit_2_naming_the_problem(tmp_path, text, hint):
    params = tmp_path / "params.json"
    params.write_text(text)
    result = run_swarm(*SWAP4, "--params", params, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert hint in result.stderr and "--params" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "runs").exists()


def test_a_missing_params_file_exits_2(tmp_path):
    result = run_swarm(*SWAP4, "--params", tmp_path / "nope.json", cwd=tmp_path)
    assert result.returncode == 2
    assert "cannot read" in result.stderr and "Traceback" not in result.stderr


def test_a_mixed_fleet_with_radii_from_the_seed_is_recorded_per_agent(tmp_path):
    """--dynamics mix takes the models in turn by id; --radius LO:HI draws from the seed, the
    same radii again from the same seed; setup.json, summary.json and the log carry them."""
    from swarm.runlog import read_run_log
    from swarm.runsetup import read_setup

    args = ("eval", "--scenario", "swap", "--agents", "5", "--dynamics", "mix", "--radius", "0.2:0.4", "--seed", "4")
    runs = []
    for name in ("a", "b"):
        result = run_swarm(*args, "--headless", "--out", tmp_path / name, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        runs.append(json.loads((tmp_path / name / SUMMARY_FILE).read_text()))
    summary = runs[0]
    assert summary["dynamics"] == ["bicycle", "unicycle", "double-integrator", "bicycle", "unicycle"]
    assert all(0.2 <= r <= 0.4 for r in summary["radii"]) and len(set(summary["radii"])) == 5
    assert runs[1]["radii"] == summary["radii"] and runs[1]["final_states"] == summary["final_states"]
    setup = read_setup(tmp_path / "a")
    assert [a.dynamics for a in setup.scenario.agents] == summary["dynamics"]
    assert [m.radius for m in setup.scenario.models()] == summary["radii"]
    log = read_run_log(tmp_path / "a" / "trajectory.mcap")
    assert log.scenario["dynamics"] == summary["dynamics"] and log.scenario["radii"] == summary["radii"]


def test_a_policy_trained_for_another_robot_model_is_refused(tmp_path):
    """The policy file records the model `swarm train --dynamics` trained it for; a run with
    agents of another model refuses it (exit 2, naming the file and both models)."""
    from rlorca.policy import load_policy

    policy = load_policy()
    unicycle = tmp_path / "unicycle.npz"
    type(policy)(policy.layers, policy.obs_scale, policy.goal_clip, {"dynamics": "unicycle"}).save(unicycle)
    for fleet in (("--dynamics", "bicycle"), ("--dynamics", "mix")):
        result = run_swarm("eval", "--scenario", "swap", "--agents", "3", *fleet, "--policy", unicycle, cwd=tmp_path)
        assert result.returncode == 2, result.stderr
        assert "trained for unicycle robots" in result.stderr and "Traceback" not in result.stderr
    ok = run_swarm("eval", "--scenario", "swap", "--agents", "3", "--dynamics", "unicycle", "--policy", unicycle,
                   "--headless", "--out", tmp_path / "ok", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr

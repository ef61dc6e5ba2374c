"""The run's setup (swarm/runsetup.py): built once, written to setup.json, read back whole;
a run started from a copy of it is the same run."""

from __future__ import annotations

import dataclasses
import json

import msgpack
import numpy as np
import pytest

from cli_support import run_swarm
from rlorca.decision import DecisionParams
from rlorca.recovery import RecoveryParams
from rlorca.scenarios import make_scenario
from swarm.errors import UsageError
from swarm.evaluation import Run
from swarm.net.faults import LinkFaults
from swarm.options import PolicyChoice
from swarm.rundir import VOLATILE_FIELDS
from swarm.runsetup import (
    SETUP_FILE,
    FaultSetup,
    RunSetup,
    ScenarioSetup,
    Timing,
    decode_setup,
    encode_setup,
    load_params,
)
from swarm.runtime.schedule import Fault


def _setup(**changes) -> RunSetup:
    base = RunSetup("r1", "2026-12-18T00:00:00+00:00",
                    ScenarioSetup.from_scenario(make_scenario("random", 5, seed=3)), "orca", seed=3)
    return dataclasses.replace(base, **changes)


def test_a_setup_reads_back_equal_to_the_last_bit():
    setup = _setup(decision=DecisionParams(safety_margin=0.07, max_neighbours=4),
                   recovery=RecoveryParams(stall_time=3.25, escape=False),
                   timing=Timing(clock="lockstep", max_rate=40.0),
                   faults=FaultSetup(LinkFaults(0.02, 0.005, 0.1),
                                     (Fault(1.0, "kill", (1, 2)), Fault(2.0, "link", latency=0.05))))
    again = decode_setup(encode_setup(setup), "test")
    assert again == setup
    scenario = make_scenario("random", 5, seed=3)
    assert np.array_equal(again.scenario_value().starts, scenario.starts)
    assert np.array_equal(again.scenario_value().goals, scenario.goals)


def test_every_field_is_written_even_those_a_file_left_out():
    # A document that gives one field still writes all of them back (msgspec alone would
    # leave the defaults out of the instance, and so out of what it writes).
    text = encode_setup(_setup())
    partial = json.loads(text)
    partial["recovery"] = {"stall_time": 3.0}
    written = json.loads(encode_setup(decode_setup(json.dumps(partial), "test")))
    assert written["recovery"] == {**dataclasses.asdict(RecoveryParams()), "stall_time": 3.0}


@pytest.mark.parametrize("change, message", [
    (lambda d: d["decision"].update(steer_weigth=2.0), "unknown key 'steer_weigth' at `$.decision`"),
    (lambda d: d["scenario"]["agents"][1].update(speed=1), "unknown key 'speed' at `$.scenario.agents[1]`"),
    (lambda d: d["decision"].update(steer_weight="8"), "Expected `float`, got `str` - at `$.decision.steer_weight`"),
    (lambda d: d["scenario"]["agents"][0].update(goal=[1.0]), "Expected `array` of length 2, got 1 - at `$.scenario.agents[0].goal`"),
    (lambda d: d["timing"].update(clock="fast"), "clock must be one of"),
    (lambda d: d.update(version=99), "version 99 is not one this swarm reads"),
    (lambda d: d.pop("scenario"), "missing required field `scenario`"),
])
def test_a_bad_setup_is_refused_naming_the_key(change, message):
    data = json.loads(encode_setup(_setup()))
    change(data)
    with pytest.raises(UsageError, match="^where: ") as caught:
        decode_setup(json.dumps(data), "where")
    assert message in str(caught.value)


def test_params_cover_both_parameter_objects_whose_names_do_not_overlap(tmp_path):
    decision = {f.name for f in dataclasses.fields(DecisionParams)}
    recovery = {f.name for f in dataclasses.fields(RecoveryParams)}
    assert not decision & recovery  # one flat --params object can set every field
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"alpha": 2.0, "orbit_time": 5.0}))
    d, r = load_params(path)
    assert d == DecisionParams(alpha=2.0) and r == RecoveryParams(orbit_time=5.0)


def test_the_world_serves_the_setups_parameters_to_the_agents(tmp_path):
    from swarm.runtime.agent import parse_config
    from swarm.runtime.world import World

    setup = _setup(decision=DecisionParams(time_horizon=3.0), recovery=RecoveryParams(back_off_time=1.5))
    world = World(None, Run(setup, tmp_path, PolicyChoice(None, None, None)))
    config = parse_config(world.config_payload())
    assert config.decision == setup.decision and config.recovery == setup.recovery
    assert config.bike == setup.scenario.robot and config.agents == 5
    assert msgpack.unpackb(world.config_payload())["seed"] == 3
    assert config.seed == 3  # the agents' nudges follow the run's seed (rlorca.nudge)


def test_a_mixed_fleet_carries_each_models_policy_to_its_agents(tmp_path):
    # Without --policy a mixed fleet decides each model's agents with the policy shipped for
    # that model: setup.json names each file (and reads back equal), the world sends each
    # one's bytes, and an agent decides with a policy per model name.
    from rlorca.dynamics import MODELS
    from rlorca.policy import default_policy_path
    from swarm.options import load_policy, resolve_policy
    from swarm.runtime.agent import parse_config
    from swarm.runtime.world import World

    choice = resolve_policy("rl-orca", None, list(MODELS))
    setup = _setup(method="rl-orca", policy=choice.ref(), model_policies=choice.model_refs())
    assert set(setup.model_policies) == set(MODELS) - {"bicycle"}
    again = decode_setup(encode_setup(setup), "test")
    assert again == setup
    loaded = load_policy(again.method, again.policy, again.model_policies)
    assert {name: c.sha256 for name, c in loaded.by_model.items()} == {
        name: c.sha256 for name, c in choice.by_model.items()}
    config = parse_config(World(None, Run(setup, tmp_path, choice)).config_payload())
    assert set(config.policy) == set(MODELS)
    for name in MODELS:
        assert config.policy[name].flat().tobytes() == load_policy_file(default_policy_path(name)).flat().tobytes()
    with pytest.raises(ValueError, match="model_policies: unknown robot model 'hovercraft'"):
        _setup(method="rl-orca", policy=choice.ref(), model_policies={"hovercraft": choice.ref()})


def load_policy_file(path):
    from rlorca.policy import load_policy

    return load_policy(path)


def test_the_map_reads_back_and_travels_once_in_the_agents_configuration(tmp_path):
    from swarm.runtime.agent import parse_config
    from swarm.runtime.world import World

    scenario = ScenarioSetup.from_scenario(make_scenario("doorway", 4))
    setup = _setup(scenario=scenario)
    assert decode_setup(encode_setup(setup), "test") == setup
    assert len(scenario.obstacles) == 2 and scenario.obstacles[0][0] == (-0.25, 0.5)
    config = parse_config(World(None, Run(setup, tmp_path, PolicyChoice(None, None, None))).config_payload())
    assert [p.to_list() for p in config.obstacles.polygons] == [list(map(list, p)) for p in scenario.obstacles]
    bent = json.loads(encode_setup(setup))
    bent["scenario"]["obstacles"][1] = [[0, 0], [1, 1], [1, 0], [0, 1]]
    with pytest.raises(UsageError, match="obstacles\\[1\\]: the polygon intersects itself"):
        decode_setup(json.dumps(bent), "setup.json")


def _outcome(summary):
    return {k: v for k, v in summary.items() if k not in VOLATILE_FIELDS}


def test_eval_from_a_runs_setup_json_reproduces_its_summary(tmp_path):
    params = tmp_path / "params.json"
    params.write_text(json.dumps({"safety_margin": 0.05, "stall_time": 1.5}))
    first, again = tmp_path / "first", tmp_path / "again"
    ran = run_swarm("eval", "--scenario", "random", "--agents", "5", "--seed", "4", "--max-time", "12",
                    "--params", params, "--headless", "--out", first, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    ran = run_swarm("eval", "--setup", first / SETUP_FILE, "--headless", "--out", again, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    a, b = (json.loads((d / "summary.json").read_text()) for d in (first, again))
    assert _outcome(a) == _outcome(b)
    assert a["params"]["recovery"]["stall_time"] == 1.5
    setup_a, setup_b = (json.loads((d / SETUP_FILE).read_text()) for d in (first, again))
    assert setup_a["run_id"] == a["run_id"] and setup_b["run_id"] == b["run_id"]
    assert {k: v for k, v in setup_a.items() if k not in ("run_id", "started_at")} == \
           {k: v for k, v in setup_b.items() if k not in ("run_id", "started_at")}


def test_setup_stands_for_the_options_it_holds(tmp_path):
    ran = run_swarm("eval", "--scenario", "swap", "--agents", "3", "--headless", "--out", tmp_path / "a",
                    cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    ran = run_swarm("eval", "--setup", tmp_path / "a" / SETUP_FILE, "--agents", "4", "--seed", "1",
                    cwd=tmp_path)
    assert ran.returncode == 2 and "drop --agents, --seed" in ran.stderr, ran.stderr
    ran = run_swarm("eval", cwd=tmp_path)
    assert ran.returncode == 2 and "pass --scenario NAME (or --setup FILE)" in ran.stderr
    (tmp_path / "bad.json").write_text('{"run_id": 3}')
    ran = run_swarm("eval", "--setup", tmp_path / "bad.json", cwd=tmp_path)
    assert ran.returncode == 2 and "Expected `str`, got `int` - at `$.run_id`" in ran.stderr
    assert "Traceback" not in ran.stderr


def test_a_setup_whose_policy_file_changed_is_refused(tmp_path):
    from rlorca.policy import default_policy_path

    policy = tmp_path / "policy.npz"
    policy.write_bytes(default_policy_path().read_bytes())
    ran = run_swarm("eval", "--scenario", "swap", "--agents", "3", "--policy", policy, "--headless",
                    "--out", tmp_path / "a", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    data = json.loads((tmp_path / "a" / SETUP_FILE).read_text())
    assert data["policy"]["path"] == str(policy.resolve())
    data["policy"]["sha256"] = "0" * 64
    (tmp_path / "changed.json").write_text(json.dumps(data))
    ran = run_swarm("eval", "--setup", tmp_path / "changed.json", cwd=tmp_path)
    assert ran.returncode == 1 and "its sha256 differs" in ran.stderr, ran.stderr

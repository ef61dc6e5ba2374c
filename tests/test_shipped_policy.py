"""The policies shipped in the package, one per robot model: what they are, that a run picks
each model's own, and what they do on small scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca import Simulator, load_policy, make_scenario
from rlorca.dynamics import MODELS, make_model
from rlorca.dynamics.fleet import Fleet
from rlorca.policy import default_policy_path, num_params


def card_path(name):
    return default_policy_path(name).parent / ("MODEL_CARD.md" if name == "bicycle" else f"MODEL_CARD-{name}.md")


@pytest.fixture(scope="module")
def shipped():
    return {name: load_policy(default_policy_path(name)) for name in MODELS}


@pytest.mark.parametrize("name", list(MODELS))
def test_every_model_ships_the_papers_network_with_its_provenance_and_card(shipped, name):
    policy = shipped[name]
    assert default_policy_path(name).is_file(), f"no policy shipped for {name}: swarm train --dynamics {name}"
    assert policy.flat().shape == (num_params(),) == (450,)
    for key in ("command", "seed", "iterations", "wall_time", "machine", "validation"):
        assert key in policy.metadata, f"model card data {key!r} missing from the {name} policy"
    assert policy.metadata["command"].startswith("swarm train")
    if name != "bicycle":  # trained for its model, and says so (the bicycle's predates the field)
        assert policy.metadata["dynamics"] == name
        assert f"--dynamics {name}" in policy.metadata["command"]
    card = card_path(name)
    assert card.is_file(), f"{card.name} missing: python scripts/model_card.py --policy {default_policy_path(name)}"
    import hashlib

    sha = hashlib.sha256(default_policy_path(name).read_bytes()).hexdigest()
    assert sha in card.read_text(), f"{card.name} is not the card of the shipped file: rerun scripts/model_card.py"


def test_a_run_picks_each_models_own_policy(shipped):
    from swarm.options import check_policy_model, resolve_policy

    choice = resolve_policy("rl-orca", None, list(MODELS))
    decider = choice.decider
    for name in MODELS:
        assert choice.for_model(name).path == default_policy_path(name).resolve()
        assert decider[name].flat().tobytes() == shipped[name].flat().tobytes()
    check_policy_model(choice, list(MODELS))
    alone = resolve_policy("rl-orca", None, "unicycle")
    assert alone.path == default_policy_path("unicycle").resolve() and not alone.by_model
    assert alone.describe()["model_policies"] == {}
    described = choice.describe()["model_policies"]
    assert set(described) == set(MODELS) - {"bicycle"}


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("name, agents", [("swap", 3), ("swap", 4), ("swap", 8), ("flower", 10), ("random", 8)])
def test_rl_orca_with_each_shipped_policy_clears_small_scenarios(shipped, model, name, agents):
    sim = Simulator(make_scenario(name, agents), policy=shipped[model], method="rl-orca", bike=make_model(model))
    while not sim.finished:
        sim.step()
    summary = sim.summary()
    assert summary["stop_reason"] == "arrived", summary
    assert summary["collisions"] == 0
    assert summary["min_clearance"] > 0.0


def test_a_mixed_fleet_decides_each_model_with_its_own_policy(shipped):
    # Agents 0, 1, 2 are a bicycle, a unicycle and a double integrator: each one's first
    # decision is the one its own model's policy makes, alone with the others as neighbours.
    from rlorca.decision import decide

    scenario = make_scenario("swap", 3)
    fleet = Fleet([make_model(name) for name in MODELS])
    sim = Simulator(scenario, policy=dict(shipped), method="rl", bike=fleet)
    batch = sim.decide()
    for i, name in enumerate(MODELS):
        others = [j for j in range(3) if j != i]
        alone = decide(sim.states[i], sim.velocities[i], scenario.goals[i], sim.states[others, :2],
                       sim.velocities[others], policy=shipped[name], method="rl", bike=fleet.models[i],
                       nudge=0.0 if sim.nudges is None else float(sim.nudges[i]))
        np.testing.assert_array_equal(batch.actions[i], alone.action)


def test_the_shipped_bicycle_policy_drives_at_a_lone_goal(shipped):
    # One agent, no neighbour (it sees the absent neighbour), goal 5 m straight ahead.
    from rlorca.scenarios import Scenario

    sim = Simulator(Scenario("solo", np.array([[0.0, 0.0, 0.0, 0.0]]), np.array([[5.0, 0.0]]), 20.0, 1.0, 0),
                    policy=shipped["bicycle"])
    while not sim.finished:
        sim.step()
    time = sim.summary()["arrival_times"][0]
    assert time is not None and time < 5.0 / 1.0 + 2.0  # straight-line time at top speed, plus 2 s

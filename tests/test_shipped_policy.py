"""The policy shipped in the package: what it is, and what it does on small scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca import Simulator, load_policy, make_scenario
from rlorca.policy import default_policy_path, num_params


@pytest.fixture(scope="module")
def shipped():
    return load_policy()


def test_the_shipped_policy_is_the_papers_network_with_its_provenance(shipped):
    assert default_policy_path().is_file()
    assert shipped.flat().shape == (num_params(),) == (450,)
    for key in ("command", "seed", "iterations", "wall_time", "machine", "validation"):
        assert key in shipped.metadata, f"model card data {key!r} missing from the shipped policy"
    assert shipped.metadata["command"].startswith("swarm train")
    assert (default_policy_path().parent / "MODEL_CARD.md").is_file()


@pytest.mark.parametrize("name, agents", [("swap", 3), ("swap", 4), ("swap", 8), ("flower", 10), ("random", 8)])
def test_rl_orca_with_the_shipped_policy_clears_small_scenarios(shipped, name, agents):
    sim = Simulator(make_scenario(name, agents), policy=shipped, method="rl-orca")
    while not sim.finished:
        sim.step()
    summary = sim.summary()
    assert summary["stop_reason"] == "arrived", summary
    assert summary["collisions"] == 0
    assert summary["min_clearance"] > 0.0


def test_the_shipped_policy_drives_at_a_lone_goal(shipped):
    # One agent, no neighbour (it sees the absent neighbour), goal 5 m straight ahead.
    from rlorca.scenarios import Scenario

    sim = Simulator(Scenario("solo", np.array([[0.0, 0.0, 0.0, 0.0]]), np.array([[5.0, 0.0]]), 20.0, 1.0, 0),
                    policy=shipped)
    while not sim.finished:
        sim.step()
    time = sim.summary()["arrival_times"][0]
    assert time is not None and time < 5.0 / 1.0 + 2.0  # straight-line time at top speed, plus 2 s

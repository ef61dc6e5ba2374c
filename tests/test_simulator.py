"""The in-process simulator: determinism, the two-phase tick, and what each method does."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca.dynamics import bicycle
from rlorca.decision import decide_crowd
from rlorca.nudge import nudges
from rlorca.safety import Status
from rlorca.scenarios import make_scenario
from rlorca.simulator import Simulator


def run(sim, max_ticks=None):
    records = []
    while not sim.finished and (max_ticks is None or sim.tick < max_ticks):
        records.append(sim.step())
    return records


def without_wall_time(summary):
    return {k: v for k, v in summary.items() if k != "wall_time"}


def test_same_seed_gives_the_same_run(goal_seeker):
    runs = []
    for _ in range(2):
        sim = Simulator(make_scenario("random", agents=6, seed=3), policy=goal_seeker, method="rl-orca")
        runs.append((run(sim, max_ticks=120), sim.summary()))
    (records_a, summary_a), (records_b, summary_b) = runs
    assert without_wall_time(summary_a) == without_wall_time(summary_b)
    assert len(records_a) == len(records_b)
    for a, b in zip(records_a, records_b):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.status, b.status)
    # The run did something worth comparing.
    assert np.any(np.isin(records_a[-1].status, [Status.SOLVED, Status.RELAXED])) or summary_a["arrived"] > 0
    moved = np.linalg.norm(records_a[-1].states[:, :2] - make_scenario("random", 6, seed=3).starts[:, :2], axis=1)
    assert moved.max() > 0.5


def test_different_seeds_give_different_runs(goal_seeker):
    a = Simulator(make_scenario("random", agents=6, seed=3), policy=goal_seeker, method="rl-orca")
    b = Simulator(make_scenario("random", agents=6, seed=4), policy=goal_seeker, method="rl-orca")
    run(a, 20)
    run(b, 20)
    assert a.summary()["final_states"] != b.summary()["final_states"]


def test_tick_decides_from_one_snapshot_then_moves_everybody(goal_seeker):
    scenario = make_scenario("circle", agents=6, spacing=2.0)
    sim = Simulator(scenario, policy=goal_seeker, method="rl-orca")
    states = scenario.starts.copy()
    velocities = bicycle.heading_velocity(states)  # before the first step: straight wheels
    for tick in range(5):
        decision = decide_crowd(states, velocities, scenario.goals, sim.metrics.arrived.copy(), policy=goal_seeker,
                                method="rl-orca", nudges=nudges(scenario.seed, np.arange(6), tick))
        states, velocities = bicycle.step(states, decision.actions, sim.bike)
        record = sim.step()
        np.testing.assert_array_equal(record.actions, decision.actions)
        np.testing.assert_array_equal(record.states, states)
        np.testing.assert_array_equal(record.velocities, velocities)
    assert record.tick == 5 and record.time == pytest.approx(0.25)


def test_orca_deadlocks_on_the_symmetric_four_agent_swap():
    """Plain ORCA with a tracking controller on the exactly symmetric swap: the four agents
    meet in the middle, slow down together and stop short of each other, without contact
    (measured: deadlock declared at tick 261, none arrived, min clearance 0.10 m, i.e. twice
    the safety margin)."""
    sim = Simulator(make_scenario("swap", agents=4), policy=None, method="orca")
    run(sim)
    summary = sim.summary()
    assert summary["stop_reason"] == "deadlock"
    assert summary["arrived"] == 0
    assert summary["collisions"] == 0 and summary["min_clearance"] > 0
    assert summary["ticks"] < sim.max_ticks
    # Still symmetric: every agent is as far from the centre as the others.
    radii = np.linalg.norm(sim.states[:, :2], axis=1)
    assert np.ptp(radii) < 1e-9


def test_orca_reaches_the_goals_of_a_random_scenario_without_contact():
    # Seed 0 with 8 agents arrives (measured: tick 277). Not every seed does: see the report.
    sim = Simulator(make_scenario("random", agents=8, seed=0), policy=None, method="orca")
    run(sim)
    summary = sim.summary()
    assert summary["stop_reason"] == "arrived"
    assert summary["arrived"] == 8 and None not in summary["arrival_times"]
    assert summary["collisions"] == 0 and summary["min_clearance"] > 0


def test_safety_layer_keeps_a_careless_policy_out_of_contact(goal_seeker):
    """The goal seeker ignores its neighbours: alone (``rl``) it drives into them on the
    swap; under the ORCA constraints (``rl-orca``) nobody touches."""
    careless = Simulator(make_scenario("swap", agents=4), policy=goal_seeker, method="rl")
    run(careless)
    assert careless.summary()["collisions"] > 0
    safe = Simulator(make_scenario("swap", agents=4), policy=goal_seeker, method="rl-orca")
    run(safe, max_ticks=160)
    summary = safe.summary()
    assert summary["collisions"] == 0 and summary["min_clearance"] > 0


def test_methods_without_a_policy_are_refused():
    with pytest.raises(ValueError, match="policy"):
        Simulator(make_scenario("swap", agents=3), policy=None, method="rl-orca")
    with pytest.raises(ValueError, match="rl-orca, rl, orca"):
        Simulator(make_scenario("swap", agents=3), policy=None, method="dwa")


def test_summary_fields():
    sim = Simulator(make_scenario("swap", agents=3, max_time=0.5), policy=None, method="orca")
    run(sim)
    summary = sim.summary()
    assert summary["stop_reason"] == "max_time" and summary["ticks"] == 10
    assert summary["sim_time"] == pytest.approx(0.5)
    assert np.shape(summary["final_states"]) == (3, 4)
    assert len(summary["arrival_times"]) == 3


@pytest.mark.parametrize("method", ["rl-orca", "rl", "orca"])
def test_the_reference_gives_the_same_run(method):
    """With the numpy reference deciding (rlorca.decision.reference_decision, what runs where
    the kernel is not built) a small scenario runs the same."""
    from rlorca.decision import reference_decision
    from rlorca.policy import load_policy

    scenario = make_scenario("swap", 4)
    policy = None if method == "orca" else load_policy()
    a = Simulator(scenario, policy=policy, method=method)
    b = Simulator(scenario, policy=policy, method=method)
    for _ in range(60):
        ra = a.step()
        with reference_decision():
            rb = b.step()
        np.testing.assert_allclose(ra.actions, rb.actions, atol=1e-6)
        np.testing.assert_allclose(ra.states, rb.states, atol=1e-6)
        assert np.array_equal(ra.status, rb.status)


def test_advance_moves_with_the_given_actions_like_step():
    from rlorca.policy import load_policy

    scenario = make_scenario("swap", 3)
    a = Simulator(scenario, policy=load_policy())
    b = Simulator(scenario, policy=load_policy())
    for _ in range(20):
        ra = a.step()
        d = b.decide()
        rb = b.advance(d.actions, d.combined, d.status, d.backing)
        assert np.array_equal(ra.states, rb.states) and ra.tick == rb.tick


@pytest.mark.parametrize("seed", [1, 3])
def test_the_flower_with_perturbed_starts_brings_everyone_home(seed):
    """Starts moved by 1 cm and headings by 0.01 rad (scripts/perturbed_starts.py): with the
    plain QP distance (steer_weight 1) these runs left 2 and 10 of the 20 short, pairs of
    agents driving side by side past their goals; DecisionParams.steer_weight brakes instead."""
    from rlorca.policy import load_policy
    from rlorca.scenarios import perturb_starts

    scenario = perturb_starts(make_scenario("flower", 20), seed)
    sim = Simulator(scenario, policy=load_policy())
    while not sim.finished:
        sim.step()
    assert sim.stop_reason == "arrived" and sim.metrics.collisions == 0

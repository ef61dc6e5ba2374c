"""Which action the world applies at a tick: the one meant for it, a held one, or a brake.

The world's choice is unit-tested here on a World that never opens a session; what it does
over a real network is in tests/test_runtime_cli.py."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca.scenarios import make_scenario
from swarm.evaluation import Run
from swarm.net import keys
from swarm.net.messages import pack_action
from swarm.options import PolicyChoice
from swarm.runsetup import RunSetup, ScenarioSetup, Timing
from swarm.runtime.world import World


@pytest.fixture
def world(tmp_path):
    setup = RunSetup("r1", "now", ScenarioSetup.from_scenario(make_scenario("swap", 3)), "orca",
                     timing=Timing(clock="realtime", hold_ticks=2))
    w = World(None, Run(setup, tmp_path, PolicyChoice(None, None, None)))
    w.alive[0] = True  # the others are dead: only agent 0 is counted
    return w


def send(world, tick_now, view_tick, lead, accel, agent=0):
    payload = pack_action(agent, view_tick, (0.0, accel), (0.0, accel), 1, False, 10.0, 0, 0, lead)
    return world._accept(keys.action("r1", agent), payload, tick_now)


def applied(world, tick):
    answered = np.array([tick in pending for pending in world.pending])
    actions, _, _, _ = world._actions_for(tick, answered)
    return actions[0, 1]


def test_an_action_that_comes_early_waits_for_its_tick(world):
    # Views 10 and 11, each answered with a lead of 2: meant for ticks 12 and 13. The
    # answer to 11 arrives before tick 12 is stepped; tick 12 still gets the answer to 10.
    assert send(world, 11, 10, 2, 0.5) is None
    assert send(world, 11, 11, 2, -0.5) is None
    applied(world, 11)
    assert world.braking[0]  # nothing meant for 11 or before: the vehicle brakes
    assert send(world, 12, 10, 2, 0.5) == 0  # a duplicate answers tick 12
    assert applied(world, 12) == 0.5 and not world.braking[0]
    assert applied(world, 13) == -0.5


def test_a_missing_action_is_held_for_hold_ticks_then_the_vehicle_brakes(world):
    send(world, 5, 5, 0, 1.0)
    assert applied(world, 5) == 1.0
    assert applied(world, 6) == 1.0 and applied(world, 7) == 1.0  # held: 1 and 2 ticks late
    assert not world.braking[0]
    applied(world, 8)
    assert world.braking[0]  # 3 ticks late: the vehicle brakes
    assert world.deadline_misses == 3


def test_of_two_answers_for_one_tick_the_newer_view_wins_and_the_older_ones_are_forgotten(world):
    send(world, 20, 18, 2, 0.3)  # view 18, meant for 20
    send(world, 20, 19, 1, 0.7)  # view 19, also meant for 20: newer information
    send(world, 20, 17, 3, 0.1)  # a straggler from view 17, meant for 20 too: older
    assert applied(world, 20) == 0.7
    send(world, 21, 19, 2, 0.9)
    assert applied(world, 21) == 0.9
    assert sorted(world.pending[0]) == [21]


def test_an_action_too_late_even_to_hold_is_counted_and_dropped(world):
    assert send(world, 30, 20, 0, 1.0) is None
    assert world.late_actions == 1 and world.pending[0] == {}


def test_pending_actions_stay_bounded_under_a_flood_of_leads(world):
    from swarm.net.messages import MAX_LEAD

    for lead in range(MAX_LEAD + 1):
        for view_tick in range(40, 51):
            send(world, 50, view_tick, lead, 0.1)
    assert len(world.pending[0]) <= MAX_LEAD + 11
    applied(world, 50)
    assert all(t >= 50 for t in world.pending[0])


def test_the_summary_tells_how_far_ahead_the_agents_planned(world):
    assert world._runtime_figures()["lead_ticks"] == {"p50": None, "max": None}
    for view_tick, lead in ((10, 2), (11, 2), (12, 1), (13, 5)):
        send(world, view_tick, view_tick, lead, 0.0)
    send(world, 14, 14, 99, 0.0)  # invalid (lead above the protocol's limit): not counted
    assert world._runtime_figures()["lead_ticks"] == {"p50": 2, "max": 5}

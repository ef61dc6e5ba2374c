"""Which action the world applies at a tick: the one meant for it, a held one, or a brake
(swarm/runtime/actions.py); and the world's other parts without Zenoh: who is alive
(roster.py), the injected faults (world_faults.py), the metrics message and the runtime
figures (world_figures.py). What they do over a real network is in tests/test_runtime_cli.py."""

from __future__ import annotations

import io

import numpy as np
import pytest

from rlorca.dynamics.bicycle import BicycleParams
from rlorca.scenarios import make_scenario
from swarm.net import keys
from swarm.net.faults import LinkFaults
from swarm.net.messages import InvalidLog, pack_action
from swarm.runsetup import FaultSetup
from swarm.runtime.actions import ActionBook
from swarm.runtime.roster import Roster
from swarm.runtime.schedule import Fault
from swarm.runtime.world_faults import WorldFaults
from swarm.runtime.world_figures import WorldFigures

N = 3
STATES = np.zeros((N, 4))  # standing vehicles: a brake is (0, 0)


class Book(ActionBook):
    """The book with agent 0 alive and the others dead, as the world would see them."""

    alive = np.array([True, False, False])


@pytest.fixture
def book():
    return Book(N, hold_ticks=2, bike=BicycleParams(), invalid=InvalidLog("test", io.StringIO()))


def send(book, tick_now, view_tick, lead, accel, agent=0):
    payload = pack_action(agent, view_tick, (0.0, accel), (0.0, accel), 1, False, 10.0, 0, 0, lead)
    return book.accept(keys.action("r1", agent), payload, tick_now)


def applied(book, tick):
    actions, _, _, _ = book.actions_for(tick, book.answered(tick), book.alive, np.zeros(N, dtype=bool),
                                         STATES, 0.05, park=None)
    return actions[0, 1]


def test_an_action_that_comes_early_waits_for_its_tick(book):
    # Views 10 and 11, each answered with a lead of 2: meant for ticks 12 and 13. The
    # answer to 11 arrives before tick 12 is stepped; tick 12 still gets the answer to 10.
    assert send(book, 11, 10, 2, 0.5) is None
    assert send(book, 11, 11, 2, -0.5) is None
    applied(book, 11)
    assert book.braking[0]  # nothing meant for 11 or before: the vehicle brakes
    assert send(book, 12, 10, 2, 0.5) == 0  # a duplicate answers tick 12
    assert applied(book, 12) == 0.5 and not book.braking[0]
    assert applied(book, 13) == -0.5


def test_a_missing_action_is_held_for_hold_ticks_then_the_vehicle_brakes(book):
    send(book, 5, 5, 0, 1.0)
    assert applied(book, 5) == 1.0
    assert applied(book, 6) == 1.0 and applied(book, 7) == 1.0  # held: 1 and 2 ticks late
    assert not book.braking[0]
    applied(book, 8)
    assert book.braking[0]  # 3 ticks late: the vehicle brakes
    assert book.deadline_misses == 3


def test_of_two_answers_for_one_tick_the_newer_view_wins_and_the_older_ones_are_forgotten(book):
    send(book, 20, 18, 2, 0.3)  # view 18, meant for 20
    send(book, 20, 19, 1, 0.7)  # view 19, also meant for 20: newer information
    send(book, 20, 17, 3, 0.1)  # a straggler from view 17, meant for 20 too: older
    assert applied(book, 20) == 0.7
    send(book, 21, 19, 2, 0.9)
    assert applied(book, 21) == 0.9
    assert sorted(book.pending[0]) == [21]


def test_an_action_too_late_even_to_hold_is_counted_and_dropped(book):
    assert send(book, 30, 20, 0, 1.0) is None
    assert book.late_actions == 1 and book.pending[0] == {}


def test_pending_actions_stay_bounded_under_a_flood_of_leads(book):
    from swarm.net.messages import MAX_LEAD

    for lead in range(MAX_LEAD + 1):
        for view_tick in range(40, 51):
            send(book, 50, view_tick, lead, 0.1)
    assert len(book.pending[0]) <= MAX_LEAD + 11
    applied(book, 50)
    assert all(t >= 50 for t in book.pending[0])


def test_the_summary_tells_how_far_ahead_the_agents_planned(book):
    assert book.lead_figures() == {"p50": None, "max": None}
    for view_tick, lead in ((10, 2), (11, 2), (12, 1), (13, 5)):
        send(book, view_tick, view_tick, lead, 0.0)
    send(book, 14, 14, 99, 0.0)  # invalid (lead above the protocol's limit): not counted
    assert book.lead_figures() == {"p50": 2, "max": 5}


def test_an_arrived_agent_whose_answer_is_missing_parks_as_it_would_itself(book):
    class Parked:
        action, status = np.array([0.0, -1.0]), 4

    arrived = np.array([True, False, False])
    actions, combined, status, _ = book.actions_for(7, book.answered(7), book.alive, arrived, STATES, 0.05,
                                                     park=lambda i: Parked)
    assert actions[0].tolist() == [0.0, -1.0] and status[0] == 4 and not book.braking[0]
    assert book.braking[1:].all()  # the dead ones brake
    assert book.newly_braking.tolist() == []  # ... but they are not live: no braking event


def test_the_roster_turns_liveliness_into_events_and_counts_deaths():
    roster = Roster(3, hold_ticks=2)
    roster.update([(0, True), (1, True), (7, True), (None, False)], started=False)
    assert roster.alive.tolist() == [True, True, False] and roster.take_events(0, 0.0) == []
    roster.update([(1, False), (1, False), (1, True)], started=True)
    events = roster.take_events(4, 0.2, newly_braking=[2])
    assert [(e["kind"], e["agents"], e["detail"]) for e in events] == [
        ("agent_died", [1], "its process is gone; the vehicle brakes and stays as an obstacle"),
        ("agent_joined", [1], "rejoined"),
        ("agent_braking", [2], "no action for more than 2 ticks")]
    assert {(e["tick"], e["time"]) for e in events} == {(4, 0.2)}
    assert roster.deaths == 1 and roster.dead.tolist() == [False, False, False]
    assert roster.take_events(5, 0.25) == []


def test_world_faults_follow_their_schedule_and_a_resume_restores_the_link_silently():
    schedule = (Fault(1.0, "cut", (2,), duration=0.5), Fault(2.0, "link", latency=0.04, drop=0.5),
                Fault(3.0, "kill", (0,)))
    faults = WorldFaults(FaultSetup(LinkFaults(jitter=0.01), schedule), 3, seed=0, clock=lambda: 0.0)
    events = []
    faults.apply(1.0, lambda *e: events.append(e))
    assert faults.is_cut(2, 1.2) and not faults.is_cut(2, 1.5) and not faults.is_cut(1, 1.2)
    assert faults.cut_dropped == 1
    faults.apply(2.0, lambda *e: events.append(e))
    assert faults.faults == LinkFaults(0.04, 0.01, 0.5) == faults.link.faults == faults.link_in.faults
    faults.apply(3.0, lambda *e: events.append(e))
    assert [e[0] for e in events] == ["fault"] * 3 and events[2][1] == [0]
    resumed = WorldFaults(FaultSetup(LinkFaults(), schedule), 3, seed=0, clock=lambda: 0.0)
    resumed.skip_to(2.5)
    assert resumed.faults == LinkFaults(0.04, 0.0, 0.5)
    events.clear()
    resumed.apply(3.0, lambda *e: events.append(e))
    assert [e[2] for e in events] == ["killed (SIGKILL)"]  # only what comes after the resume
    faults.close()
    resumed.close()


def test_the_metrics_message_says_who_drives_brakes_waits_or_is_dead():
    from rlorca.simulator import Simulator

    sim = Simulator(make_scenario("swap", 4), policy=None, method="orca")
    figures = WorldFigures(4, np.concatenate([sim.states[:, :2], sim.goals]))
    roster = Roster(4, hold_ticks=2)
    roster.update([(0, True), (1, True), (2, True), (2, False)], started=False)
    book = ActionBook(4, 2, sim.bike, InvalidLog("test", io.StringIO()))
    book.braking[1] = True
    figures.tick_answered(0.010)
    figures.tick_answered(0.030)
    snap = figures.snapshot({"run_id": "r"}, sim, roster, book, wall=2.0, invalid_messages=1,
                            drops_injected=2, stop_reason=None)
    assert snap["agent_table"]["status"] == ["driving", "braking", "dead", "waiting"]
    assert (snap["live"], snap["braking"], snap["dead"]) == (2, 1, 1)
    assert snap["latency_ms"] == {"p50": 20.0, "p99": pytest.approx(29.8)}
    assert snap["run_id"] == "r" and snap["invalid_messages"] == 1 and snap["drops_injected"] == 2
    lo_x, lo_y, hi_x, hi_y = snap["arena"]
    assert lo_x == pytest.approx(sim.states[:, 0].min() - 1.0, abs=1e-3) and hi_y > lo_y
    runtime = figures.runtime(sim, roster, book, inbox_overflow=0, resumed_at=None, faults={})
    assert runtime["tick_latency_ms"]["max"] == 30.0 and runtime["agents_died"] == 1
    assert runtime["agents_gone_at_end"] == 2 and runtime["view_bytes_per_agent_per_s"] is None


def test_a_held_action_the_stopping_guard_refuses_on_the_worlds_state_brakes():
    """Two bicycles head on at 1 m/s, 1.2 m apart, and one far off: agent 0's held action,
    full throttle, leaves no room for both stopping paths (its own about 0.36 m, the other's
    reach about 0.36 m, in 1.2 m less both radii and the margin), so the world brakes it;
    a brake, and the same action with no one ahead, pass."""
    from rlorca.decision import DecisionParams
    from rlorca.dynamics.fleet import Fleet
    from swarm.runtime.actions import refused_holds

    fleet = Fleet.of(BicycleParams(), 3)
    states = np.array([[0.0, 0.0, 0.0, 1.0], [1.2, 0.0, np.pi, 1.0], [0.0, 30.0, 0.0, 1.0]])
    velocities = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    throttle = np.array([[0.0, 2.0], [0.0, 2.0], [0.0, 2.0]])
    held = np.array([True, False, True])
    assert refused_holds(held, throttle, states, velocities, fleet, DecisionParams(), 0.05).tolist() == [0]
    brake = fleet.brake(states, 0.05)
    assert refused_holds(held, brake, states, velocities, fleet, DecisionParams(), 0.05).tolist() == []
    far = states.copy()
    far[1, :2] = (6.0, 0.0)  # out of the free way's reach, still within sensing range
    assert refused_holds(held, throttle, far, velocities, fleet, DecisionParams(), 0.05).tolist() == []


@pytest.mark.parametrize("seed", range(4))
def test_the_held_actions_are_refused_as_each_agents_own_check_would(seed):
    """refused_holds checks every held agent in one call per robot model; each agent's
    verdict is that of stopping_path_blocked on it alone, against everyone in range (a mixed
    fleet, random states, actions and held sets)."""
    from rlorca.decision import DecisionParams, stopping_path_blocked
    from rlorca.dynamics.fleet import Fleet
    from swarm.runtime.actions import refused_holds

    rng = np.random.default_rng(seed)
    n = 40
    from rlorca.dynamics.fleet import fleet_models

    fleet = Fleet(fleet_models(n, "mix", (0.2, 0.4), seed=seed))
    states = np.c_[rng.uniform(-4, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n)]
    velocities = rng.uniform(-1, 1, (n, 2))
    actions = np.c_[rng.uniform(-0.3, 0.3, n), rng.uniform(-2, 2, n)]
    held = rng.random(n) < 0.4
    params = DecisionParams()
    expected = []
    for i in np.flatnonzero(held):
        others = np.array([j for j in range(n) if j != i
                           and np.hypot(*(states[j, :2] - states[i, :2])) <= params.sensing_range])
        if len(others) and stopping_path_blocked(
                states[i:i + 1], actions[i:i + 1], states[others, :2][None], velocities[others][None],
                np.ones((1, len(others)), dtype=bool), fleet.radii[i:i + 1], fleet.radii[others][None],
                fleet.models[i], 0.05, params.safety_margin)[0]:
            expected.append(int(i))
    got = refused_holds(held, actions, states, velocities, fleet, params, 0.05).tolist()
    assert got == expected and len(expected) > 0

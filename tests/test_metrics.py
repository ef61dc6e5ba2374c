"""RunMetrics on hand-made trajectories: contacts, clearance, arrivals, deadlock, smoothness."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca.metrics import MetricParams, ObstacleContacts, RunMetrics
from rlorca.obstacles import ObstacleMap

DT = 0.05  # [s]
R = 0.25  # [m] disc radius: contact below 0.5 m between centres


def states_at(*positions):
    """(N, 4) states standing at ``positions``."""
    p = np.asarray(positions, dtype=float)
    return np.column_stack([p, np.zeros((len(p), 2))])


def feed(metrics, trajectory, actions=None):
    """Observe one (N, 2) position array per tick; return every tick's events."""
    out = []
    for tick, positions in enumerate(trajectory, start=1):
        act = np.zeros((len(positions), 2)) if actions is None else actions[tick - 1]
        out.append(metrics.observe(tick, states_at(*positions), act))
    return out


def kinds(events):
    return [(e.kind, e.agents) for e in events]


def test_contact_counts_once_per_overlap_episode():
    # Agent 1 comes at a standing agent 0, overlaps for three ticks, backs off, touches the
    # boundary exactly (0.5 m is no contact), then overlaps again.
    gaps = [0.8, 0.45, 0.4, 0.45, 0.6, 0.5, 0.3, 1.0]
    metrics = RunMetrics(states_at([0, 0], [1.0, 0]), np.array([[9, 9], [-9, -9]]), R, 1.0, DT)
    events = feed(metrics, [[[0, 0], [g, 0]] for g in gaps])
    assert metrics.collisions == 2
    assert kinds(events[1]) == [("contact", (0, 1))]
    assert events[1][0].value == pytest.approx(-0.05)
    assert kinds(events[2]) == [] and kinds(events[3]) == []
    assert kinds(events[4]) == [("contact_end", (0, 1))]
    assert kinds(events[5]) == []  # exactly touching
    assert kinds(events[6]) == [("contact", (0, 1))]
    assert kinds(events[7]) == [("contact_end", (0, 1))]
    assert metrics.min_clearance == pytest.approx(0.3 - 0.5)
    assert metrics.summary()["collisions"] == 2


def test_simultaneous_contacts_are_separate_pairs():
    metrics = RunMetrics(states_at([0, 0], [2, 0], [4, 0]), np.zeros((3, 2)) + 50, R, 1.0, DT)
    events = feed(metrics, [[[0, 0], [0.4, 0], [0.8, 0]], [[0, 0], [0.4, 0], [0.8, 0]]])
    assert kinds(events[0]) == [("contact", (0, 1)), ("contact", (1, 2))]
    assert events[1] == []
    assert metrics.collisions == 2
    assert metrics.snapshot()["in_contact"] == 2


def test_pairs_starting_in_contact_count_once():
    metrics = RunMetrics(states_at([0, 0], [0.3, 0]), np.zeros((2, 2)) + 50, R, 1.0, DT)
    assert metrics.collisions == 1
    feed(metrics, [[[0, 0], [0.3, 0]]] * 3)
    assert metrics.collisions == 1


def test_clearance_of_a_sparse_crowd():
    # Nobody within the pair search cut-off: the clearance is still exact.
    metrics = RunMetrics(states_at([0, 0], [30, 0], [0, 40]), np.zeros((3, 2)) + 99, R, 1.0, DT)
    assert metrics.min_clearance == pytest.approx(30 - 0.5)


def test_arrival_time_and_path_length():
    # 0.1 m per tick towards a goal 1 m away: inside the 0.25 m arrival radius at tick 8.
    metrics = RunMetrics(states_at([0, 0]), np.array([[1.0, 0.0]]), R, 1.0, DT)
    events = feed(metrics, [[[0.1 * k, 0.0]] for k in range(1, 13)])
    arrivals = [(e.tick, e.agents) for tick in events for e in tick if e.kind == "arrival"]
    assert arrivals == [(8, (0,))]  # once: it stays arrived while it drives on
    summary = metrics.summary()
    assert summary["arrival_times"] == [pytest.approx(0.4)]
    assert summary["arrived"] == 1 and metrics.done
    assert summary["path_length_ratio"] == pytest.approx(0.8)  # driven until arrival / d0
    assert summary["mean_extra_time"] == pytest.approx(0.4 - 1.0)  # minus d0 / v_max


def test_agent_starting_at_its_goal_has_arrived_at_time_zero():
    metrics = RunMetrics(states_at([1, 1]), np.array([[1.1, 1.0]]), R, 1.0, DT)
    assert metrics.done and metrics.summary()["arrival_times"] == [0.0]


def test_deadlock_is_declared_after_the_window():
    params = MetricParams(deadlock_window=10.0, deadlock_progress=0.25)
    metrics = RunMetrics(states_at([0, 0], [10, 10]), np.array([[5.0, 0.0], [10.0, 10.1]]), R, 1.0, DT, params)
    ticks_to_window = round(10.0 / DT)  # 200
    stuck_at = []
    for tick in range(1, ticks_to_window + 1):
        events = metrics.observe(tick, states_at([0.0, 0.0], [10.0, 10.0]), np.zeros((2, 2)))
        stuck_at += [(e.tick, e.agents) for e in events if e.kind == "stuck"]
        if tick == ticks_to_window - 1:
            assert not metrics.deadlocked
    assert stuck_at == [(ticks_to_window, (0,))]  # agent 1 has arrived: never stuck
    assert metrics.deadlocked
    # 0.3 m of progress unsticks it.
    events = metrics.observe(ticks_to_window + 1, states_at([0.3, 0.0], [10.0, 10.0]), np.zeros((2, 2)))
    assert kinds(events) == [("unstuck", (0,))]
    assert not metrics.deadlocked


def test_small_progress_does_not_reset_the_window():
    params = MetricParams(deadlock_window=1.0, deadlock_progress=0.25)
    metrics = RunMetrics(states_at([0, 0]), np.array([[5.0, 0.0]]), R, 1.0, DT, params)
    for tick in range(1, 21):  # 0.01 m per tick: 0.2 m in the 1 s window
        metrics.observe(tick, states_at([0.01 * tick, 0.0]), np.zeros((1, 2)))
    assert metrics.deadlocked


def test_smoothness_by_hand():
    # Steering alternates 0, 0.1 rad: |change| / dt = 2 rad/s every tick after the first.
    metrics = RunMetrics(states_at([0, 0]), np.array([[50.0, 0.0]]), R, 1.0, DT)
    actions = [np.array([[0.1 * (k % 2), 0.5]]) for k in range(6)]
    feed(metrics, [[[0.01 * k, 0.0]] for k in range(1, 7)], actions)
    summary = metrics.summary()
    assert summary["steer_rate"] == pytest.approx(2.0)
    assert summary["jerk"] == pytest.approx(0.0)


def test_bad_metric_parameters_are_rejected():
    with pytest.raises(ValueError, match="deadlock_window"):
        MetricParams(deadlock_window=0.0)


def test_an_agent_coming_back_after_a_detour_is_not_stuck():
    # Pushed 2 m away from its goal over 5 s, then driving back at 0.5 m/s: it comes closer
    # than the farthest it had been, so it makes progress, although it is not yet as close
    # as it was at the start.
    params = MetricParams(deadlock_window=10.0, deadlock_progress=0.25)
    metrics = RunMetrics(states_at([0, 0]), np.array([[5.0, 0.0]]), R, 1.0, DT, params)
    tick = 0
    for k in range(100):  # 5 s: 0 -> -2 m
        tick += 1
        metrics.observe(tick, states_at([-0.02 * (k + 1), 0.0]), np.zeros((1, 2)))
    for k in range(120):  # 6 s: back from -2 m to +1 m
        tick += 1
        metrics.observe(tick, states_at([-2.0 + 0.025 * (k + 1), 0.0]), np.zeros((1, 2)))
    assert metrics.time > 10.0 and not metrics.deadlocked


def test_an_agent_circling_in_place_without_coming_closer_is_stuck():
    # Moving all the time, but on a small circle around a far point: no progress.
    params = MetricParams(deadlock_window=2.0, deadlock_progress=0.25)
    metrics = RunMetrics(states_at([0.1, 0]), np.array([[5.0, 0.0]]), R, 1.0, DT, params)
    for tick in range(1, 61):
        a = 0.3 * tick
        metrics.observe(tick, states_at([0.1 * np.cos(a), 0.1 * np.sin(a)]), np.zeros((1, 2)))
    assert metrics.deadlocked


# -- obstacle contacts -------------------------------------------------------------------------


def test_obstacle_contacts_count_once_per_agent_and_polygon():
    square = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
    m = ObstacleMap.of([square, [[3.0, -1.0], [4.0, -1.0], [4.0, 1.0], [3.0, 1.0]]])
    contacts = ObstacleContacts(m, [0.25, 0.5], 2)
    events = []
    # Agent 0 1.5 m left of the square (clearance 1.25); agent 1 midway between (1 m from each, 0.5).
    contacts.observe(0, 0.0, np.array([[-2.5, 0.0], [2.0, 0.0]]), events)
    assert events == [] and contacts.min_clearance == pytest.approx(0.5)
    # Agent 0 touches the square (0.1 m deep); agent 1 moves 0.6 m right: 0.4 m from the
    # second box, 0.1 m into it.
    contacts.observe(1, 0.05, np.array([[-1.15, 0.0], [2.6, 0.0]]), events)
    assert [(e.kind, e.agents, e.obstacle) for e in events] == [
        ("obstacle_contact", (0,), 0), ("obstacle_contact", (1,), 1)]
    assert events[0].value == pytest.approx(-0.1) and events[0].to_dict()["obstacle"] == 0
    # Still touching: no new event; then agent 0 leaves.
    events.clear()
    contacts.observe(2, 0.1, np.array([[-1.2, 0.0], [2.6, 0.0]]), events)
    assert events == []
    contacts.observe(3, 0.15, np.array([[-2.0, 0.0], [2.6, 0.0]]), events)
    assert [(e.kind, e.agents) for e in events] == [("obstacle_contact_end", (0,))]
    assert contacts.summary() == {"obstacle_collisions": 2, "min_obstacle_clearance": pytest.approx(-0.1)}


def test_no_obstacles_no_obstacle_figures():
    contacts = ObstacleContacts(ObstacleMap.of([]), 0.25, 3)
    contacts.observe(0, 0.0, np.zeros((3, 2)), [])
    assert contacts.summary() == {"obstacle_collisions": 0, "min_obstacle_clearance": None}

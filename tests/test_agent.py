"""An agent's answer to a view, in process: lockstep answers the snapshot as it is,
realtime predicts for the round trip, a stale view gets a brake, a replayed view the same
answer as before."""

from __future__ import annotations

import itertools

import msgpack
import numpy as np
import pytest

from rlorca import make_scenario
from rlorca.dynamics import bicycle
from rlorca.dynamics.bicycle import BicycleParams
from rlorca.decision import DecisionParams, decide
from rlorca.nudge import nudge
from rlorca.policy import load_policy
from rlorca.recovery import RecoveryParams
from rlorca.safety import Status
from swarm.net.messages import pack_view
from swarm.runtime.agent import MAX_LEAD, Agent, RunConfig
from swarm.runtime.neighbourhood import Neighbourhoods

NOW = 1000.0  # [s] the injected wall clock


def _agent(clock: str) -> tuple[Agent, list]:
    config = RunConfig("r", 8, "rl-orca", 0.05, clock, BicycleParams(), DecisionParams(), RecoveryParams(),
                       load_policy())
    ticks = itertools.count()
    # Every decision takes 0.1 ms by this timer: the leads planned here depend on the view
    # ages the tests choose, never on how loaded the machine is.
    return Agent(None, config, 2, wall_clock=lambda: NOW, timer=lambda: next(ticks) * 1e-4), []


def _view(tick: int, age: float, due: float | None = None) -> tuple[bytes, dict]:
    sc = make_scenario("flower", 8)
    states = sc.starts.copy()
    states[:, 3] = 0.8  # moving
    vel = bicycle.heading_velocity(states)
    pos = states[:, :2]
    block = Neighbourhoods(5.0, 10).views(pos, np.concatenate([pos, vel], 1))[2]  # all 7 others
    payload = pack_view(tick, 2, states[2], vel[2], sc.goals[2], False, *block, NOW - age, 10,
                        None if due is None else NOW - age + due)
    return payload, {"state": states[2], "vel": vel[2], "goal": sc.goals[2], "pos": np.delete(pos, 2, 0),
                     "nvel": np.delete(vel, 2, 0)}


def _sent(out):
    return msgpack.unpackb(out[-1], raw=False)


def test_in_lockstep_the_answer_is_the_decision_on_the_snapshot_itself():
    agent, out = _agent("lockstep")
    payload, v = _view(5, age=0.3)  # however old: lockstep waits for the answer
    assert agent.answer([payload], out.append)
    ref = decide(v["state"], v["vel"], v["goal"], v["pos"], v["nvel"], policy=agent.config.policy,
                 nudge=nudge(agent.config.seed, 2, 5))  # agent 2's number at tick 5
    assert _sent(out)["action"] == pytest.approx(list(ref.action), abs=0)
    assert _sent(out)["lead"] == 0


@pytest.mark.parametrize("age, lead", [(0.0, 0), (0.02, 0), (0.03, 1), (0.05, 2), (0.1, 4), (0.26, MAX_LEAD)])
def test_in_realtime_the_lead_covers_the_round_trip(age, lead):
    """The world steps every 50 ms from the view's publication on; an agent's first answer,
    whose round trip is planned as 2 x age + 2 ms, lands after ceil((2 age + 2 ms - 50 ms)
    / 50 ms) steps: 50 ms each way misses the step at 100 ms and lands two ticks late."""
    agent, out = _agent("realtime")
    payload, _ = _view(5, age)
    assert agent.answer([payload], out.append)
    assert _sent(out)["lead"] == lead


@pytest.mark.parametrize("due, lead", [(0.05, 0), (0.045, 0), (0.04, 1), (0.03, 1), (0.0, 1), (-0.01, 2)])
def test_in_realtime_the_lead_is_planned_on_the_deadline_the_view_carries(due, lead):
    """A view 20 ms old whose world stops taking actions for its tick ``due`` after it
    published it (its own work on the tick, the stepping, the log and the neighbourhoods, ate
    the rest of the period; negative: the world ran late): the round trip, 2 x 20 + 2 ms, makes
    the tick's deadline only while it is at least 42 ms after the publication, and each period
    later it makes the next tick's."""
    agent, out = _agent("realtime")
    payload, _ = _view(5, 0.02, due)
    assert agent.answer([payload], out.append)
    assert _sent(out)["lead"] == lead


def _leads(agent, out, ages):
    leads = []
    for tick, age in enumerate(ages):
        assert agent.answer([_view(tick, age)[0]], out.append)
        leads.append(_sent(out)["lead"])
    return leads


def test_the_way_back_is_planned_on_a_slow_recent_way_here():
    """Views 15 or 35 ms old: a 15 ms view's answer may take 35 ms back, so it is planned
    one tick ahead (twice its own age would say it makes the next step)."""
    agent, out = _agent("realtime")
    assert _leads(agent, out, [0.035, 0.015] * 4)[-1] == 1


def test_the_lead_windows_slow_sample_is_the_second_largest_of_the_last_ones():
    """The window the lead is planned on (kept sorted as samples come and go) gives the second
    largest of its last LEAD_WINDOW samples, the largest while it holds fewer than 5, 0 when
    empty: random sequences with many ties, against a sort of the last ones."""
    from swarm.runtime.agent import LEAD_WINDOW, _Window

    rng = np.random.default_rng(2)
    for case in range(200):
        window, samples = _Window(LEAD_WINDOW), []
        assert window.slow == 0.0
        for sample in rng.choice([0.0, 0.01, 0.02, 0.03], 60) if case % 2 else rng.exponential(0.02, 60):
            window.append(float(sample))
            samples.append(float(sample))
            last = sorted(samples[-LEAD_WINDOW:])
            assert window.slow == (last[-1] if len(last) < 5 else last[-2]) and len(window) == len(last)


def test_one_slow_view_does_not_set_the_plan():
    """The second slowest of the last 20 ways here is planned on, not the slowest: the 200 ms
    view itself lands after ceil((200 + 15 + 2 - 50) / 50) = 4 steps, the next ones in time."""
    agent, out = _agent("realtime")
    assert _leads(agent, out, [0.015] * 6 + [0.2] + [0.015] * 3) == [0] * 6 + [4] + [0] * 3


def test_a_view_too_old_to_predict_gets_a_brake():
    agent, out = _agent("realtime")
    payload, v = _view(5, age=0.6)
    assert agent.answer([payload], out.append)
    m = _sent(out)
    assert m["action"][0] == 0.0 and m["action"][1] == pytest.approx(-min(0.8 / 0.05, 2.0))
    assert m["status"] == Status.BRAKED and agent.stale_views == 1


def test_a_replayed_view_is_answered_again_for_the_last_answer_memory_ticks_only():
    """The answers of the last ANSWER_MEMORY ticks are kept for a resumed world's replay
    (forgotten lazily, a few dozen at a time): one older than that gets no answer, whether
    or not it is still in memory."""
    from swarm.runtime.agent import ANSWER_MEMORY

    agent, out = _agent("lockstep")
    views = [_view(tick, 0.0)[0] for tick in range(3 * ANSWER_MEMORY + 5)]
    for view in views:
        assert agent.answer([view], out.append)
    sent = list(out)
    last = len(views) - 1
    for back in (0, 1, ANSWER_MEMORY - 1, ANSWER_MEMORY):
        assert agent.answer([views[last - back]], out.append) and out[-1] == sent[last - back], back
    for back in (ANSWER_MEMORY + 1, ANSWER_MEMORY + 2, 2 * ANSWER_MEMORY, last):
        assert not agent.answer([views[last - back]], out.append), back
    assert len(out) == len(sent) + 4


def test_a_replayed_view_gets_the_same_answer_and_an_older_one_none():
    agent, out = _agent("lockstep")
    first, _ = _view(5, 0.0)
    second, _ = _view(6, 0.0)
    assert agent.answer([first], out.append) and agent.answer([second], out.append)
    answer_to_5 = out[0]
    assert agent.answer([first], out.append)  # a resumed world shows tick 5 again
    assert out[-1] == answer_to_5
    changed, _ = _view(5, 0.0)
    tampered = msgpack.unpackb(changed, raw=False)
    tampered["state"][0] += 1e-9
    assert not agent.answer([msgpack.packb(tampered)], out.append)  # not the view it answered


class _Bytes:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Sample:
    def __init__(self, payload: bytes, attachment: bytes | None = None) -> None:
        self.payload = _Bytes(payload)
        self.attachment = None if attachment is None else _Bytes(attachment)


class _Channel:
    def __init__(self, samples) -> None:
        self.samples = list(samples)

    def try_recv(self):
        return self.samples.pop(0) if self.samples else None


def test_the_loop_takes_what_waits_drops_the_wakers_samples_and_counts_the_oversize():
    from swarm.net.messages import MAX_VIEW_BYTES
    from swarm.runtime.agent import _take

    mark = b"m" * 16
    waiting = [_Sample(b"", mark), _Sample(b"x" * (MAX_VIEW_BYTES + 1)), _Sample(b"b"),
               _Sample(b"c", b"not the mark")]
    channel = _Channel(waiting)
    assert _take(_Sample(b"a"), channel, mark) == ([b"a", b"b", b"c"], 1)
    assert channel.samples == []


def test_the_loop_keeps_at_most_the_queue_bytes_and_leaves_a_flood_for_the_next_pass():
    from swarm.net.messages import MAX_VIEW_BYTES
    from swarm.runtime.agent import VIEW_QUEUE, VIEW_QUEUE_BYTES, _take

    big = b"y" * MAX_VIEW_BYTES
    fit = VIEW_QUEUE_BYTES // MAX_VIEW_BYTES
    payloads, oversize = _take(_Sample(big), _Channel([_Sample(big) for _ in range(fit + 2)]), b"m")
    assert len(payloads) == fit and oversize == 0  # the oldest pushed out
    channel = _Channel([_Sample(b"z") for _ in range(VIEW_QUEUE + 10)])
    payloads, _ = _take(_Sample(b"first"), channel, b"m")
    assert len(payloads) == VIEW_QUEUE and payloads[-1] == b"z" and len(channel.samples) == 10


def test_the_waker_wakes_the_loop_only_when_it_has_not_woken_for_a_period():
    """While views come every tick the loop runs its checks anyway: the waker leaves its
    sample out (a pass of the loop and a put saved every WAKE_PERIOD)."""
    from swarm.runtime.agent import WAKE_PERIOD, _Waker

    now, woke = [100.0], [100.0]
    waker = _Waker(None, lambda: woke[0], lambda: now[0])
    for passed, due in ((0.0, False), (0.05, False), (WAKE_PERIOD - 1e-6, False), (WAKE_PERIOD, True), (5.0, True)):
        now[0] = woke[0] + passed
        assert waker.due() is due, passed


def test_old_ticks_are_forgotten_from_the_front():
    from swarm.runtime.agent import _forget_before

    by_tick = {t: t for t in (3, 5, 6, 9)}
    _forget_before(by_tick, 6)
    assert list(by_tick) == [6, 9]
    _forget_before(by_tick, 100)
    assert by_tick == {}


def test_the_roll_forward_applies_the_sent_actions_at_the_ticks_they_are_meant_for(monkeypatch):
    """Views 5 (lead 2) and 6 (lead 1) are both answered for tick 7; the world applies the
    newer, and holds it at tick 8 (tests/test_world_actions.py). The view of tick 7,
    answered 2 ticks ahead, rolls the agent forward over ticks 7 and 8 under that action
    twice, not under the answers to views 5 and 6 in turn."""
    from rlorca.dynamics import bicycle

    agent, out = _agent("realtime")
    for tick, age, lead in ((5, 0.07, 2), (6, 0.01, 1)):
        assert agent.answer([_view(tick, age)[0]], out.append)
        assert _sent(out)["lead"] == lead
    newer = _sent(out)["action"]
    assert newer != msgpack.unpackb(out[0], raw=False)["action"]
    seen = []
    predict = agent._predict  # the decision rolls the agent forward over the pending actions it plans

    def spy(view):
        params, lead, pending = predict(view)
        seen.append([list(np.asarray(action)) for action in pending])
        return params, lead, pending

    monkeypatch.setattr(agent, "_predict", spy)
    assert agent.answer([_view(7, age=0.07)[0]], out.append)
    assert seen == [[pytest.approx(newer, abs=0)] * 2]


def test_an_echo_agent_answers_each_new_view_with_a_brake_and_decides_nothing():
    """The benchmark's floor (swarm agent --echo): the view is decoded and checked as ever, the
    answer is the brake of the view's own state (0.8 m/s: -0.8 / 0.05 s = -16, clipped to the
    bicycle's deceleration), meant for the view's tick; an old view is not answered twice and
    a malformed one is still counted."""
    config = _agent("realtime")[0].config
    agent, out = Agent(None, config, 2, wall_clock=lambda: NOW, echo=True), []
    payload, v = _view(5, age=0.1)
    assert agent.answer([payload], out.append)
    sent = _sent(out)
    assert sent["action"] == pytest.approx([0.0, -config.bike.max_accel], abs=0)
    assert (sent["tick"], sent["lead"], sent["status"], sent["compute_us"]) == (5, 0, int(Status.BRAKED), 0.0)
    assert agent.recovery is None  # no decision's state was made
    assert not agent.answer([payload], out.append) and len(out) == 1
    assert not agent.answer([b"\x93garbage"], out.append) and agent.invalid.count == 1


@pytest.mark.parametrize("name", ["bicycle", "unicycle", "double-integrator"])
def test_the_agents_brake_in_floats_is_its_robot_models_brake(name):
    """The stale view's and the echo agent's brake, worked out in Python floats from the
    view's speed, is the robot model's own ``brake`` to the last bit, at every speed (both
    signs, within and beyond what one step's deceleration stops) and period."""
    from types import SimpleNamespace

    from rlorca.dynamics import MODELS, make_model
    from rlorca.dynamics.fleet import Fleet

    assert set(MODELS) == {"bicycle", "unicycle", "double-integrator"}  # a new model: add it above
    rng = np.random.default_rng(7)
    for dt in (0.05, 0.1, 0.02):
        model = make_model(name, max_accel=float(rng.uniform(0.5, 4.0)))
        config = RunConfig("r", 2, "rl-orca", dt, "realtime", BicycleParams(), DecisionParams(), RecoveryParams(),
                           None, fleet=Fleet([model, model]))
        agent = Agent(None, config, 1)
        states = rng.normal(size=(200, 4)) * [5.0, 5.0, 3.0, 0.3]
        states[:10, 3] = [0.0, -0.0, 1e-12, -1e-12, 5.0, -5.0, 0.1, -0.1, 1e-300, 2.0]
        for state in states:
            assert agent._brake(SimpleNamespace(state=state)) == tuple(model.brake(state, dt).tolist())


def test_the_agents_nearest_neighbours_in_floats_are_nearest_within():
    """The detour's K nearest in range, picked in Python floats, are
    rlorca.neighbours.nearest_within's, in its order: random crowds, with ties of distance
    (mirror images, repeated points) and points on the range itself."""
    from rlorca.neighbours import nearest_within
    from swarm.runtime.agent import _nearest_within

    rng = np.random.default_rng(11)
    for case in range(500):
        m = int(rng.integers(0, 40))
        position = rng.normal(size=2) * 3.0
        others = position + rng.normal(size=(m, 2)) * rng.uniform(0.5, 6.0)
        if m > 4:
            others[1] = 2 * position - others[0]  # the same distance, mirrored
            others[3] = others[2]  # the same point twice
            others[4] = position + [3.0, 4.0]  # on a range of 5 exactly
        rows = np.concatenate([others, rng.normal(size=(m, 2))], axis=1).tolist()
        k, sensing = int(rng.integers(1, 12)), float(rng.choice([5.0, rng.uniform(0.5, 8.0)]))
        assert _nearest_within(position.tolist(), rows, k, sensing) == nearest_within(position, others, k, sensing).tolist()


def _reference_detour(view, target, radius, radii, p, walls):
    """The agent's detour by its definition: rlorca.detour.detour_goal_reference on its K
    nearest neighbours in range (rlorca.neighbours.nearest_within) in id order, round
    ``walls (M,)`` among them."""
    from rlorca.detour import detour_goal_reference
    from rlorca.neighbours import nearest_within

    seen = np.sort(nearest_within(view.state[:2], view.nbr[:, :2], p.max_neighbours, p.sensing_range))
    return detour_goal_reference(view.state[:2], view.velocity, target, radius, view.nbr[seen, :2], view.nbr[seen, 2:],
                                 radii[view.nbr_ids[seen]], p.standing_speed, p.safety_margin, walls[seen])


@pytest.mark.parametrize("form", ["parked", "knot", "priority"])
def test_the_agents_detour_is_detour_goal_on_its_k_nearest(form):
    """What the agent shows its policy (the compiled rlorca.detour.OneDetour, its quick look
    at the view first) is, bit for bit, rlorca.detour.detour_goal_reference on its K nearest
    neighbours in range in id order, round the walls of each form (the parked ones; with its
    knot's members too; the "priority" form's wall_mask): random views with walls strewn
    round the straight way, many of them in it, some at the edge of their keep-out distance or
    of the way's clearance, under random sensing ranges, K, safety margins and radii (a mixed
    fleet's, or one for all)."""
    from rlorca.detour import priorities, wall_mask
    from rlorca.dynamics.fleet import Fleet
    from swarm.net.messages import unpack_view

    rng = np.random.default_rng({"parked": 5, "knot": 6, "priority": 7}[form])
    detours = edges = 0
    for case in range(300):
        p = DecisionParams(max_neighbours=int(rng.integers(1, 16)), sensing_range=float(rng.uniform(1.0, 8.0)),
                           safety_margin=float(rng.uniform(0.0, 0.1)))
        fleet = None
        if case % 3 == 0:  # a fleet of radii of its own
            fleet = Fleet([BicycleParams(radius=float(r)) for r in rng.uniform(0.15, 0.4, 40)])
        config = RunConfig("r", 40, "rl-orca", 0.05, "lockstep", BicycleParams(radius=float(rng.uniform(0.15, 0.4))),
                           p, RecoveryParams(detour_round="priority" if form == "priority" else "parked"), None,
                           seed=int(rng.integers(0, 2**62)), fleet=fleet)
        agent = Agent(None, config, 0)
        radius = float(agent.robot.radius)
        m = int(rng.integers(1, 39))
        target = np.array([rng.uniform(2.0, 7.0), rng.normal()])
        nbr = np.zeros((m, 4))
        nbr[:, 0], nbr[:, 1] = rng.uniform(-2.0, 8.0, m), rng.normal(size=m) * rng.uniform(0.3, 3.0)
        nbr[:, 2:] = np.where(rng.random((m, 1)) < 0.5, 0.0, rng.normal(0, 0.3, (m, 2)))
        ids = np.sort(rng.choice(np.arange(1, 40), m, replace=False)).astype("<i4")
        keep_out = radius + agent.radii[ids].mean() + 2 * p.safety_margin
        edge = rng.integers(0, m)  # one at the edge of its keep-out distance from the way, or from here
        nbr[edge, :2] = [target[0] / 2, target[1] / 2 + keep_out * rng.choice([1.0, 1 + 1e-7, 1 - 1e-7])] \
            if case % 2 else [keep_out * rng.choice([1.0, 1 + 1e-7]), 0.0]
        parked = rng.uniform(size=m) < rng.uniform(0.0, 0.6)
        view = unpack_view(pack_view(case, 0, np.array([0.0, 0.0, 0.0, 0.5]), np.array([0.5, 0.0]), target, False,
                                     ids.tobytes(), nbr.tobytes(), parked.astype(np.uint8).tobytes(), 0.0, 2), 0, 40)
        knot = None
        walls = view.nbr_arrived.astype(bool)
        if form == "knot":
            knot = frozenset(rng.choice(np.arange(1, 40), int(rng.integers(0, 6)), replace=False).tolist())
            walls = walls | np.isin(view.nbr_ids, list(knot))
        elif form == "priority":
            walls = wall_mask(view.nbr[:, 2:], view.nbr_arrived, p.standing_speed,
                              priorities(config.seed, [0])[0], priorities(config.seed, view.nbr_ids))
        expected = _reference_detour(view, target, radius, agent.radii, p, walls)
        nbr_radii = None if fleet is None else agent.radii[view.nbr_ids]
        got = agent._detour(view, target, nbr_radii, knot)
        assert np.array_equal(got, expected) and got.shape == (2,), (case, got, expected)
        detours += not np.array_equal(expected, target)
        edges += bool(walls[edge])
    assert detours > 30 and edges > 30, (detours, edges)


def test_in_realtime_the_neighbours_discs_grow_by_the_stale_margin():
    """An answer 4 ticks ahead of its view decides on data 0.2 s old: the agent rolled
    forward over the 4 actions meant for those ticks, each neighbour moved on and its disc
    taken larger by what it could take from the gap by stopping in that time (stale_margins),
    on top of the deviation margin: the action sent is, to the bit, the decision on the view
    so prepared by the references."""
    from rlorca.decision import stale_margins
    from rlorca.dynamics import roll_forward
    from swarm.net.messages import unpack_view

    agent, out = _agent("realtime")
    payload, v = _view(5, age=0.1)
    seen = {}
    predict = agent._predict

    def spy(view):
        seen["params"], seen["lead"], seen["pending"] = planned = predict(view)
        return planned

    agent._predict = spy
    assert agent.answer([payload], out.append)
    sent = _sent(out)
    lead = sent["lead"]
    assert lead == 4 == seen["lead"]
    view = unpack_view(payload, 2, 8)
    age = lead * 0.05
    assert list(seen["pending"]) == [(0.0, 0.0)] * lead  # nothing sent before
    own, own_velocity = roll_forward(agent.robot, view.state.tolist(), view.velocity.tolist(), seen["pending"], 0.05)
    nbr_pos, nbr_vel = view.nbr[:, :2] + view.nbr[:, 2:] * age, view.nbr[:, 2:]
    margins = stale_margins(own[:2], own_velocity, nbr_pos, nbr_vel, age)
    assert margins.max() > 0.0  # everyone moving at 0.8 m/s: some ahead, driving away
    assert seen["params"].safety_margin > agent.config.decision.safety_margin  # the deviation margin
    goal = agent.recovery.policy_goal(view.goal)
    want = decide(np.array(own), np.array(own_velocity), goal, nbr_pos, nbr_vel, view.arrived, False,
                  policy=agent._policy, bike=agent.robot, params=seen["params"], dt=0.05,
                  nbr_radii=agent.radii[np.arange(8) != 2] + margins, nudge=nudge(agent.config.seed, 2, 5 + lead))
    assert sent["action"] == want.action.tolist() and sent["combined"] == want.combined.tolist()
    assert sent["status"] == int(want.status)


@pytest.mark.parametrize("method", ["rl-orca", "rl", "orca"])
@pytest.mark.parametrize("model", ["bicycle", "unicycle", "double-integrator", "mix"])
def test_the_compiled_answer_sends_what_decide_would(method, model):
    """An agent answers through rlorca.decision.one_agent (the kernel's numbers, no Decision
    made); an agent made to use decide() instead sends the same actions, byte for byte but
    the decision's own time: fresh and stale views (leads 0 to 10), parked neighbours, a
    mixed fleet's radii, the static map, the summary record."""
    from rlorca.dynamics import make_model
    from rlorca.dynamics.fleet import Fleet
    from rlorca.obstacles import ObstacleMap
    from rlorca.scenarios import make_scenario as scenario

    rng = np.random.default_rng(["rl-orca", "rl", "orca"].index(method))
    n = 12
    kinds = ["bicycle", "unicycle", "double-integrator"] if model == "mix" else [model]
    fleet = Fleet([make_model(kinds[i % len(kinds)], radius=float(rng.uniform(0.2, 0.3))) for i in range(n)])
    obstacles = ObstacleMap.of([[[3.0, -1.0], [4.0, -1.0], [4.0, 1.0], [3.0, 1.0]]])
    config = RunConfig("r", n, method, 0.05, "realtime", BicycleParams(), DecisionParams(), RecoveryParams(),
                       None if method == "orca" else load_policy(), obstacles=obstacles, fleet=fleet,
                       diagnostics="summary")
    ticks = itertools.count()
    agents = [Agent(None, config, 3, wall_clock=lambda: NOW, timer=lambda: next(ticks) * 1e-4) for _ in range(2)]
    agents[1]._one_agent = lambda *args: None  # decide() itself
    sc = scenario("random", agents=n, seed=4)
    states = sc.starts.copy()
    hood = Neighbourhoods(5.0, 10)
    sent = [[], []]
    for tick in range(40):
        states[:, :2] += rng.normal(size=(n, 2)) * 0.05
        states[:, 2] += rng.normal(size=n) * 0.1
        states[:, 3] = rng.uniform(0.0, 1.0, n) * (rng.uniform(size=n) > 0.2)  # some stand
        vel = bicycle.heading_velocity(states)
        pos = states[:, :2]
        parked = rng.uniform(size=n) < 0.3
        block = hood.views(pos, np.concatenate([pos, vel], 1), arrived=parked)[3]
        age = float(rng.choice([0.0, 0.01, 0.04, 0.08, 0.15, 0.3]))
        payload = pack_view(tick, 3, states[3], vel[3], sc.goals[3], bool(parked[3] and tick > 30), *block, NOW - age,
                            10)
        for agent, out in zip(agents, sent):
            assert agent.answer([payload], out.append)
    assert agents[0]._fast and all((one is None) == (method == "orca") for one in agents[0]._fast.values())
    leads, bound = set(), 0
    for fast, slow in zip(*sent):
        a, b = msgpack.unpackb(fast, raw=False), msgpack.unpackb(slow, raw=False)
        assert a.pop("compute_us") >= 0 and b.pop("compute_us") >= 0
        assert a == b
        leads.add(a["lead"])
        bound += (a.get("binding") or 0) > 0
    assert len(leads) > 3 and max(leads) > 2, leads
    assert bound > 0 or method != "rl-orca"  # the kernel's count of the binding lines, swarm.diagnostics' own

"""An agent process: one vehicle's decision maker, alone in its OS process.

It asks the world for the run's configuration (``swarm/<run>/config``: method, parameters,
the policy's bytes), declares its liveliness token, listens to its own view key alone and
answers every view with an action: :func:`rlorca.decision.decide` on what the view holds,
with its own :class:`rlorca.recovery.OneRecovery` (the one stateful part of a decision). It
knows nothing of the agents the world did not tell it about.

What arrives on the view key waits in Zenoh's own ring channel (at most :data:`VIEW_QUEUE`
samples, the oldest pushed out), so no Python runs on Zenoh's threads for a view: the main
loop blocks on the channel (a waker thread puts a marked, session-local sample there every
:data:`WAKE_PERIOD` the loop has not woken in, so that its periodic checks run when no view
comes), takes what
waits (at most :data:`VIEW_QUEUE_BYTES` of it, the oldest pushed out; anything larger than
a view may be is counted, not kept) and decodes, validates, decides and replies there, for
the newest valid view of the batch, so a burst of garbage on the key does not hide the
world's view. A view that fails
validation is counted (and reported to the world in the next action's ``rejected``),
logged once per period and dropped. The agent stops when the world publishes the run's
summary, when asked to (SIGINT/SIGTERM), when its launcher is gone, or when no world has
been seen for ``world_timeout`` seconds.

This module imports neither torch nor rich: an agent process stays small and starts fast.
"""

from __future__ import annotations

import bisect
import collections
import functools
import hashlib
import io
import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, TextIO

import numpy as np

from rlorca.safety import Status
from swarm.diagnostics import BINDING_TOL, binding_count, pack_why, why_of
from swarm.errors import RunError
from swarm.net import keys
from swarm.net.faults import FaultyLink, LinkFaults
from swarm.net.messages import (
    MAX_VIEW_BYTES,
    InvalidLog,
    InvalidMessage,
    View,
    pack_action,
    unpack_map,
    unpack_view,
)

VIEW_QUEUE = 1024  # samples of the view key waiting for the main loop, at most
VIEW_QUEUE_BYTES = 8 << 20  # [bytes] and in all at most
ANSWER_MEMORY = 64  # [ticks] answers kept to resend to a resumed world (its log may lag 20)
LEAD_WINDOW = 20  # [views] the recent one-way ages and decision times the lead is planned on
LEAD_SLACK = 0.002  # [s] added to the planned round trip: the world's own lag in taking it in
MAX_LEAD = 10  # [ticks] the farthest an agent predicts: a view whose answer would land later
# than this (STALE_LIMIT = MAX_LEAD x dt = 0.5 s after it was taken) is too old: brake.


@dataclass(frozen=True)
class RunConfig:
    """What an agent needs to know of the run, from the world's config message."""

    run_id: str
    agents: int
    method: str
    dt: float
    clock: str
    bike: Any  #: rlorca.dynamics.bicycle.BicycleParams, the bicycles' parameters
    decision: Any  #: rlorca.decision.DecisionParams
    recovery: Any  #: rlorca.recovery.RecoveryParams
    policy: Any  #: rlorca.policy.Policy, or a dict of them by model name, or None (orca)
    obstacles: Any = None  #: rlorca.obstacles.ObstacleMap, the static map (empty for none)
    seed: int = 0  #: the run's seed: with the agent's id and the tick, it sets the agent's nudge (rlorca.nudge)
    fleet: Any = None  #: rlorca.dynamics.fleet.Fleet: every agent's model and radius (None: all ``bike``)
    diagnostics: str = "off"  #: how much of each decision to report on the why key (swarm.diagnostics)

    def robot(self, i: int) -> Any:
        """Agent ``i``'s robot model, with its radius."""
        return self.bike if self.fleet is None else self.fleet.models[i]

    def radii(self):
        """``(N,)`` [m] every agent's radius."""
        import numpy as np

        return np.full(self.agents, float(self.bike.radius)) if self.fleet is None else self.fleet.radii


def parse_config(payload: bytes) -> RunConfig:
    """Decode and check the config message; :class:`InvalidMessage` says what is wrong."""
    from rlorca._config import from_mapping
    from rlorca.dynamics import MODELS
    from rlorca.dynamics.bicycle import BicycleParams
    from rlorca.dynamics.fleet import Fleet
    from rlorca.decision import DecisionParams, Method
    from rlorca.obstacles import ObstacleMap, Polygon
    from rlorca.policy import Policy
    from rlorca.recovery import RecoveryParams

    from swarm.diagnostics import check_level

    m = unpack_map(payload)
    try:
        run_id = keys.check_run_id(m["run_id"])
        if not isinstance(m["agents"], int) or isinstance(m["agents"], bool):
            raise ValueError(f"agents {m['agents']!r} is not an integer")
        agents, method, dt, clock = int(m["agents"]), Method.parse(m["method"]).value, float(m["dt"]), str(m["clock"])
        if not (agents >= 1 and dt > 0):
            raise ValueError(f"agents {agents}, dt {dt}")
        bike = from_mapping(BicycleParams, m["bike"])
        fleet = None
        if m.get("robots") is not None:  # one [model, radius] per agent, each model's parameters in "models"
            kinds = {name: from_mapping(MODELS[name], values) for name, values in dict(m["models"]).items()}
            robots = list(m["robots"])
            if len(robots) != agents:
                raise ValueError(f"{len(robots)} robots for {agents} agents")
            from dataclasses import replace

            fleet = Fleet([replace(kinds[str(name)], radius=float(radius)) for name, radius in robots])
        decision = from_mapping(DecisionParams, m["decision"])
        recovery = from_mapping(RecoveryParams, m["recovery"])
        def load(data, sha256):
            if hashlib.sha256(bytes(data)).hexdigest() != sha256:
                raise ValueError("the policy's bytes do not match its sha256")
            return Policy.load(io.BytesIO(bytes(data)))

        policy = None if m["policy"] is None else load(m["policy"], m["policy_sha256"])
        by_model = dict(m.get("model_policies") or {})  # a world older than it sends none
        if policy is not None and by_model:  # each model's agents decide with their own
            unknown = sorted(set(by_model) - set(MODELS))
            if unknown:
                raise ValueError(f"model_policies: unknown robot model {unknown[0]!r}")
            policy = {name: load(by_model[name]["policy"], by_model[name]["policy_sha256"]) if name in by_model
                      else policy for name in MODELS}
        obstacles = ObstacleMap(tuple(Polygon(vertices) for vertices in m.get("obstacles", [])))
        if not isinstance(m["seed"], int) or isinstance(m["seed"], bool):
            raise ValueError(f"seed {m['seed']!r} is not an integer")
        seed = int(m["seed"])
        diagnostics = check_level(m.get("diagnostics", "off"))  # a world older than it asks for none
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidMessage(f"bad run configuration: {exc}") from None
    return RunConfig(run_id, agents, method, dt, clock, bike, decision, recovery, policy, obstacles, seed=seed,
                     fleet=fleet, diagnostics=diagnostics)


class Stopped(Exception):
    """Asked to stop (SIGINT/SIGTERM) while still looking for the run."""


def _check_stop(stop: Any) -> None:
    if stop is not None and stop.requested:
        raise Stopped


def find_run(session: Any, timeout: float, clock: Callable[[], float] = time.monotonic,
             stop: Any = None) -> str:
    """The id of the one run whose world is alive; :class:`RunError` when there is none
    or more than one (then ``--run`` must say which); :class:`Stopped` if ``stop`` is
    requested meanwhile."""
    deadline = clock() + timeout
    while True:
        _check_stop(stop)
        runs = sorted({keys.run_of(str(reply.ok.key_expr)) for reply in
                       session.liveliness().get(keys.ALL_ALIVE_WORLDS, timeout=1.0) if reply.ok} - {None})
        if len(runs) == 1:
            return runs[0]
        if len(runs) > 1:
            raise RunError(f"{len(runs)} runs are live ({', '.join(runs)}); pick one with --run ID")
        if clock() >= deadline:
            raise RunError(f"no live run found within {timeout:g} s; start `swarm world` first "
                           "or pass --run ID and a longer --wait")
        time.sleep(0.2)


def fetch_config(session: Any, run_id: str, timeout: float,
                 clock: Callable[[], float] = time.monotonic, stop: Any = None) -> RunConfig:
    """Ask the world of ``run_id`` for the configuration, retrying until ``timeout`` [s]
    (:class:`Stopped` if ``stop`` is requested meanwhile). Only a reply from the world's own
    session counts (:mod:`swarm.net.world_session`); :class:`RunError` when several sessions
    answer as the world."""
    from swarm.net import world_session

    deadline = clock() + timeout
    problem = "no world answered"
    while True:
        _check_stop(stop)
        found = world_session.replies(session, run_id)
        try:
            world = world_session.the_world(found, run_id)
        except world_session.Impostor as exc:
            raise RunError(str(exc)) from None
        if world is not None:
            try:
                config = parse_config(world[1])
                if config.run_id != run_id:
                    raise InvalidMessage(f"it is the configuration of run {config.run_id!r}")
                return config
            except InvalidMessage as exc:
                raise RunError(f"the world of run {run_id} sent a configuration this agent "
                               f"cannot use: {exc}") from None
        if found:
            problem = (f"{len(found)} repl{'y' if len(found) == 1 else 'ies'} came, none from a "
                       "world's own session (a configuration naming its sender in world_session)")
        if clock() >= deadline:
            raise RunError(f"run {run_id}: {problem} on {keys.config(run_id)} within {timeout:g} s; "
                           "is `swarm world` running and connected to the same router?")
        time.sleep(0.1)


class Agent:
    """Agent ``agent_id`` of the run ``config`` on an open ``session``; :meth:`run`."""

    def __init__(self, session: Any, config: RunConfig, agent_id: int, *, stop: Any = None,
                 clock: Callable[[], float] = time.monotonic, world_timeout: float = 60.0,
                 parent_gone: Callable[[], bool] = lambda: False, log_stream: TextIO | None = None,
                 faults: LinkFaults = LinkFaults(), seed: int = 0, predict: bool = True,
                 wall_clock: Callable[[], float] = time.time,
                 timer: Callable[[], float] = time.perf_counter, echo: bool = False) -> None:
        if not 0 <= agent_id < config.agents:
            raise RunError(f"agent id {agent_id} is not in this run of {config.agents} agents "
                           f"(ids 0 to {config.agents - 1})")
        self.session = session
        self.config = config
        self.id = agent_id
        self.robot = config.robot(agent_id)  #: its own robot model: its step, its linearisation
        self._min_turn_radius = float(self.robot.min_turn_radius)  # [m] recovery's, every view
        self._action_scale = tuple(float(x) for x in self.robot.action_scale)  # the summary's, every view
        self._max_accel = float(self.robot.max_accel)  # [m/s^2] the brake's
        self._summary_key = keys.world(config.run_id, "summary")
        self.radii = config.radii()  #: (N,) [m] everyone's radius, looked up by the view's ids
        self._radius = float(self.robot.radius)  # [m] the detour's
        #: [m/s^2] the hardest any robot of the run accelerates: how far a neighbour may deviate
        self.nbr_max_accel = max(float(m.max_accel) for m in (config.fleet.models if config.fleet else [config.bike]))
        self.stop = stop
        self.clock = clock
        self.world_timeout = world_timeout
        self.parent_gone = parent_gone
        self.log_stream = log_stream if log_stream is not None else sys.stderr
        self.invalid = InvalidLog(f"swarm agent {agent_id}", self.log_stream, clock=clock)
        self.link = FaultyLink(faults, [int(seed), 1, int(agent_id)], clock=clock)  # actions out
        self._summaries: collections.deque = collections.deque(maxlen=256)  # checked in the main loop
        from swarm.net.world_session import EndWatch

        self._end = EndWatch(session, config.run_id, clock)  # a summary, till the world has gone
        self._world_alive = True
        self._world_seen = self._woke = clock()  # [s] the world last seen alive; the loop's last pass
        self.last_tick = -1
        self.answered = 0
        self.recovery = None
        self._why_put: Callable[[bytes], None] | None = None  # the why publisher, with diagnostics
        self.predict = predict
        #: answer every view at once with a brake, without deciding: the floor of an agent
        #: process's cost (session, wake-up, decoding and checking the view, the reply)
        self.echo = echo
        self._wall_clock = wall_clock
        self._timer = timer  # [s] measures the decision's own time (compute_us), which plans the lead
        self._sent: dict[int, tuple[float, float]] = {}  # tick it is meant for -> the action sent
        self._ages = _Window(LEAD_WINDOW)  # [s] one way
        self._computes = _Window(LEAD_WINDOW)  # [s]
        self.stale_views = 0  # views too old to decide on: answered by braking
        self._lead_params: dict[int, Any] = {}  # lead -> the decision's parameters for it
        self._answers: dict[int, tuple[View, bytes]] = {}  # view tick -> (the view, the payload sent)
        from rlorca.decision import decide, one_agent, stale_margins
        from rlorca.nudge import nudger
        from rlorca.recovery import OneRecovery
        from rlorca.routes import RouteFollower

        self._decide, self._Recovery, self._stale_margins = decide, OneRecovery, stale_margins
        self._nudge = nudger(config.seed, agent_id)  # rlorca.nudge.nudge(seed, id, tick), of the tick
        self._one_agent = one_agent
        from rlorca.detour import OneDetour

        p = config.decision  # the detour's own choice of neighbours, from the view as it came
        self._detour_one = OneDetour(self._radius, p.max_neighbours, p.sensing_range, p.safety_margin)
        self._fast: dict[int, Any] = {}  # lead -> rlorca.decision.one_agent of its parameters, None: decide()
        from rlorca.decision import Method, policy_for

        # what decide() would make of the run's method and policy every tick, made once
        self._method, self._policy = Method.parse(config.method), policy_for(config.policy, self.robot)
        # Its route round the static map for its own radius, planned on its first view (docs/obstacles.md).
        self.route = (RouteFollower(config.obstacles, self.robot.radius, turn_radii=self.robot.min_turn_radius)
                      if config.obstacles else None)

    # Zenoh callbacks (rare messages): store, nothing else; the main loop looks every wake.
    def _on_summary(self, sample: Any) -> None:
        self._summaries.append(sample.payload.to_bytes())  # garbage cannot hide the real one

    def _on_world(self, sample: Any) -> None:
        self._world_alive = str(sample.kind).endswith("PUT")

    def run(self) -> str:
        """Answer views until the run ends; returns why it stopped: "ended", "stopped",
        "parent gone" or "world gone"."""
        from zenoh import CongestionControl, Locality
        from zenoh.handlers import RingChannel

        s, run = self.session, self.config.run_id
        # In lockstep the world waits for every answer, so an answer dropped on a congested
        # link (a flood on the same router) costs a whole lockstep deadline: block instead.
        # In realtime a late answer is worth less than the next one: drop.
        congestion = CongestionControl.BLOCK if self.config.clock == "lockstep" else CongestionControl.DROP
        publisher = s.declare_publisher(keys.action(run, self.id), congestion_control=congestion)
        # The decision's diagnostics never hold the run up: dropped when the link is congested.
        why = None
        if self.config.diagnostics == "full":  # a summary record travels in the action
            why = s.declare_publisher(keys.why(run, self.id), congestion_control=CongestionControl.DROP)
            self._why_put = why.put
        # The views wait in Zenoh's own ring (the oldest pushed out), read by the main loop:
        # no Python runs on Zenoh's threads for a view. The loop blocks on it; a waker
        # thread puts a marked, session-local sample on the same key every WAKE_PERIOD so
        # that the periodic checks run even when no view comes.
        views = s.declare_subscriber(keys.view(run, self.id), RingChannel(VIEW_QUEUE))
        waker = _Waker(s.declare_publisher(keys.view(run, self.id), allowed_destination=Locality.SESSION_LOCAL),
                       lambda: self._woke, self.clock)
        declared = [
            s.declare_subscriber(keys.world(run, "summary"), self._on_summary),
            s.liveliness().declare_subscriber(keys.alive_world(run), self._on_world, history=True),
        ]
        token = s.liveliness().declare_token(keys.alive_agent(run, self.id))
        try:
            waker.start()
            return self._loop(publisher, views, waker.mark)
        finally:
            waker.stop()
            self.link.close()
            token.undeclare()
            for entity in declared + [views, waker.publisher, publisher] + ([why] if why is not None else []):
                entity.undeclare()

    def _loop(self, publisher: Any, views: Any, mark: bytes) -> str:
        put = publisher.put
        link = self.link
        if link.faults.active:  # through the fault injection (delayed, dropped, counted)
            put = functools.partial(link.send, publisher.put)
        checked = -math.inf
        while True:
            payloads, oversize = _take(views.recv(), views, mark)
            now = self._woke = self.clock()
            if now - checked >= CHECK_PERIOD:  # not every view: they cost a tick's worth each time
                checked = now
                why = self._stop_why(now)
                if why is not None:
                    return why
            for _ in range(oversize):
                self.invalid.reject(keys.view(self.config.run_id, self.id), "larger than a view may be")
            if payloads:
                self.answer(payloads, put)

    def _stop_why(self, now: float) -> str | None:
        """Why the loop stops now ("ended", "stopped", "parent gone", "world gone"), or None."""
        if self._run_ended():
            return "ended"
        if self.stop is not None and self.stop.requested:
            return "stopped"
        if self.parent_gone():
            return "parent gone"
        if self._world_alive:
            self._world_seen = now
        elif now - self._world_seen > self.world_timeout:
            return "world gone"
        return None

    def _run_ended(self) -> bool:
        """Whether the run has ended: a summary of this run came and the world has gone
        since (swarm.net.world_session.EndWatch). Anything else on the summary key, and a
        summary the world outlives, is counted as invalid and dropped."""
        key = self._summary_key
        while self._summaries:
            try:
                summary = unpack_map(self._summaries.popleft())
                if summary.get("run_id") != self.config.run_id:
                    raise InvalidMessage(f"a summary of run {summary.get('run_id')!r}")
                if not self._end.summary_came(summary):
                    raise InvalidMessage("another summary while one waits for the world to go")
            except InvalidMessage as exc:
                self.invalid.reject(key, str(exc))
        outcome = self._end.check()
        if outcome == "forged":
            self.invalid.reject(key, "a summary the world outlived: not the world's")
        return outcome == "ended"

    def answer(self, payloads: list[bytes], put: Callable[[bytes], None]) -> bool:
        """Decide on the newest valid view among ``payloads`` and ``put`` the action;
        False when none was valid and new."""
        cfg = self.config
        view: View | None = None
        for payload in payloads:
            try:
                candidate = unpack_view(payload, self.id, cfg.agents)
            except InvalidMessage as exc:
                self.invalid.reject(keys.view(cfg.run_id, self.id), str(exc))
                continue
            if view is None or candidate.tick > view.tick:
                view = candidate
        if view is None:
            return False
        if self.echo:
            return self._echo(view, put)
        if view.tick <= self.last_tick:
            # A view answered before: a resumed world replays the ticks its dead
            # predecessor published but did not log. The same view gets the same answer
            # (the decision's state, the back-off watch, has moved on since).
            # (the answers of ticks before last_tick - ANSWER_MEMORY are forgotten, some lazily)
            cached = self._answers.get(view.tick) if view.tick >= self.last_tick - ANSWER_MEMORY else None
            if cached is not None and _same_content(cached[0], view):
                put(cached[1])
                return True
            return False
        started = self._timer()
        now = view.tick * cfg.dt  # [s] simulated
        if self.recovery is None:
            self.recovery = self._Recovery(*view.state.tolist()[:2], cfg.recovery, time=now, agent_id=self.id)
        target = view.goal if self.route is None else self.route.targets(view.state[None, :2], view.goal[None])[0]
        x, y, heading = view.state.tolist()[:3]
        backing = self.recovery.update_one(now, x, y, view.arrived, target, heading, self._min_turn_radius,
                                           lambda: self._seen(view))
        params, lead, pending = self._predict(view)
        if lead > MAX_LEAD:
            # Its own state is older than STALE_LIMIT: no prediction that far is worth
            # trusting. Brake (straight wheels, the deceleration that stops soonest).
            action = self._brake(view)
            payload = pack_action(self.id, view.tick, action, action, _BRAKED, False,
                                  0.0, self.invalid.count, self.link.dropped, 0)
            self.stale_views += 1
            self.last_tick = view.tick
            put(payload)
            return True
        # an orbit's escape waypoint, or the route's target (policy_goal's own answer when not escaping)
        goal = self.recovery.policy_goal(target) if self.recovery.escaping else target
        nbr_radii = None if cfg.fleet is None else self.radii[view.nbr_ids]
        if cfg.recovery.detour and not (view.arrived or backing):
            # round the neighbours parked in the way (rlorca.detour), or, knotted (rlorca.recovery,
            # "Knots"; in open space and for rl-orca only, which alone backs off), round its knot too
            knotted = self.recovery.knotted and not cfg.obstacles and cfg.method == "rl-orca"
            knot = self.recovery.knot_members if knotted else None
            goal = self._detour(view, goal, nbr_radii, knot)
        nudge = self._nudge(view.tick + lead) if params.nudge else 0.0  # the tick it is for
        # Data `lead` ticks old: its own state rolled forward over the actions it has sent for
        # those ticks, the neighbours moved on at their velocity, each one's disc grown by what
        # it could take from the gap by stopping meanwhile (rlorca.decision.stale_margins;
        # none at lead 0: lockstep as ever), all in the compiled decision (decide's pending, age).
        age = lead * cfg.dt  # [s]
        fast = None  # the compiled one-agent decision of these parameters (None: decide()'s)
        if self._why_put is None:
            fast = self._fast.get(lead, False)
            if fast is False:
                fast = self._fast[lead] = self._one_agent(self._policy, self._method, self.robot, params, cfg.dt,
                                                          cfg.obstacles or None)
        summary = binding = None
        if fast is not None:  # decide()'s bits, in the few Python numbers the action carries
            status, used, _, a0, a1, c0, c1, violation, backed = fast.decide(
                view.state, view.velocity, goal, view.nbr, None, nbr_radii, view.arrived, backing, nudge,
                pending or None, age)
            action, combined = (a0, a1), (c0, c1)
            if cfg.diagnostics == "summary" and cfg.method == "rl-orca":
                binding = fast.binding(BINDING_TOL)
        else:  # decide() itself: orca (its robot's tracking), the reference, or the full record
            decision = self._decide(view.state, view.velocity, goal, view.nbr, None,
                                    view.arrived, backing, policy=self._policy, method=self._method,
                                    bike=self.robot, params=params, dt=cfg.dt, obstacles=cfg.obstacles or None,
                                    nudge=nudge, nbr_radii=nbr_radii, pending=pending, age=age)
            action, combined = tuple(decision.action.tolist()), decision.combined.tolist()
            status, violation, backed, used = int(decision.status), decision.violation, decision.backing, \
                len(decision.neighbours)
            if cfg.diagnostics == "summary" and cfg.method == "rl-orca":
                binding = binding_count(decision.rows, decision.rhs, action, self._action_scale)
        compute_us = (self._timer() - started) * 1e6
        if cfg.diagnostics == "summary":  # the record rides on the action (swarm.diagnostics.summary_of's figures)
            summary = (float(violation), used, binding or 0)
        elif self._why_put is not None:  # before the action: the world has it when the action comes
            self._report(view, lead, pending, goal, params, decision, nudge)
        self._computes.append(compute_us * 1e-6)
        self._sent[view.tick + lead] = action
        if len(self._sent) > 2 * MAX_LEAD:
            self._sent = {t: a for t, a in self._sent.items() if t >= view.tick - MAX_LEAD}
        payload = pack_action(self.id, view.tick, action, combined, status,
                              backed, compute_us, self.invalid.count, self.link.dropped, lead, summary)
        self._answers[view.tick] = (view, payload)
        if len(self._answers) > 2 * ANSWER_MEMORY:  # now and then, not every view
            _forget_before(self._answers, view.tick - ANSWER_MEMORY)
        put(payload)
        self.last_tick = view.tick
        self.answered += 1
        return True

    def _report(self, view: View, lead: int, pending: list, goal, params, decision, nudge: float) -> None:
        """Put the decision's full record on the why key (swarm.diagnostics; docs/protocol.md):
        what the decision saw, from the view as ``decide`` rolled it forward (``pending``, ``lead``
        ticks), worked out again by the references (rlorca.dynamics.roll_forward,
        rlorca.decision.stale_margins: the compiled decision's bits, a test)."""
        from rlorca.dynamics import roll_forward

        cfg = self.config
        age = lead * cfg.dt  # [s]
        state, velocity = roll_forward(self.robot, view.state.tolist(), view.velocity.tolist(), pending, cfg.dt)
        state, velocity = np.array(state), np.array(velocity)
        nbr_vel = view.nbr[:, 2:]
        nbr_pos = view.nbr[:, :2] + nbr_vel * age if lead else view.nbr[:, :2]
        margins = self._stale_margins(state[:2], velocity, nbr_pos, nbr_vel, age) if lead else None
        used = decision.neighbours
        record = why_of(cfg.diagnostics, view.tick, lead, state=state, velocity=velocity, goal=goal,
                        arrived=view.arrived, backing=decision.backing, safety_margin=params.safety_margin,
                        neighbour_ids=view.nbr_ids[used], nbr_positions=nbr_pos[used],
                        nbr_velocities=nbr_vel[used], action=decision.action, combined=decision.combined,
                        violation=decision.violation,
                        rows=decision.rows if cfg.method == "rl-orca" else np.zeros((0, 2)),
                        rhs=decision.rhs if cfg.method == "rl-orca" else np.zeros(0),
                        action_scale=self.robot.action_scale, obstacle_lines=decision.obstacle_lines,
                        nudge=nudge, nbr_radii=self.radii[view.nbr_ids[used]],
                        nbr_margins=np.zeros(len(used)) if margins is None else margins[used])
        try:
            self._why_put(pack_why(self.id, record))
        except Exception:  # noqa: BLE001 - diagnostics are best effort; the action matters
            pass

    def _echo(self, view: View, put: Callable[[bytes], None]) -> bool:
        """The echo floor's answer to a new ``view``: a brake (a vehicle at rest stays so),
        meant for the view's own tick, no decision made."""
        if view.tick <= self.last_tick:
            return False
        action = self._brake(view)
        put(pack_action(self.id, view.tick, action, action, _BRAKED, False, 0.0,
                        self.invalid.count, self.link.dropped, 0))
        self.last_tick = view.tick
        self.answered += 1
        return True

    def _brake(self, view: View) -> tuple[float, float]:
        """``robot.brake`` of the view's own state, in floats: straight wheels and the
        deceleration that stops it soonest without reversing, the same formula for every
        robot model (a test holds it to each model's ``brake``), without numpy's calls."""
        accel, limit = -view.state[3].item() / self.config.dt, self._max_accel
        return 0.0, (-limit if accel < -limit else limit if accel > limit else accel)

    def _seen(self, view: View) -> tuple[list, list, list]:
        """The neighbours the decision sees in ``view`` (its K nearest in range, in id order) as
        rows ``[x, y, vx, vy]``, which of them have arrived, and their ids: for the knot watch."""
        p = self.config.decision
        rows = view.nbr.tolist()
        seen = sorted(_nearest_within(view.state.tolist(), rows, p.max_neighbours, p.sensing_range))
        flags, ids = view.nbr_arrived.tolist(), view.nbr_ids.tolist()
        return [rows[j] for j in seen], [flags[j] for j in seen], [ids[j] for j in seen]

    def _detour(self, view: View, target: np.ndarray, nbr_radii: np.ndarray | None,
                knot: frozenset | None = None) -> np.ndarray:
        """The goal its policy is shown round the walls among its K nearest neighbours in
        range, in id order, from the view as it came (not rolled forward), as the simulator
        gives them (``nbr_radii`` the view's neighbours' radii, None: its own): the parked
        ones (the default), in the "priority" form rlorca.detour.wall_mask's, and, ``knot``
        given (the ids of its knot, rlorca.recovery), those of its knot as well.
        rlorca.detour.OneDetour picks them and searches in one compiled call; with nobody to
        go round in the view, the target at once. The "standing" form (an ablation) goes to
        rlorca.detour.detour_goal itself."""
        p = self.config.decision
        form = "knot" if knot is not None else self.config.recovery.detour_round
        if form == "standing":  # round the slow ones, for an agent on the move
            from rlorca.detour import detour_goal

            seen = np.array(sorted(_nearest_within(view.state.tolist(), view.nbr.tolist(), p.max_neighbours,
                                                   p.sensing_range)), dtype=np.int64)
            return detour_goal(view.state[:2], view.velocity, target, self._radius, view.nbr[seen, :2],
                               view.nbr[seen, 2:], self.radii[view.nbr_ids[seen]], p.standing_speed, p.safety_margin)
        walls = view.nbr_arrived
        if form == "knot":
            walls = bytes(1 if parked or j in knot else 0
                          for parked, j in zip(walls.tolist(), view.nbr_ids.tolist()))
        elif form == "priority":  # the parked ones and the standing ones above it
            from rlorca.detour import priorities, wall_mask

            walls = wall_mask(view.nbr[:, 2:], walls, p.standing_speed, priorities(self.config.seed, [self.id])[0],
                              priorities(self.config.seed, view.nbr_ids))
        if b"\x01" not in (walls if form == "knot" else walls.tobytes()):
            return target
        return self._detour_one.goal(view.state, target, view.nbr, nbr_radii, walls)

    def _predict(self, view: View):
        """How far ahead the answer to ``view`` is for: ``(params, lead, pending)``, the
        decision's parameters for it, ``lead`` [ticks] and the actions already sent for the
        ticks in between, which the decision rolls the agent's own state forward over.

        In lockstep the world waits for the answer, so the snapshot is used as it is (and
        the run stays exact against ``swarm eval``): lead 0. In realtime the world steps tick
        ``t`` at its view's ``due`` (one period after the tick's start on its schedule); an
        answer whose round trip (planned as the view's
        age by the world's wall clock in ``sent``, plus a slow recent age for the way back,
        plus a slow recent decision time; docs/protocol.md, "Why views carry the world's
        wall clock") ends ``lead`` periods after that is applied at tick ``t + lead``:
        the agent then decides for its own state rolled forward under the actions it has
        already sent for ticks ``t`` to ``t + lead - 1``, as the world applies them (at each
        tick the one meant for it, or for the latest tick before; its own robot model), for
        its neighbours moved on at
        their velocity (``p + v * age``), and with the safety margin grown by the distance
        a neighbour could deviate from that in the meantime, ``max_accel * age^2 / 2``
        (:func:`rlorca.decision.decide`'s ``pending`` and ``age``).
        The view holds everyone the decision could pick after a roll-forward of up to its
        ``reach`` ticks; a lead beyond it (a view much later than the recent ones) is used
        as it is, on the agents the view holds (the world counts those, ``beyond_reach``).
        A lead over MAX_LEAD: too old to predict (answer() brakes).
        """
        cfg = self.config
        if cfg.clock != "realtime" or not self.predict:
            return cfg.decision, 0, ()
        age = max(0.0, self._wall_clock() - view.sent)  # [s] this view's way here
        self._ages.append(age)
        # The answer's way back is planned on a slow one of the recent ways here (the two
        # directions' delays are drawn independently: a view's jitter says nothing of its
        # answer's), the decision on a slow recent decision: the second slowest of the last
        # LEAD_WINDOW, so that one hiccup does not set the plan for a second. Planning a
        # tick too late costs a tick of reaction; planning too early gets the answer
        # applied a tick later than the agent rolled itself forward for, the very error
        # the prediction is there to remove. The world steps at the view's `due` (one period
        # after the tick's start on its schedule, less after the publication), then every period.
        budget = cfg.dt if view.due is None else view.due - view.sent  # [s] publication to the tick's deadline
        late = age + self._ages.slow + self._computes.slow + LEAD_SLACK - budget
        lead = 0 if late <= 0 else math.ceil(late / cfg.dt)
        if lead == 0 or lead > MAX_LEAD:
            return cfg.decision, lead, ()
        before = [t for t in self._sent if t <= view.tick]
        applied = self._sent[max(before)] if before else (0.0, 0.0)
        pending = []
        for tick in range(view.tick, view.tick + lead):
            applied = self._sent.get(tick, applied)
            pending.append(applied)
        return self._params_for(lead), lead, pending

    def _params_for(self, lead: int):
        """The decision's parameters for an answer ``lead`` ticks ahead: the safety margin
        grown by ``max_accel * horizon^2 / 2`` (made once per lead, then kept)."""
        params = self._lead_params.get(lead)
        if params is None:
            from dataclasses import replace

            cfg = self.config
            horizon = lead * cfg.dt  # [s]
            margin = cfg.decision.safety_margin + 0.5 * self.nbr_max_accel * horizon**2
            params = self._lead_params[lead] = replace(cfg.decision, safety_margin=margin)
        return params


_BRAKED = int(Status.BRAKED)


class _Window:
    """The last ``size`` samples, kept in arrival order and in sorted order, and :attr:`slow`,
    the one the lead is planned on, updated as each comes (not a sort of them every view)."""

    def __init__(self, size: int) -> None:
        self._arrived: collections.deque = collections.deque(maxlen=size)
        self._sorted: list[float] = []
        #: the second largest of the samples (the largest while there are fewer than 5; 0 if none)
        self.slow = 0.0

    def append(self, sample: float) -> None:
        ordered = self._sorted
        if len(self._arrived) == self._arrived.maxlen:  # the oldest leaves
            del ordered[bisect.bisect_left(ordered, self._arrived[0])]
        self._arrived.append(sample)
        bisect.insort(ordered, sample)
        self.slow = ordered[-1] if len(ordered) < 5 else ordered[-2]

    def __len__(self) -> int:
        return len(self._sorted)


WAKE_PERIOD = 0.25  # [s] the main loop's periodic checks run at least this often
CHECK_PERIOD = 0.2  # [s] and at most this often (run ended, asked to stop, launcher or world gone)


class _Waker:
    """A daemon thread that puts an empty sample carrying a random ``mark`` (as its
    attachment) on the view key every WAKE_PERIOD, through a session-local ``publisher``:
    it wakes the main loop, which blocks on the view channel, and never leaves the process.
    It leaves out a wake when the loop has woken within the period (``woke()``, the loop's
    last pass by ``clock``): while views come every tick, the loop runs its checks anyway,
    and a wake of its own would cost it a pass more."""

    def __init__(self, publisher: Any, woke: Callable[[], float] = lambda: -math.inf,
                 clock: Callable[[], float] = time.monotonic) -> None:
        import secrets

        self.publisher = publisher
        self.woke, self.clock = woke, clock
        self.mark = secrets.token_bytes(16)
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="agent-waker", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def due(self) -> bool:
        """Whether the loop has not woken for a WAKE_PERIOD: then wake it."""
        return self.clock() - self.woke() >= WAKE_PERIOD

    def _run(self) -> None:
        while not self._stopped.wait(WAKE_PERIOD):
            if not self.due():
                continue
            try:
                self.publisher.put(b"", attachment=self.mark)
            except Exception:  # the session is closing
                return

    def stop(self) -> None:
        self._stopped.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def _take(sample: Any, views: Any, mark: bytes) -> tuple[list[bytes], int]:
    """``sample`` and every other sample waiting in ``views``: the payloads to decide on
    (at most VIEW_QUEUE of at most VIEW_QUEUE_BYTES in all, the oldest pushed out) and how
    many were larger than a view may be (counted, not kept); at most VIEW_QUEUE + 1 samples
    per call. The waker's samples are dropped."""
    payloads: list[bytes] = []
    queued = oversize = taken = 0
    while sample is not None:
        payload = sample.payload.to_bytes()
        if not payload and _marked(sample, mark):  # the waker's (a view is never empty)
            pass
        elif len(payload) > MAX_VIEW_BYTES:
            oversize += 1
        else:
            payloads.append(payload)
            queued += len(payload)
            while queued > VIEW_QUEUE_BYTES:  # the oldest pushed out
                queued -= len(payloads.pop(0))
        taken += 1
        if taken > VIEW_QUEUE:  # a flood: what comes meanwhile waits for the next pass
            break
        sample = views.try_recv()
    if len(payloads) > VIEW_QUEUE:
        del payloads[:-VIEW_QUEUE]
    return payloads, oversize


def _marked(sample: Any, mark: bytes) -> bool:
    attachment = sample.attachment
    return attachment is not None and attachment.to_bytes() == mark


def _nearest_within(position: list[float], others: list[list[float]], k: int, sensing_range: float) -> list[int]:
    """:func:`rlorca.neighbours.nearest_within` in Python floats (the same sums, so the same
    indices, nearest first, ties by index: a test): ``others`` the rows ``[x, y, ...]``."""
    x, y = position[0], position[1]
    limit = sensing_range * sensing_range
    inside = []
    for j, row in enumerate(others):
        dx, dy = row[0] - x, row[1] - y
        dist_sq = dx * dx + dy * dy
        if dist_sq < limit:
            inside.append((dist_sq, j))
    inside.sort()
    return [j for _, j in inside[:k]]


def _forget_before(by_tick: dict[int, Any], tick: int) -> None:
    """Delete the entries of ticks before ``tick`` from ``by_tick``, whose ticks were
    inserted in ascending order (so they are the first ones)."""
    while by_tick:
        first = next(iter(by_tick))
        if first >= tick:
            return
        del by_tick[first]


def _same_content(a: View, b: View) -> bool:
    """Whether two views say the same (``sent``, when they were sent, aside)."""
    return (a.tick == b.tick and a.arrived == b.arrived and np.array_equal(a.state, b.state)
            and np.array_equal(a.velocity, b.velocity) and np.array_equal(a.goal, b.goal)
            and np.array_equal(a.nbr_ids, b.nbr_ids) and np.array_equal(a.nbr, b.nbr)
            and np.array_equal(a.nbr_arrived, b.nbr_arrived))

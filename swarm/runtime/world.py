"""The world process: integrates every bicycle, tells each agent what it sees, applies the
actions that come back, measures, logs and publishes the run.

One tick of the world (``k`` is :attr:`rlorca.simulator.Simulator.tick`):

1. publish, to each agent ``i`` on ``swarm/<run>/agents/<i>/view``, its own state, velocity,
   goal and arrival flag, and the public output (position and velocity, the paper's
   ``y = [p, v]``) of every agent in the 3 x 3 block of grid cells one sensing range wide
   around it: one message per agent per tick, holding nothing of agents far outside its
   range (:mod:`swarm.runtime.neighbourhood`);
2. collect the actions for tick ``k`` (:class:`ActionInbox`): in ``lockstep`` until every
   live agent has answered or ``lockstep_deadline`` passed, in ``realtime`` until the
   ``period`` of the tick is over;
3. an agent whose action did not arrive counts a deadline miss; its last action is held for
   ``hold_ticks`` ticks, after which its vehicle brakes (as a dead agent's does);
4. step every vehicle (:meth:`rlorca.simulator.Simulator.advance`, the same code as
   ``swarm eval``), observe contacts and arrivals, append the tick to the log and publish
   the states, the events and (a few times a second) the metrics.

With every agent alive and in lockstep, the decisions are those of
``Simulator(per_agent=True)``, so ``swarm launch --clock lockstep`` and ``swarm eval`` end
in the same states to the last bit. The clock is injected (``clock``, ``wait``), so tests
drive time by hand.
"""

from __future__ import annotations

import collections
import sys
import threading
import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, TextIO

import numpy as np
from rlorca import bicycle

from swarm.conditions import simulator_flags
from swarm.errors import RunError
from swarm.net import keys
from swarm.net.faults import FaultyLink, LinkFaults
from swarm.net.messages import (
    MAX_LEAD,
    SCHEMA_VERSION,
    InvalidLog,
    InvalidMessage,
    pack,
    pack_view,
    unpack_action,
)
from swarm.runsetup import Timing
from swarm.runtime.neighbourhood import Neighbourhoods
from swarm.runtime.schedule import Schedule
from swarm.runtime.stats import LatencyWindow, percentiles

class ActionInbox:
    """Where the Zenoh callback thread leaves the raw action samples for the main loop.

    The callback only appends ``(key, payload, arrival time)`` and sets an event; the main
    loop decodes and validates. Memory stays bounded under a flood: a payload larger than
    ``MAX_ACTION_BYTES`` is not even kept (it is counted in :attr:`oversize` and reported as
    invalid), and at most ``capacity`` samples of at most ``max_bytes`` in all wait; beyond
    that the oldest are pushed out, counted in :attr:`overflow`.
    """

    def __init__(self, capacity: int, clock: Callable[[], float], max_bytes: int = 16 << 20) -> None:
        self._queue: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._clock = clock
        self.capacity = capacity
        self.max_bytes = max_bytes
        self._bytes = 0
        self.overflow = 0
        self.oversize = 0

    def __call__(self, sample: Any) -> None:  # the Zenoh callback: no Zenoh calls, no blocking
        self.put(str(sample.key_expr), sample.payload.to_bytes(), self._clock())

    def put(self, key: str, payload: bytes, at: float) -> None:
        """As the callback, for tests and for in-process senders."""
        from swarm.net.messages import MAX_ACTION_BYTES

        with self._lock:
            if len(payload) > MAX_ACTION_BYTES:
                self.oversize += 1
            else:
                self._queue.append((key, payload, at))
                self._bytes += len(payload)
                while len(self._queue) > self.capacity or self._bytes > self.max_bytes:
                    self._bytes -= len(self._queue.popleft()[1])
                    self.overflow += 1
        # Appended before the flag is looked at, and drain() clears the flag before it
        # takes: a set flag means a wake-up is due that will find this sample.
        if not self._event.is_set():
            self._event.set()

    def drain(self) -> list[tuple[str, bytes, float]]:
        self._event.clear()
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
            self._bytes = 0
        return out

    def wait(self, timeout: float) -> None:
        if timeout > 0:
            self._event.wait(timeout)


class Presence:
    """Which agent processes are alive, from their liveliness tokens (callback thread ->
    main loop, as :class:`ActionInbox`)."""

    def __init__(self) -> None:
        self._changes: collections.deque = collections.deque(maxlen=65536)

    def __call__(self, sample: Any) -> None:
        alive = str(sample.kind).endswith("PUT")
        self._changes.append((keys.agent_of(str(sample.key_expr)), alive))

    def drain(self) -> list[tuple[int | None, bool]]:
        out = []
        while self._changes:
            out.append(self._changes.popleft())
        return out


class World:
    """One run of the world on an open Zenoh ``session``; :meth:`run` to its end.

    ``run`` is the run (:class:`swarm.evaluation.Run`: its setup, with the timing and the
    faults, its directory and its policy). ``stop`` (anything with ``requested``) ends it early as
    "interrupted". ``on_metrics`` gets every metrics snapshot the world publishes.
    """

    def __init__(
        self,
        session: Any,
        run: Any,
        *,
        stop: Any = None,
        on_metrics: Callable[[dict[str, Any]], None] = lambda snapshot: None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        log_stream: TextIO | None = None,
        resume: Any = None,
    ) -> None:
        setup = run.setup
        self.session = session
        self.context = run
        self.timing: Timing = setup.timing
        self.stop = stop
        self.on_metrics = on_metrics
        self.clock = clock
        self.wall_clock = wall_clock
        self.log_stream = log_stream if log_stream is not None else sys.stderr
        self.sim = run.simulator()
        self.n = setup.agents
        self.run_id = setup.run_id
        self.hood = Neighbourhoods(setup.decision.sensing_range)
        self.faults: LinkFaults = setup.faults.link
        faults = self.faults
        self.resume = resume  #: swarm.runtime.resume.Resume, or None for a fresh run
        self.resumed_at: int | None = None
        # Injected faults act here, on both directions: the views going out, the actions
        # coming in (swarm.net.faults); a schedule (swarm.runtime.schedule) changes them.
        self.link = FaultyLink(faults, [setup.seed, 0], clock=clock)  # views out
        self.link_in = FaultyLink(faults, [setup.seed, 2], clock=clock)  # actions in
        self.schedule = Schedule(list(setup.faults.schedule)) if setup.faults.schedule else None
        self.cut_until = np.full(self.n, -np.inf)  # [s] simulated: cut off until then
        self.cut_dropped = 0
        self.agent_dropped = np.zeros(self.n, dtype=np.int64)  # actions the agents dropped
        self.inbox = ActionInbox(capacity=64 * self.n + 8192, clock=clock)
        self.presence = Presence()
        self.invalid = InvalidLog("swarm world", self.log_stream, clock=clock)
        self.alive = np.zeros(self.n, dtype=bool)
        self.joined = np.zeros(self.n, dtype=bool)  # has been alive at least once
        self.deaths = 0  # tokens seen vanishing (agent_died events), restarted agents' too
        # Each agent's valid actions by the tick they are meant for (view tick + lead), the
        # newest view's for each; those before the tick applied last are forgotten.
        self.pending: list[dict[int, Any]] = [{} for _ in range(self.n)]
        self.braking = np.zeros(self.n, dtype=bool)
        self.deadline_misses = 0
        self.late_actions = 0  # actions that arrived after their tick was stepped
        self.lead_counts = np.zeros(MAX_LEAD + 1, dtype=np.int64)  # valid actions by their lead
        self.agent_rejected = np.zeros(self.n, dtype=np.int64)  # views agents rejected
        self.tick_latency = LatencyWindow(200)  # [s] publication -> last action, recent ticks
        self.all_latencies: list[float] = []
        self.compute_us: list[float] = []
        self.view_bytes = 0
        self.events: collections.deque = collections.deque(maxlen=10)
        self.world_overruns = 0
        self.started: float | None = None
        self._last_metrics = -float("inf")
        self._publishers: dict[str, Any] = {}
        self._presence_events: list[dict[str, Any]] = []  # runtime events of the tick to come
        self._newly_braking: Any = ()
        self._log: Any = None  # the run log (swarm.runlog.RunLogWriter) once it is open
        pts = np.concatenate([self.sim.states[:, :2], self.sim.goals])
        lo, hi = pts.min(axis=0) - 1.0, pts.max(axis=0) + 1.0  # [m] a margin round it
        self._arena_box = [round(float(v), 3) for v in (*lo, *hi)]

    # -- the run ------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Declare everything, wait for the agents, run to the end, write the run
        directory and return the summary."""
        from swarm.evaluation import describe_setup, scenario_message
        from swarm.rundir import build_summary, write_summary
        from swarm.runlog import LOG_FILE, RunLogWriter

        described = describe_setup(self.context, self.sim, clock=self.timing.clock)
        described["timing"] = asdict(self.timing)
        self.described = described
        s = self.session
        run = self.run_id
        declared = [
            s.declare_queryable(keys.config(run), self._answer_config),
            s.liveliness().declare_subscriber(keys.alive_agent(run, "*"), self.presence, history=True),
            s.declare_subscriber(keys.action(run, "*"), self._on_action),
        ]
        # Lockstep waits for the answers, so a view must not be dropped on a congested link
        # (the answer would never come); in realtime a stale view is worth less than the next.
        from zenoh import CongestionControl

        congestion = CongestionControl.BLOCK if self.timing.clock == "lockstep" else CongestionControl.DROP
        self._views = [s.declare_publisher(keys.view(run, i), congestion_control=congestion)
                       for i in range(self.n)]
        for topic in ("states", "metrics", "events", "summary"):
            self._publishers[topic] = s.declare_publisher(keys.world(run, topic))
        token = s.liveliness().declare_token(keys.alive_world(run))
        stop_reason: str | None = None
        log = None
        start = self.clock()
        try:
            if self.resume is not None:
                (self.context.run_dir / LOG_FILE).rename(self.resume.old_log)
            log = self._log = RunLogWriter(self.context.run_dir / LOG_FILE,
                                           scenario_message(described, self.sim))
            if self.resume is not None:
                from swarm.runtime.resume import replay

                replay(self, self.resume, log)
                self._skip_schedule()
            if self._wait_for_agents():
                start = self.started = self.clock()
                stop_reason = self._loop(log)
            else:
                stop_reason = "interrupted"
        except KeyboardInterrupt:
            stop_reason = "interrupted"
            raise
        except BaseException:
            stop_reason = "error"
            raise
        finally:
            if log is not None:
                log.close()
            metrics = self.sim.summary()
            if stop_reason is not None:
                metrics["stop_reason"] = stop_reason
            metrics["runtime"] = self._runtime_figures()
            summary = build_summary(described, metrics, wall_time=self.clock() - start,
                                    invalid_messages=self.invalid_messages,
                                    deadline_misses=self.deadline_misses)
            write_summary(self.context.run_dir, summary)
            try:
                self._publish_metrics(force=True, stop_reason=summary["stop_reason"])
                self._publishers["summary"].put(pack({"v": SCHEMA_VERSION, **_plain(summary)}))
            except Exception:  # the session may be gone already; the files are written
                pass
            self.link.close()
            self.link_in.close()
            token.undeclare()
            for entity in declared + self._views + list(self._publishers.values()):
                try:
                    entity.undeclare()
                except Exception:
                    pass
        return summary

    def _on_action(self, sample: Any) -> None:
        """The Zenoh callback of the action key: through the injected faults into the inbox
        (no Zenoh call, no blocking)."""
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        agent = keys.agent_of(key)
        if agent is not None and 0 <= agent < self.n and self.sim.time < self.cut_until[agent]:
            self.cut_dropped += 1
            return
        self.link_in.send(lambda p: self.inbox.put(key, p, self.clock()), payload)

    def _apply_schedule(self) -> None:
        """Carry out the network faults whose time has come; log every fault as an event."""
        if self.schedule is None:
            return
        for fault in self.schedule.due(self.sim.time):
            if fault.kind == "link":
                self._set_link(fault)
            elif fault.kind == "cut":
                for i in fault.agents:
                    self.cut_until[i] = self.sim.time + fault.duration
            self._runtime_event("fault", list(fault.agents), fault.describe())

    def _skip_schedule(self) -> None:
        """After a resume: the faults before the resumed tick happened already; only the link
        they left behind is restored (silently)."""
        if self.schedule is None:
            return
        for fault in self.schedule.due(self.sim.time - 1e-6):
            if fault.kind == "link":
                self._set_link(fault)

    def _set_link(self, fault: Any) -> None:
        """Both directions take the values a ``link`` fault sets and keep the others."""
        old = self.link.faults
        self.link.faults = self.link_in.faults = self.faults = LinkFaults(
            old.latency if fault.latency is None else fault.latency,
            old.jitter if fault.jitter is None else fault.jitter,
            old.drop if fault.drop is None else fault.drop)

    def _runtime_event(self, kind: str, agents: list[int], detail: str) -> None:
        self._presence_events.append({"kind": kind, "agents": agents, "value": None, "detail": detail})

    @property
    def drops_injected(self) -> int:
        """Messages dropped by fault injection: views, actions (at the world and at the
        agents that inject their own) and everything a cut-off agent missed."""
        return self.link.dropped + self.link_in.dropped + self.cut_dropped + int(self.agent_dropped.sum())

    @property
    def invalid_messages(self) -> int:
        """Rejected by the world (oversized ones included) and by the agents."""
        return self.invalid.count + self.inbox.oversize + int(self.agent_rejected.sum())

    def _stopping(self) -> bool:
        return self.stop is not None and self.stop.requested

    def _wait_for_agents(self) -> bool:
        """Wait until every agent is alive: True; False when asked to stop meanwhile."""
        deadline = self.clock() + self.timing.join_timeout
        while not self.alive.all():
            if self._stopping():
                return False
            self._update_presence(tick=0, record=False)  # deaths are logged at the first tick
            self._publish_metrics(stop_reason=None)
            if self.clock() > deadline:
                missing = np.flatnonzero(~self.alive).tolist()
                raise RunError(f"only {int(self.alive.sum())} of {self.n} agents were alive "
                               f"after {self.timing.join_timeout:g} s; missing ids {missing[:20]}"
                               f"{' ...' if len(missing) > 20 else ''}: start them with "
                               "`swarm agent --run RUN --id I`")
            self.inbox.wait(0.02)
            for key, payload, _ in self.inbox.drain():
                self._accept(key, payload, -1)  # before the first view: counted if invalid
        return True

    def _loop(self, log: Any) -> str:
        sim, timing = self.sim, self.timing
        next_tick = self.clock()
        while sim.stop_reason is None:
            if self._stopping():
                return "interrupted"
            tick = sim.tick
            self._apply_schedule()
            published = self.clock()
            self._publish_views(tick)
            if timing.clock == "realtime":
                deadline = next_tick + timing.period
            else:
                deadline = published + timing.lockstep_deadline
            answered, last_arrival = self._collect(tick, deadline)
            actions, combined, status, backing = self._actions_for(tick, answered)
            if answered.any():
                latency = last_arrival - published
                self.tick_latency.add(latency)
                self.all_latencies.append(latency)
            record = sim.advance(actions, combined, status, backing)
            runtime_events = self._update_presence(record.tick)
            flags = self._flags(record.backing)
            log.write_tick(record.tick, record.time, record.states, record.velocities,
                           record.actions, record.combined, record.status,
                           list(record.events) + runtime_events, record.backing, flags)
            self._publish_tick(record, runtime_events, flags)
            self._publish_metrics(stop_reason=None)
            if timing.clock == "lockstep" and timing.max_rate is not None:
                pause = published + 1.0 / timing.max_rate - self.clock()
                if pause > 0:
                    time.sleep(pause)  # early actions stay queued for the next tick
            if timing.clock == "realtime":
                next_tick += timing.period
                now = self.clock()
                if now > next_tick + timing.period:  # the world itself fell a tick behind
                    self.world_overruns += 1
                    next_tick = now
        return sim.stop_reason

    # -- step 1: views ------------------------------------------------------------------
    def _publish_views(self, tick: int) -> None:
        sim = self.sim
        positions = sim.states[:, :2]
        public = np.concatenate([positions, sim.velocities], axis=1)
        blocks = self.hood.blocks(positions, public)
        sent = self.wall_clock()
        arrived = sim.metrics.arrived
        cut = sim.time < self.cut_until
        for i in range(self.n):
            if cut[i]:
                self.cut_dropped += 1
                continue
            ids_bytes, nbr_bytes = blocks[i]
            payload = pack_view(tick, i, sim.states[i], sim.velocities[i], sim.goals[i],
                                bool(arrived[i]), ids_bytes, nbr_bytes, sent)
            self.view_bytes += len(payload)
            self.link.send(self._views[i].put, payload)

    # -- step 2: actions ----------------------------------------------------------------
    def _collect(self, tick: int, deadline: float) -> tuple[np.ndarray, float]:
        """Take actions until the deadline (realtime) or until every live agent has one
        for ``tick`` (lockstep); returns who has and when the last of them came."""
        lockstep = self.timing.clock == "lockstep"
        answered = np.array([tick in pending for pending in self.pending])
        last = self.clock()
        while True:
            for key, payload, at in self.inbox.drain():
                agent = self._accept(key, payload, tick)
                if agent is not None:
                    answered[agent] = True
                    last = at
            self._update_presence(tick, record=False)
            now = self.clock()
            if lockstep and (answered | ~self.alive).all():
                return answered, last
            if now >= deadline or self._stopping():
                return answered, last
            self.inbox.wait(min(deadline - now, 0.05))

    def _accept(self, key: str, payload: bytes, tick: int) -> int | None:
        """Check one action; keep it unless the agent has sent one from a newer view for the
        same tick. Returns the agent's id when it now has an action meant for ``tick``."""
        bike = self.sim.bike
        try:
            action = unpack_action(payload, keys.agent_of(key), self.n, max(tick, 0),
                                   (bike.max_steer, bike.max_accel))
            if tick < 0:
                raise InvalidMessage("an action before the world published any view")
        except InvalidMessage as exc:
            self.invalid.reject(keys.sender_of(key, self.n), str(exc))
            return None
        i = action.id
        if action.rejected > self.agent_rejected[i]:
            self.agent_rejected[i] = action.rejected
        if action.dropped > self.agent_dropped[i]:
            self.agent_dropped[i] = action.dropped
        self.compute_us.append(action.compute_us)
        if len(self.compute_us) > 100_000:
            del self.compute_us[: len(self.compute_us) // 2]
        self.lead_counts[action.lead] += 1
        target = action.tick + action.lead
        if target < tick:
            self.late_actions += 1
            if target < tick - self.timing.hold_ticks:
                return None  # too old even to hold
        pending = self.pending[i]
        known = pending.get(target)
        if known is None or action.tick >= known.tick:
            pending[target] = action
        return i if target == tick else None

    def _actions_for(self, tick: int, answered: np.ndarray):
        """The actions to apply at ``tick``: each live agent's action meant for this tick (the
        view's tick plus the agent's prediction lead) or, failing that (a deadline miss), the
        one meant for the latest tick before, if at most ``hold_ticks`` before; brakes for
        everyone else. Actions meant for later ticks wait."""
        n = self.n
        actions, combined = np.zeros((n, 2)), np.zeros((n, 2))
        status, backing = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool)
        target = np.full(n, -(10**9), dtype=np.int64)
        for i, pending in enumerate(self.pending):
            due = [t for t in pending if t <= tick]
            if not due:
                continue
            target[i] = latest = max(due)
            a = pending[latest]
            actions[i], combined[i], status[i], backing[i] = a.action, a.combined, a.status, a.backing
            for t in due:
                if t < latest:
                    del pending[t]
        live_missing = ~answered & self.alive
        self.deadline_misses += int(live_missing.sum())
        apply = self.alive & (answered | (tick - target <= self.timing.hold_ticks))
        # An agent that has arrived only parks, and how it parks depends on its own state
        # alone: when its answer is missing, the world parks it as the agent would
        # (rlorca.decision.decide with arrived=True) instead of repeating an older action
        # that may still be driving on towards the goal.
        park = self.alive & ~answered & self.sim.metrics.arrived
        for i in np.flatnonzero(park):
            d = self._park(i)
            actions[i], combined[i], status[i], backing[i] = d.action, d.action, int(d.status), False
        apply |= park
        brake = ~apply
        if brake.any():
            actions[brake] = bicycle.brake(self.sim.states[brake], self.sim.bike, self.sim.dt)
            combined[brake] = actions[brake]
            status[brake], backing[brake] = 0, False
        self._newly_braking = np.flatnonzero(brake & ~self.braking & self.alive)
        self.braking = brake
        return actions, combined, status, backing

    def _park(self, i: int):
        from rlorca.decision import decide

        sim, empty = self.sim, np.zeros((0, 2))
        return decide(sim.states[i], sim.velocities[i], sim.goals[i], empty, empty, True, False,
                      policy=sim.policy, method=sim.method, bike=sim.bike, params=sim.params, dt=sim.dt)

    # -- presence -----------------------------------------------------------------------
    def _update_presence(self, tick: int, record: bool = True) -> list[dict[str, Any]]:
        time_now = tick * self.sim.dt
        for agent, alive in self.presence.drain():
            if agent is None or not 0 <= agent < self.n or bool(self.alive[agent]) == alive:
                continue
            self.alive[agent] = alive
            kind = "agent_joined" if alive else "agent_died"
            if alive and self.joined[agent]:
                detail = "rejoined"
            elif alive:
                detail = "joined"
            else:
                detail = "its process is gone; the vehicle brakes and stays as an obstacle"
            self.joined[agent] |= alive
            self.deaths += not alive
            if self.started is not None or not alive:
                self._presence_events.append({"kind": kind, "agents": [agent], "value": None,
                                              "detail": detail})
        if not record:
            return []
        events = self._presence_events
        for agent in self._newly_braking:
            events.append({"kind": "agent_braking", "agents": [int(agent)], "value": None,
                           "detail": f"no action for more than {self.timing.hold_ticks} ticks"})
        self._newly_braking = ()
        self._presence_events = []
        for e in events:
            e["tick"], e["time"] = tick, round(time_now, 6)
        return events

    # -- step 4: publish ----------------------------------------------------------------
    def _flags(self, backing: np.ndarray | None) -> np.ndarray:
        """Every agent's condition after the tick just stepped (swarm.conditions)."""
        return simulator_flags(self.sim, backing, braking=self.braking & self.alive,
                               dead=~self.alive & self.joined, waiting=~self.joined)

    def _publish_tick(self, record: Any, runtime_events: list[dict[str, Any]],
                      flags: np.ndarray) -> None:
        self._publishers["states"].put(pack({
            "v": SCHEMA_VERSION, "tick": record.tick, "time": record.time,
            "states": record.states.astype("<f8").tobytes(),
            "vel": record.velocities.astype("<f8").tobytes(),
            "flags": flags.astype(np.uint8).tobytes(),
            "safety": np.asarray(record.status).astype(np.uint8).tobytes(),
        }))
        for event in list(record.events) + runtime_events:
            e = event.to_dict() if hasattr(event, "to_dict") else dict(event)
            e.setdefault("detail", None)
            self.events.append(e)
            self._publishers["events"].put(pack({"v": SCHEMA_VERSION, **_plain(e)}))

    def snapshot(self, stop_reason: str | None) -> dict[str, Any]:
        """The metrics message (docs/protocol.md, docs/dashboard.md)."""
        sim = self.sim
        m = sim.metrics
        wall = 0.0 if self.started is None else self.clock() - self.started
        positions = sim.states[:, :2]
        dist = np.linalg.norm(sim.goals - positions, axis=1)
        d0 = np.maximum(m.d0, 1e-9)
        progress = np.clip(1.0 - dist / d0, 0.0, 1.0)
        progress[m.arrived] = 1.0
        status = np.where(m.arrived, "arrived", np.where(m.stuck, "stuck", "driving")).astype(object)
        status[self.braking & self.alive] = "braking"
        status[~self.alive & self.joined] = "dead"
        status[~self.joined] = "waiting"
        p50, p99 = percentiles(self.tick_latency.values(), (50, 99))
        snap = {
            "v": SCHEMA_VERSION, "type": "metrics",
            "run_id": self.run_id, "scenario": self.described["scenario"],
            "method": self.described["method"], "clock": self.timing.clock,
            "agents": self.n, "max_time": self.described["max_time"],
            **m.snapshot(),
            "wall_time": round(wall, 3),
            "real_time_factor": round(sim.time / wall, 3) if wall > 0 else None,
            "live": int(self.alive.sum()), "braking": int((self.braking & self.alive).sum()),
            "dead": int((~self.alive & self.joined).sum()),
            "deadline_misses": self.deadline_misses, "invalid_messages": self.invalid_messages,
            "drops_injected": self.drops_injected,
            "latency_ms": {"p50": _ms(p50), "p99": _ms(p99)},
            "radius": sim.bike.radius,
            "arena": self._arena(),
            "agent_table": {
                "x": positions[:, 0].round(4).tolist(), "y": positions[:, 1].round(4).tolist(),
                "heading": sim.states[:, 2].round(4).tolist(), "speed": sim.states[:, 3].round(4).tolist(),
                "goal_x": sim.goals[:, 0].round(4).tolist(), "goal_y": sim.goals[:, 1].round(4).tolist(),
                "progress": progress.round(4).tolist(), "status": status.tolist(),
            },
            "events": [_plain(e) for e in self.events],
            "stop_reason": stop_reason,
        }
        return snap

    def _arena(self) -> list[float]:
        """[m] the bounding box of starts and goals, with a metre round it."""
        return self._arena_box

    def _publish_metrics(self, *, stop_reason: str | None, force: bool = False) -> None:
        now = self.clock()
        if not force and now - self._last_metrics < self.timing.metrics_interval:
            return
        self._last_metrics = now
        snap = self.snapshot(stop_reason)
        self._publishers["metrics"].put(pack(snap))
        if self.started is not None and self._log is not None and not self._log.closed:
            self._log.write_metrics(self.sim.tick, self.sim.time, snap)
        self.on_metrics(snap)

    def _answer_config(self, query: Any) -> None:
        # A queryable callback: replying is the one Zenoh call allowed here, and it is quick.
        try:
            query.reply(query.key_expr, self.config_payload())
        except Exception as exc:
            print(f"swarm world: could not answer a config query: {exc}", file=self.log_stream)

    def config_payload(self) -> bytes:
        if not hasattr(self, "_config_payload"):
            setup, policy = self.context.setup, self.context.policy
            self._config_payload = pack({
                "v": SCHEMA_VERSION, "run_id": self.run_id, "agents": self.n,
                "method": setup.method, "dt": self.sim.dt, "clock": self.timing.clock,
                "scenario": setup.scenario.name, "seed": setup.seed,
                "bike": asdict(setup.scenario.robot), "decision": asdict(setup.decision),
                "recovery": asdict(setup.recovery),
                "policy": None if policy.path is None else policy.path.read_bytes(),
                "policy_sha256": policy.sha256,
                # Who the world is: an agent believes a configuration only from the session
                # it names, and a summary only once that session has gone (swarm.net.world_session).
                "world_session": None if self.session is None else str(self.session.zid()),
            })
        return self._config_payload

    def _runtime_figures(self) -> dict[str, Any]:
        lat = np.array(self.all_latencies)
        p50, p99 = percentiles(lat, (50, 99))
        c50, c99 = percentiles(np.array(self.compute_us), (50, 99))
        return {
            "tick_latency_ms": {"p50": _ms(p50), "p99": _ms(p99),
                                "max": _ms(float(lat.max())) if len(lat) else None},
            "decision_us": {"p50": None if c50 is None else round(c50, 1),
                            "p99": None if c99 is None else round(c99, 1)},
            "late_actions": self.late_actions,
            "lead_ticks": _lead_figures(self.lead_counts),
            "inbox_overflow": self.inbox.overflow,
            "world_overruns": self.world_overruns,
            # per simulated second: the same as per wall second in realtime
            "view_bytes_per_agent_per_s": (round(self.view_bytes / self.n / self.sim.time, 1)
                                           if self.sim.time > 0 else None),
            "agents_died": self.deaths,
            "agents_gone_at_end": int((~self.alive).sum()),
            "resumed_at_tick": self.resumed_at,
            "faults": {**self.faults.describe(), "drops_injected": self.drops_injected},
        }


def _lead_figures(counts: np.ndarray) -> dict[str, int | None]:
    """The median and the largest lead of the valid actions counted by lead in ``counts``."""
    total = int(counts.sum())
    if total == 0:
        return {"p50": None, "max": None}
    cumulative = np.cumsum(counts)
    return {"p50": int(np.searchsorted(cumulative, (total + 1) / 2)),
            "max": int(np.flatnonzero(counts)[-1])}


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(seconds * 1e3, 3)


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and tuples turned into msgpack-friendly types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value

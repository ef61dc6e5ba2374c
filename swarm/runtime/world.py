"""The world process: integrates every bicycle, tells each agent what it sees, applies the
actions that come back, measures, logs and publishes the run.

One tick of the world (``k`` is :attr:`rlorca.simulator.Simulator.tick`):

1. publish, to each agent ``i`` on ``swarm/<run>/agents/<i>/view``, its own state, velocity,
   goal and arrival flag, and the public output (position and velocity, the paper's
   ``y = [p, v]``) of the agents its decision can use: its K nearest within sensing range,
   and in realtime whoever could be among them after its roll-forward; one message per
   agent per tick, about K neighbours however large the swarm
   (:mod:`swarm.runtime.neighbourhood`);
2. collect the actions for tick ``k`` (:class:`swarm.runtime.inbox.ActionInbox`, checked and
   kept by :class:`swarm.runtime.actions.ActionBook`): in ``lockstep`` until every
   live agent has answered or ``lockstep_deadline`` passed, in ``realtime`` until the
   ``period`` of the tick is over;
3. an agent whose action did not arrive counts a deadline miss; its last action is held for
   ``hold_ticks`` ticks, after which its vehicle brakes (as a dead agent's does);
4. step every vehicle (:meth:`rlorca.simulator.Simulator.advance`, the same code as
   ``swarm eval``), observe contacts and arrivals; publish the next tick's views (step 1)
   before the rest, so the agents decide while the world appends the tick to the log and
   publishes the states, the events and (a few times a second) the metrics.

:class:`World` runs that loop and composes the parts, each with one job and tested without
Zenoh: :class:`~swarm.runtime.world_bus.WorldBus` (every Zenoh declaration),
:class:`~swarm.runtime.inbox.ActionInbox` and :class:`~swarm.runtime.inbox.Presence` (what
the callback threads hand over), :class:`~swarm.runtime.actions.ActionBook` (which action is
applied when), :class:`~swarm.runtime.roster.Roster` (who is alive; the runtime events),
:class:`~swarm.runtime.world_faults.WorldFaults` (injected faults) and
:class:`~swarm.runtime.world_figures.WorldFigures` (the metrics message and summary.json's
``runtime``).

With every agent alive and in lockstep, the decisions are those of
the in-process :class:`rlorca.simulator.Simulator`'s, so ``swarm launch --clock lockstep`` and ``swarm eval`` end
in the same states to the last bit. The clock is injected (``clock``, ``wait``), so tests
drive time by hand.
"""

from __future__ import annotations

import collections
import math
import sys
import time
from dataclasses import asdict
from typing import TYPE_CHECKING, Any, Callable, TextIO

import numpy as np

from rlorca.decision import Method
from rlorca.dynamics import SPEED
from rlorca.safety import Status
from swarm.conditions import simulator_flags
from swarm.errors import RunError
from swarm.net import keys
from swarm.net.messages import SCHEMA_VERSION, InvalidLog, pack, pack_view
from swarm.runsetup import Timing
from swarm.diagnostics import decisions_message
from swarm.runtime.actions import ActionBook, refused_holds
from swarm.runtime.decision_book import DecisionBook

DECISIONS_DELAY = 2  # [ticks] the decisions of a tick are logged this many ticks after it
from swarm.runtime.inbox import ActionInbox, Presence
from swarm.runtime.neighbourhood import Neighbourhoods
from swarm.runtime.roster import Roster
from swarm.runtime.world_bus import WorldBus
from swarm.runtime.world_faults import WorldFaults
from swarm.runtime.world_figures import WorldFigures, plain

if TYPE_CHECKING:
    from swarm.evaluation import Run
    from swarm.runtime.resume import Resume

__all__ = ["ActionInbox", "Presence", "World"]


def _neighbourhoods(decision: Any, robots: Any, clock: str, dt: float) -> Neighbourhoods:
    """Who each agent is told about (:mod:`swarm.runtime.neighbourhood`): the ``decision``'s
    K nearest within sensing range, and in realtime whoever could be among them after an
    agent's roll-forward (at most MAX_LEAD ticks, at the top speed and acceleration of any of
    ``robots``)."""
    from swarm.runtime.agent import MAX_LEAD

    horizon = MAX_LEAD * dt if clock == "realtime" else 0.0  # [s] the agent rolls lead x dt
    top = max(max(float(m.max_speed), -float(getattr(m, "min_speed", 0.0))) for m in robots)  # [m/s]
    accel = max(float(getattr(m, "max_accel", math.inf)) for m in robots)  # [m/s^2]
    return Neighbourhoods(decision.sensing_range, decision.max_neighbours, horizon, top, accel)


class World:
    """One run of the world on an open Zenoh ``session``; :meth:`run` to its end.

    ``run`` is the run (:class:`swarm.evaluation.Run`: its setup, with the timing and the
    faults, its directory and its policy). ``stop`` (anything with ``requested``) ends it early as
    "interrupted". ``on_metrics`` gets every metrics snapshot the world publishes.
    """

    def __init__(
        self,
        session: Any,
        run: Run,
        *,
        stop: Any = None,
        on_metrics: Callable[[dict[str, Any]], None] = lambda snapshot: None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        log_stream: TextIO | None = None,
        resume: Resume | None = None,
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
        self.hood = _neighbourhoods(setup.decision, self.sim.fleet.models, self.timing.clock, self.sim.dt)
        from swarm.runtime.agent import MAX_LEAD

        self.max_lead = MAX_LEAD  # [ticks] the farthest an agent predicts: a view's widest reach
        self.resume = resume  #: swarm.runtime.resume.Resume, or None for a fresh run
        self.resumed_at: int | None = None
        self.faults = WorldFaults(setup.faults, self.n, setup.seed, clock)
        self.inbox = ActionInbox(capacity=64 * self.n + 8192, clock=clock)
        self.presence = Presence()
        self.invalid = InvalidLog("swarm world", self.log_stream, clock=clock)
        self.book = ActionBook(self.n, self.timing.hold_ticks, self.sim.fleet, self.invalid)
        # where the agents' decisions have the stopping guard, a held action must pass it too
        self._guard_holds = self.sim.method is Method.RL_ORCA and bool(self.sim.params.stopping_guard)
        self.roster = Roster(self.n, self.timing.hold_ticks)
        from swarm.fleet_label import fleet_label

        self.figures = WorldFigures(self.n, np.concatenate([self.sim.states[:, :2], self.sim.goals]),
                                    fleet_label(self.sim.fleet.names, self.sim.fleet.radii))
        self.bus: WorldBus | None = None
        self.started: float | None = None
        self._last_metrics = -float("inf")
        self._log: Any = None  # the run log (swarm.runlog.RunLogWriter) once it is open
        self._decisions_due: collections.deque = collections.deque()  # ticks whose decisions are not logged yet
        self.decisions = (None if self.context.setup.diagnostics == "off" else
                          DecisionBook(self.n, int(self.sim.params.max_neighbours), self.invalid, 64 * self.n + 1024))
        if self.decisions is not None:  # a summary record comes with each action
            self.book.on_summary = self.decisions.file_summary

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
        bus = WorldBus(self.session, self.run_id, self.n, self.timing.clock == "lockstep",
                       on_config=self._answer_config, on_presence=self.presence, on_action=self._on_action,
                       on_why=self.decisions)
        stop_reason: str | None = None
        log = None
        start = self.clock()
        cpu_start: float | None = None  # [s] the world process's CPU time when stepping began
        stepping: float | None = None  # [s] wall time from the first tick to the loop's end
        tick_start = 0
        with bus:
            self.bus = bus
            try:
                if self.resume is not None:
                    (self.context.run_dir / LOG_FILE).rename(self.resume.old_log)
                log = self._log = RunLogWriter(self.context.run_dir / LOG_FILE,
                                               scenario_message(described, self.sim))
                if self.resume is not None:
                    from swarm.runtime.resume import replay

                    replay(self, self.resume, log)
                    self.faults.skip_to(self.sim.time)
                if self._wait_for_agents():
                    start = self.started = self.clock()
                    cpu_start, tick_start = time.process_time(), self.sim.tick
                    try:
                        stop_reason = self._loop(log)
                    finally:
                        stepping = self.clock() - start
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
                    if self.decisions is not None:
                        self._last_decisions()
                        self._write_decisions(log, keep=0)
                    log.close()
                metrics = self.sim.summary()
                if stop_reason is not None:
                    metrics["stop_reason"] = stop_reason
                metrics["runtime"] = self.figures.runtime(
                    self.sim, self.roster, self.book, inbox_overflow=self.inbox.overflow,
                    resumed_at=self.resumed_at,
                    faults={**self.faults.faults.describe(), "drops_injected": self.drops_injected})
                stepped = self.sim.tick - tick_start if cpu_start is not None else 0
                metrics["runtime"]["world_cpu_ms_per_tick"] = (
                    round((time.process_time() - cpu_start) / stepped * 1e3, 3) if stepped > 0 else None)
                # the stepping alone, without the wait for the last decision records and the
                # log's close that wall_time adds (up to 2 s more): what a real-time factor is of
                metrics["runtime"]["stepping_wall_time"] = round(stepping, 3) if stepping is not None else None
                summary = build_summary(described, metrics, wall_time=self.clock() - start,
                                        invalid_messages=self.invalid_messages,
                                        deadline_misses=self.book.deadline_misses)
                write_summary(self.context.run_dir, summary)
                try:
                    self._publish_metrics(force=True, stop_reason=summary["stop_reason"])
                    bus.put("summary", pack({"v": SCHEMA_VERSION, **plain(summary)}))
                except Exception:  # the session may be gone already; the files are written
                    pass
                self.faults.close()
        return summary

    def _on_action(self, sample: Any) -> None:
        """The Zenoh callback of the action key: through the injected faults into the inbox
        (no Zenoh call, no blocking)."""
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        if self.faults.is_cut(keys.agent_of(key), self.sim.time):
            return
        self.faults.link_in.send(lambda p: self.inbox.put(key, p, self.clock()), payload)

    @property
    def drops_injected(self) -> int:
        """Messages dropped by fault injection: views, actions (at the world and at the
        agents that inject their own) and everything a cut-off agent missed."""
        return self.faults.dropped + int(self.book.agent_dropped.sum())

    @property
    def invalid_messages(self) -> int:
        """Rejected by the world (oversized ones included) and by the agents."""
        return self.invalid.count + self.inbox.oversize + int(self.book.agent_rejected.sum())

    def _stopping(self) -> bool:
        return self.stop is not None and self.stop.requested

    def _update_presence(self) -> None:
        self.roster.update(self.presence.drain(), started=self.started is not None)

    def _wait_for_agents(self) -> bool:
        """Wait until every agent is alive: True; False when asked to stop meanwhile."""
        deadline = self.clock() + self.timing.join_timeout
        alive = self.roster.alive
        while not alive.all():
            if self._stopping():
                return False
            self._update_presence()  # deaths are logged at the first tick
            self._publish_metrics(stop_reason=None)
            if self.clock() > deadline:
                missing = np.flatnonzero(~alive).tolist()
                raise RunError(f"only {int(alive.sum())} of {self.n} agents were alive "
                               f"after {self.timing.join_timeout:g} s; missing ids {missing[:20]}"
                               f"{' ...' if len(missing) > 20 else ''}: start them with "
                               "`swarm agent --run RUN --id I`")
            self.inbox.wait(0.02)
            for key, payload, _ in self.inbox.drain():
                self.book.accept(key, payload, -1)  # before the first view: counted if invalid
        return True

    def _loop(self, log: Any) -> str:
        sim, timing = self.sim, self.timing
        realtime = timing.clock == "realtime"
        if self._stopping():
            return "interrupted"
        next_tick = self.clock()
        published = self._open_tick(next_tick + timing.period if realtime else None)
        while True:
            tick = sim.tick
            deadline = next_tick + timing.period if realtime else published + timing.lockstep_deadline
            answered, last_arrival = self._collect(tick, deadline)
            actions, combined, status, backing = self.book.actions_for(
                tick, answered, self.roster.alive, sim.metrics.arrived, sim.states, sim.dt, self._park)
            if self._guard_holds and self.book.held.any():  # a held action must still pass the guard
                refused = refused_holds(self.book.held, actions, sim.states, sim.velocities, sim.fleet, sim.params,
                                        sim.dt)
                if len(refused):
                    actions[refused] = combined[refused] = sim.fleet.brake(sim.states, sim.dt)[refused]
                    status[refused], backing[refused] = int(Status.BRAKED), False
                    self.book.held_braked += len(refused)
            if answered.any():
                self.figures.tick_answered(last_arrival - published)
            if realtime:  # in lockstep each action was decided on the vehicle's own state
                actions = sim.fleet.forward_only(sim.states, actions, sim.dt, backing)
            record = sim.advance(actions, combined, status, backing)
            if self.decisions is not None:
                self._decisions_due.append((record.tick, record.time, tick, actions.copy()))
            self._update_presence()
            runtime_events = self.roster.take_events(record.tick, record.tick * sim.dt, self.book.newly_braking)
            self.book.newly_braking = np.zeros(0, dtype=np.int64)
            flags = self._flags(record.backing)
            if not realtime and timing.max_rate is not None:
                pause = published + 1.0 / timing.max_rate - self.clock()
                if pause > 0:
                    time.sleep(pause)  # early actions stay queued for the next tick
            if realtime:
                next_tick += timing.period
                now = self.clock()
                if now > next_tick + timing.period:  # the world itself fell a tick behind
                    self.figures.world_overruns += 1
                    next_tick = now
            # The next tick's views go out first, so the agents decide while the world writes
            # its log and publishes the tick (docs/protocol.md, "view": its `due`).
            going_on = sim.stop_reason is None and not self._stopping()
            if going_on:
                published = self._open_tick(next_tick + timing.period if realtime else None)
            if self.decisions is not None:
                self._write_decisions(log, keep=DECISIONS_DELAY)
            log.write_tick(record.tick, record.time, record.states, record.velocities,
                           record.actions, record.combined, record.status,
                           list(record.events) + runtime_events, record.backing, flags)
            self._publish_tick(record, runtime_events, flags)
            self._publish_metrics(stop_reason=None)
            if not going_on:
                return sim.stop_reason if sim.stop_reason is not None else "interrupted"

    def _open_tick(self, deadline: float | None) -> float:
        """Start the tick the simulation is at: the faults due by its time, then its views
        (in realtime with its ``deadline`` on the world's monotonic clock). Returns when it
        began (the world's monotonic clock), which the tick's latency is measured from."""
        self.faults.apply(self.sim.time, self.roster.add_event)
        published = self.clock()
        self._publish_views(self.sim.tick, deadline)
        return published

    # -- step 1: views ------------------------------------------------------------------
    def _publish_views(self, tick: int, deadline: float | None) -> None:
        """Publish every live agent's view of ``tick``; in realtime, with the tick's ``deadline``
        (the world's monotonic clock) as ``due`` on its wall clock."""
        sim, faults, views = self.sim, self.faults, self.bus.views
        positions = sim.states[:, :2]
        public = np.concatenate([positions, sim.velocities], axis=1)
        # each view holds whoever the agent's roll-forward could bring among its K nearest,
        # for as far ahead as its recent answers have predicted, and a little more
        arrived = sim.metrics.arrived  # each view says which of its neighbours are parked
        if self.hood.horizon > 0:  # realtime: the agents roll forward lead x dt
            reach = self.book.reach(self.max_lead)
            self.book.sent_reach(tick, reach)
            blocks = self.hood.views(positions, public, reach * sim.dt, sim.states[:, SPEED], arrived=arrived)
        else:  # lockstep: every answer is for the view's own tick
            reach = np.zeros(self.n, dtype=np.int64)
            blocks = self.hood.views(positions, public, arrived=arrived)
        sent, now = self.wall_clock(), self.clock()
        due = None
        if deadline is not None:  # the agents plan their answers' lead on it (docs/protocol.md)
            due = sent + (deadline - now)
            self.figures.publish_lags.append(now - (deadline - self.timing.period))
        cut = sim.time < faults.cut_until
        reach = reach.tolist()
        for i in range(self.n):
            if cut[i]:
                faults.cut_dropped += 1
                continue
            ids_bytes, nbr_bytes, arrived_bytes = blocks[i]
            payload = pack_view(tick, i, sim.states[i], sim.velocities[i], sim.goals[i],
                                bool(arrived[i]), ids_bytes, nbr_bytes, arrived_bytes, sent, reach[i], due)
            self.figures.view_bytes += len(payload)
            faults.link.send(views[i].put, payload)

    # -- step 2: actions ----------------------------------------------------------------
    def _collect(self, tick: int, deadline: float) -> tuple[np.ndarray, float]:
        """Take actions until the deadline (realtime) or until every live agent has one
        for ``tick`` (lockstep); returns who has and when the last of them came."""
        lockstep = self.timing.clock == "lockstep"
        answered = self.book.answered(tick)
        last = self.clock()
        while True:
            for key, payload, at in self.inbox.drain():
                agent = self.book.accept(key, payload, tick)
                if agent is not None:
                    answered[agent] = True
                    last = at
            self._update_presence()
            now = self.clock()
            if lockstep and (answered | ~self.roster.alive).all():
                return answered, last
            if now >= deadline or self._stopping():
                return answered, last
            self.inbox.wait(min(deadline - now, 0.05))

    def _park(self, i: int):
        """How agent ``i``, arrived, parks when its answer is missing: as it would itself
        (:func:`rlorca.decision.decide` with ``arrived=True``, which depends on its own
        state alone)."""
        from rlorca.decision import decide

        sim, empty = self.sim, np.zeros((0, 2))
        return decide(sim.states[i], sim.velocities[i], sim.goals[i], empty, empty, True, False,
                      policy=sim.policy, method=sim.method, bike=sim.fleet.models[i], params=sim.params, dt=sim.dt)

    # -- step 4: publish ----------------------------------------------------------------
    def _write_decisions(self, log: Any, keep: int) -> None:
        """Log the decisions of the ticks stepped but the last ``keep``: an agent's record
        (put before its action, on a key of its own) may come after the world stepped its
        tick, though before the agent's next action; a few ticks later it is there."""
        while len(self._decisions_due) > keep:
            record_tick, record_time, tick, applied = self._decisions_due.popleft()
            log.write_decisions(decisions_message(record_tick, record_time, self.context.setup.diagnostics,
                                                  self.decisions.take(tick, applied)))

    def _last_decisions(self, timeout: float = 2.0) -> None:
        """Wait (at most ``timeout`` [s] of wall time) for the records of the last tick
        stepped: they were put before the actions that made it, and may still be on their way."""
        if not self._decisions_due:
            return
        tick, end = self._decisions_due[-1][2], time.monotonic() + timeout
        while not self.decisions.has(tick, self.roster.alive) and time.monotonic() < end:
            time.sleep(0.005)

    def _flags(self, backing: np.ndarray | None) -> np.ndarray:
        """Every agent's condition after the tick just stepped (swarm.conditions)."""
        roster = self.roster
        return simulator_flags(self.sim, backing, braking=self.book.braking & roster.alive,
                               dead=roster.dead, waiting=~roster.joined)

    def _publish_tick(self, record: Any, runtime_events: list[dict[str, Any]],
                      flags: np.ndarray) -> None:
        self.bus.put("states", pack({
            "v": SCHEMA_VERSION, "tick": record.tick, "time": record.time,
            "states": record.states.astype("<f8").tobytes(),
            "vel": record.velocities.astype("<f8").tobytes(),
            "flags": flags.astype(np.uint8).tobytes(),
            "safety": np.asarray(record.status).astype(np.uint8).tobytes(),
        }))
        for event in list(record.events) + runtime_events:
            e = event.to_dict() if hasattr(event, "to_dict") else dict(event)
            e.setdefault("detail", None)
            self.figures.events.append(e)
            self.bus.put("events", pack({"v": SCHEMA_VERSION, **plain(e)}))

    def snapshot(self, stop_reason: str | None) -> dict[str, Any]:
        """The metrics message (docs/protocol.md, docs/dashboard.md)."""
        d = self.described
        header = {"run_id": self.run_id, "scenario": d["scenario"], "method": d["method"],
                  "clock": self.timing.clock, "agents": self.n, "max_time": d["max_time"],
                  "resumed_at_tick": self.resumed_at}
        wall = 0.0 if self.started is None else self.clock() - self.started
        return self.figures.snapshot(header, self.sim, self.roster, self.book, wall=wall,
                                     invalid_messages=self.invalid_messages,
                                     drops_injected=self.drops_injected, stop_reason=stop_reason)

    def _publish_metrics(self, *, stop_reason: str | None, force: bool = False) -> None:
        now = self.clock()
        if not force and now - self._last_metrics < self.timing.metrics_interval:
            return
        self._last_metrics = now
        snap = self.snapshot(stop_reason)
        self.bus.put("metrics", pack(snap))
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
            from rlorca.dynamics import MODELS

            setup, policy = self.context.setup, self.context.policy
            self._config_payload = pack({
                "v": SCHEMA_VERSION, "run_id": self.run_id, "agents": self.n,
                "method": setup.method, "dt": self.sim.dt, "clock": self.timing.clock,
                "scenario": setup.scenario.name, "seed": setup.seed,
                "bike": asdict(setup.scenario.robot), "decision": asdict(setup.decision),
                "models": {name: asdict(setup.scenario.model_params(name)) for name in MODELS},
                "robots": [[m.name, float(m.radius)] for m in self.sim.fleet.models],
                "recovery": asdict(setup.recovery),
                "obstacles": [list(map(list, polygon)) for polygon in setup.scenario.obstacles],
                "policy": None if policy.path is None else policy.path.read_bytes(),
                "policy_sha256": policy.sha256, "diagnostics": setup.diagnostics,
                "model_policies": {name: {"policy": c.path.read_bytes(), "policy_sha256": c.sha256}
                                   for name, c in policy.by_model.items()},
                # Who the world is: an agent believes a configuration only from the session
                # it names, and a summary only once that session has gone (swarm.net.world_session).
                "world_session": None if self.session is None else str(self.session.zid()),
            })
        return self._config_payload

"""One scenario in one process (``swarm eval``): simulate to the end, log, summarise.

:func:`run_eval` drives :class:`rlorca.simulator.Simulator` tick by tick, writes each tick
to ``trajectory.mcap``, hands a snapshot of the live metrics to ``on_tick`` and, when the
run ends (arrived, deadlock, max_time, or a stop request from Ctrl-C / SIGTERM, recorded as
``"interrupted"``), writes ``summary.json``. Eval has no network, so every agent answers
every tick: its clock is ``lockstep`` and it has no invalid messages or deadline misses.
"""

from __future__ import annotations

import platform
import time
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

from swarm import __version__
from swarm.conditions import simulator_flags
from swarm.options import PolicyChoice
from swarm.runsetup import RunSetup
from swarm.rundir import build_summary, write_summary
from swarm.runlog import LOG_FILE, FlushPolicy, RunLogWriter
from swarm.signals import StopRequest

EVAL_CLOCK = "lockstep"
METRICS_EVERY = 5  # [ticks] between the log's /metrics messages: 4 per simulated second


@dataclass(frozen=True)
class Run:
    """A run about to happen: its setup (:class:`swarm.runsetup.RunSetup`), the directory it
    is recorded in (holding its setup.json) and its policy, loaded."""

    setup: RunSetup
    run_dir: Path
    policy: PolicyChoice

    @property
    def run_id(self) -> str:
        return self.setup.run_id

    @cached_property
    def scenario(self) -> Any:
        """The :class:`rlorca.scenarios.Scenario` the simulator runs."""
        return self.setup.scenario_value()

    def simulator(self) -> Any:
        """The :class:`rlorca.simulator.Simulator` of this run (eval and the world alike)."""
        from rlorca.simulator import Simulator

        s = self.setup
        return Simulator(self.scenario, policy=self.policy.decider, method=s.method, bike=s.scenario.fleet(),
                         params=s.decision, recovery=s.recovery)


def start_run(setup: RunSetup, policy: PolicyChoice, out: Path | None, adopt: bool = False) -> Run:
    """Create the run directory of ``setup`` and write its setup.json there: ``out``, or
    ``runs/<run id>/`` (suffixed when taken, and the run id with it). ``adopt``: ``out`` was
    made for this run by ``swarm launch`` (it holds the parts' logs), use it as it is.
    :class:`swarm.errors.UsageError` when ``out`` holds a run already,
    :class:`swarm.errors.RunError` when the directory cannot be made."""
    from dataclasses import replace

    from swarm.errors import RunError, UsageError
    from swarm.rundir import RunDirectoryTaken, create_run_dir
    from swarm.runsetup import write_setup

    try:
        if adopt and out is not None:
            run_id, run_dir = setup.run_id, Path(out)
            run_dir.mkdir(parents=True, exist_ok=True)
        else:
            run_id, run_dir = create_run_dir(setup.run_id, out)
        setup = replace(setup, run_id=run_id)
        write_setup(run_dir, setup)
    except RunDirectoryTaken as exc:
        raise UsageError(f"{exc}: it may hold another run; pass a new or empty --out DIR") from None
    except OSError as exc:
        raise RunError(f"cannot create the run directory: {exc}") from None
    return Run(setup, run_dir, policy)


def eval_run(run_id: str, run_dir: Path, scenario: Any, method: str, policy: PolicyChoice, *,
             decision: Any = None, recovery: Any = None, models: Any = None) -> Run:
    """``scenario`` (a built :class:`rlorca.scenarios.Scenario`) as ``swarm eval`` runs it,
    recorded in ``run_dir`` (made if missing, its setup.json written): for the scripts that
    build their own scenarios (scripts/eval_table.py, ...). ``decision``, ``recovery``:
    the parameters, the defaults when None; ``models``: one robot model per agent (None:
    every agent the default bicycle)."""
    from datetime import datetime, timezone

    from rlorca.decision import DecisionParams
    from rlorca.recovery import RecoveryParams

    from swarm.runsetup import ScenarioSetup, Timing

    setup = RunSetup(run_id, datetime.now(timezone.utc).isoformat(timespec="seconds"),
                     ScenarioSetup.from_scenario(scenario, models=models), method,
                     policy.ref(), policy.model_refs(),
                     decision or DecisionParams(), recovery or RecoveryParams(), Timing(clock=EVAL_CLOCK),
                     seed=int(scenario.seed))
    return start_run(setup, policy, Path(run_dir), adopt=True)


def describe_setup(run: Run, sim: Any, clock: str = EVAL_CLOCK) -> dict[str, Any]:
    """The run's parameters as summary.json records them (everything but the results);
    ``clock`` is how the run stepped (eval: lockstep)."""
    import numpy as np
    import rlorca

    setup = run.setup
    return {
        "run_id": setup.run_id,
        "scenario": setup.scenario.name,
        "method": setup.method,
        "agents": setup.agents,
        "seed": setup.seed,
        "clock": clock,
        "started_at": setup.started_at,
        "spacing": setup.scenario.spacing,
        "max_time": setup.scenario.max_time,
        "dt": sim.dt,
        "radius": sim.fleet.radius,
        "dynamics": list(sim.fleet.names),
        "radii": sim.fleet.radii.tolist(),
        **run.policy.describe(),
        "params": {
            "bicycle": asdict(setup.scenario.robot),
            **{name.replace("-", "_"): asdict(setup.scenario.model_params(name))
               for name in sorted(set(sim.fleet.names) - {"bicycle"})},
            "decision": asdict(sim.params),
            "recovery": asdict(setup.recovery),
            "metrics": asdict(sim.metrics.params),
        },
        "setup_version": setup.version,
        "versions": {
            "swarm": __version__, "rlorca": rlorca.__version__, "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }


def scenario_message(described: dict[str, Any], sim: Any) -> dict[str, Any]:
    """The ``/scenario`` message of the log."""
    keys = ("run_id", "scenario", "method", "agents", "seed", "dt", "radius", "dynamics", "radii", "max_time")
    message = {key: described[key] for key in keys}
    message["starts"] = sim.scenario.starts.tolist()
    message["goals"] = sim.scenario.goals.tolist()
    message["obstacles"] = [p.to_list() for p in sim.scenario.obstacles]
    message["params"] = {key: value for key, value in described.items() if key not in keys}
    return message


def live_snapshot(described: dict[str, Any], sim: Any, wall_time: float,
                  stop_reason: str | None) -> dict[str, Any]:
    """The plain dict the live view and the headless lines show."""
    from swarm.fleet_label import fleet_label

    snap = {"run_id": described["run_id"], "scenario": described["scenario"],
            "method": described["method"], "max_time": described["max_time"],
            "fleet": fleet_label(described["dynamics"], described["radii"])}
    snap.update(sim.metrics.snapshot())
    snap["sim_time"] = round(sim.time, 6)
    snap["wall_time"] = round(wall_time, 3)
    snap["stop_reason"] = stop_reason
    return snap


def _step(sim: Any, log: RunLogWriter, diagnostics: str) -> Any:
    """One tick of ``sim`` (as ``sim.step()``), its decisions logged at level ``diagnostics``."""
    if diagnostics == "off":
        return sim.step()
    from swarm.diagnostics import crowd_whys, decisions_message

    states, velocities, arrived = sim.states, sim.velocities, sim.metrics.arrived.copy()
    batch = sim.decide()
    whys = crowd_whys(diagnostics, sim.tick, batch, states, velocities, sim.policy_goals, arrived,
                      sim.params.safety_margin, sim.fleet.action_bounds(), sim.method.value, sim.nudges,
                      sim.fleet.radii)
    record = sim.advance(batch.actions, batch.combined, batch.status, batch.backing)
    log.write_decisions(decisions_message(record.tick, record.time, diagnostics, whys))
    return record


def run_eval(
    run: Run,
    *,
    on_tick: Callable[[dict[str, Any]], None] = lambda snapshot: None,
    stop: StopRequest | None = None,
    clock: Callable[[], float] = time.monotonic,
    flush: FlushPolicy = FlushPolicy(),
) -> dict[str, Any]:
    """Run ``run`` to its end and return the summary written to summary.json.

    ``on_tick`` gets :func:`live_snapshot` after every tick and once more at the end;
    ``stop`` (checked between ticks) ends the run early as ``"interrupted"``; ``clock`` [s]
    measures wall time.
    """
    start = clock()
    sim = run.simulator()
    described = describe_setup(run, sim)
    stop_reason: str | None = None
    log = RunLogWriter(run.run_dir / LOG_FILE, scenario_message(described, sim), flush)
    try:
        while not sim.finished:
            if stop is not None and stop.requested:
                stop_reason = "interrupted"
                break
            record = _step(sim, log, run.setup.diagnostics)
            log.write_tick(record.tick, record.time, record.states, record.velocities,
                           record.actions, record.combined, record.status, record.events,
                           record.backing, simulator_flags(sim, record.backing))
            snapshot = live_snapshot(described, sim, clock() - start, None)
            if record.tick % METRICS_EVERY == 0:
                log.write_metrics(record.tick, record.time, snapshot)
            on_tick(snapshot)
    except KeyboardInterrupt:
        stop_reason = "interrupted"
        raise
    except BaseException:
        stop_reason = "error"
        raise
    finally:
        # Whatever happened, the log is finished first and the summary follows it, so a
        # summary.json always sits beside a complete trajectory.mcap.
        log.close()
        metrics = sim.summary()
        if stop_reason is not None:
            metrics["stop_reason"] = stop_reason
        summary = build_summary(described, metrics, wall_time=clock() - start)
        write_summary(run.run_dir, summary)
    on_tick(live_snapshot(described, sim, summary["wall_time"], summary["stop_reason"]))
    return summary


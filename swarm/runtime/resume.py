"""Continuing a run whose world died: ``swarm world --resume RUN_DIR``.

The run log holds everything needed: the ``/scenario`` message (scenario, seed, spacing,
method, the policy's path and sha256, every parameter) and, per tick, the actions that were
applied. :func:`load_resume` rebuilds the run's setup from it, and the world then *replays*
the logged actions through the same :meth:`rlorca.simulator.Simulator.advance` (checking
that it reproduces the logged states), so states and metrics (contacts, arrivals, the
deadlock watch) are exactly what they were at the last tick the log holds; the log is
flushed every simulated second, so at most that much is lost and run again. The old file is
kept as ``trajectory.before-resume-<k>.mcap`` and a complete ``trajectory.mcap`` is written
anew. The world's own counters (deadline misses, the invalid messages it rejected, the
``runtime`` figures) count from the resume on; what the agents report of themselves (the
views they rejected, the actions they dropped) keeps counting from their start.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm.errors import RunError, UsageError

RUNTIME_EVENTS = ("agent_joined", "agent_died", "agent_braking", "fault")


@dataclass(frozen=True)
class Resume:
    setup: Any  #: swarm.evaluation.EvalSetup
    log: Any  #: swarm.runlog.RunLog
    clock: str  #: the clock the run had
    old_log: Path  #: where the previous log was moved


def load_resume(run_dir: Path) -> Resume:
    """The setup and log of the run in ``run_dir``; :class:`UsageError` when it holds no
    resumable run."""
    from rlorca._config import from_mapping
    from rlorca.decision import DecisionParams
    from rlorca.scenarios import make_scenario

    from swarm.evaluation import EvalSetup
    from swarm.options import resolve_policy
    from swarm.rundir import read_summary
    from swarm.runlog import LOG_FILE, read_run_log

    run_dir = Path(run_dir)
    path = run_dir / LOG_FILE
    if not path.is_file():
        raise UsageError(f"--resume {run_dir}: no {LOG_FILE} there; pass the run directory of "
                         "the world that died")
    if read_summary(run_dir) is not None:
        raise UsageError(f"--resume {run_dir}: the run has ended already (summary.json exists)")
    try:
        log = read_run_log(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--resume {run_dir}: cannot read {LOG_FILE}: {exc}") from None
    sc = log.scenario
    params = sc["params"]
    try:
        scenario = make_scenario(sc["scenario"], sc["agents"], params["spacing"], sc["seed"], sc["max_time"])
        decision = from_mapping(DecisionParams, params["params"]["decision"])
    except (KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"--resume {run_dir}: the log's setup is not one this version can run ({exc})") from None
    if not (np.array_equal(scenario.starts, log.starts) and np.array_equal(scenario.goals, log.goals)):
        raise RunError(f"--resume {run_dir}: this version builds different starts for {sc['scenario']!r}")
    policy = resolve_policy(sc["method"], None if params.get("policy") is None else Path(params["policy"]))
    if policy.sha256 != params.get("policy_sha256"):
        raise RunError(f"--resume {run_dir}: the policy at {params.get('policy')} is not the one the run used "
                       "(its sha256 differs)")
    setup = EvalSetup(sc["run_id"], run_dir, scenario, sc["method"], policy, params["started_at"], decision)
    k = len(log.ticks)
    old = run_dir / f"trajectory.before-resume-{k}.mcap"
    return Resume(setup, log, params.get("clock", "realtime"), old)


def replay(world: Any, resume: Resume, log_writer: Any) -> None:
    """Bring ``world``'s simulator to the last logged tick by replaying the logged actions,
    writing each tick to ``log_writer``; RunError if a state differs from the log."""
    from swarm.conditions import simulator_flags

    sim, log = world.sim, resume.log
    runtime = {}
    for e in log.events:
        if e["kind"] in RUNTIME_EVENTS:
            runtime.setdefault(e["tick"], []).append({k: e.get(k) for k in ("kind", "agents", "value", "detail")})
    for row, tick in enumerate(log.ticks):
        record = sim.advance(log.actions[row], log.combined[row], log.status[row],
                             None if log.backing is None else log.backing[row])
        if record.tick != tick or not np.allclose(record.states, log.states[row], rtol=0, atol=1e-9):
            raise RunError(f"replaying the log diverged at tick {tick}; it cannot be resumed")
        events = list(record.events) + [dict(e, tick=int(tick), time=float(record.time))
                                        for e in runtime.get(int(tick), [])]
        log_writer.write_tick(record.tick, record.time, record.states, record.velocities, record.actions,
                              record.combined, record.status, events, record.backing,
                              simulator_flags(sim, record.backing))
    world.resumed_at = int(sim.tick)

"""Continuing a run whose world died: ``swarm world --resume RUN_DIR``.

The run directory holds everything needed: ``setup.json`` (:mod:`swarm.runsetup`: the
scenario, the method, the policy's path and sha256, every parameter, the timing and the
faults) and the log with, per tick, the actions that were applied. :func:`load_resume`
reads both, and the world then *replays*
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
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm.errors import RunError, UsageError

if TYPE_CHECKING:
    from swarm.evaluation import Run

RUNTIME_EVENTS = ("agent_joined", "agent_died", "agent_braking", "fault")


@dataclass(frozen=True)
class Resume:
    run: Run  #: from the run directory's setup.json
    log: Any  #: swarm.runlog.RunLog
    old_log: Path  #: where the previous log was moved


def load_resume(run_dir: Path) -> Resume:
    """The run and log in ``run_dir``; :class:`UsageError` when it holds no resumable run."""
    from swarm.evaluation import Run
    from swarm.options import load_policy
    from swarm.rundir import read_summary
    from swarm.runlog import LOG_FILE, read_run_log
    from swarm.runsetup import SETUP_FILE, read_setup

    run_dir = Path(run_dir)
    path = run_dir / LOG_FILE
    if not path.is_file():
        raise UsageError(f"--resume {run_dir}: no {LOG_FILE} there; pass the run directory of "
                         "the world that died")
    if read_summary(run_dir) is not None:
        raise UsageError(f"--resume {run_dir}: the run has ended already (summary.json exists)")
    if not (run_dir / SETUP_FILE).is_file():
        raise UsageError(f"--resume {run_dir}: no {SETUP_FILE} there (a run of an older swarm); "
                         "it cannot be resumed")
    setup = read_setup(run_dir / SETUP_FILE)
    try:
        log = read_run_log(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--resume {run_dir}: cannot read {LOG_FILE}: {exc}") from None
    run = Run(setup, run_dir, load_policy(setup.method, setup.policy, setup.model_policies))
    if log.scenario.get("run_id") != setup.run_id or not (
            np.array_equal(run.scenario.starts, log.starts) and np.array_equal(run.scenario.goals, log.goals)):
        raise RunError(f"--resume {run_dir}: its {LOG_FILE} is not the log of the run its {SETUP_FILE} sets up")
    old = run_dir / f"trajectory.before-resume-{len(log.ticks)}.mcap"
    return Resume(run, log, old)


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

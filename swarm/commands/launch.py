"""``swarm launch``: a whole run on this machine, every part its own OS process.

    swarm launch --agents 20 --scenario flower
    swarm launch --scenario swap --agents 4 --clock lockstep --headless

It starts a Zenoh router on a free loopback port, the world, and one agent process per
agent (:mod:`swarm.runtime.launcher`), shows the run while it goes (from the world's
metrics on Zenoh, as ``swarm watch`` does), and when the world has written the run
directory it stops every part and prints the summary. Ctrl-C or SIGTERM stop the run early:
the world records "interrupted", every process is gone within a few seconds, and the exit
status is 130 (143). The parts' own output is in ``<run dir>/logs/``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from swarm.commands.world import (
    CLOCK_HELP,
    add_fault_options,
    add_timing_options,
    every_agent_gone,
    fault_argv,
)
from swarm.options import add_run_options
from swarm.viewer.live import add_foxglove_option

MAX_RESTARTS = 5  # per agent: a process that keeps crashing is left dead after that


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "launch", help="run a scenario with a router, a world and N agent processes",
        description="Start a Zenoh router, the world and one OS process per agent on this "
                    "machine, run the scenario to its end, and exit.",
    )
    add_run_options(parser, clock_help=CLOCK_HELP)
    add_timing_options(parser)
    add_fault_options(parser)
    parser.add_argument("--port", type=int, metavar="P",
                        help="the router's TCP port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--restart", action="store_true",
                        help=f"start an agent process again when it dies during the run (at most "
                             f"{MAX_RESTARTS} times each); it rejoins and drives its vehicle on. A "
                             "world that dies is resumed from its log (swarm world --resume)")
    parser.add_argument("--secure", action="store_true",
                        help="fresh credentials for every part in <run dir>/secure/; the router "
                             "admits only them and lets each do only its own job (deploy/README.md)")
    add_foxglove_option(parser)


def run_argv(args: argparse.Namespace) -> list[str]:
    """The scenario options of ``args`` as flags for ``swarm world``."""
    argv = ["--scenario", args.scenario, "--seed", str(args.seed), "--method", args.method]
    for flag, value in (("--agents", args.agents), ("--spacing", args.spacing),
                        ("--max-time", args.max_time), ("--policy", args.policy),
                        ("--params", args.params)):
        if value is not None:
            argv += [flag, str(value)]
    argv += ["--lockstep-deadline", str(args.lockstep_deadline), "--hold-ticks", str(args.hold_ticks),
             "--join-timeout", str(args.join_timeout)]
    if args.max_rate is not None:
        argv += ["--max-rate", str(args.max_rate)]
    return argv


def run(args: argparse.Namespace) -> int:
    from datetime import datetime, timezone
    from pathlib import Path

    from swarm.commands.world import faults_from_args, timing_from_args
    from swarm.errors import RunError, UsageError
    from swarm.net.security import INSECURE, secure_setup
    from swarm.options import build_scenario, load_decision_params, resolve_policy
    from swarm.rundir import RunDirectoryTaken, create_run_dir, make_run_id, read_summary
    from swarm.runtime.launcher import Launcher, free_port
    from swarm.runtime.observer import Display
    from swarm.signals import StopRequest
    from swarm.viewer.live import closing, open_viewer

    scenario = build_scenario(args)
    resolve_policy(args.method, args.policy)
    load_decision_params(args.params)
    timing = timing_from_args(args)
    faults_from_args(args)
    schedule = None
    if args.faults is not None:
        from swarm.runtime.schedule import load_schedule

        schedule = load_schedule(args.faults, scenario.agents)
    if args.port is not None and not 1 <= args.port <= 65535:
        raise UsageError(f"--port must be a TCP port 1 to 65535, got {args.port}")
    for name in ("policy", "params"):
        if getattr(args, name) is not None:
            setattr(args, name, Path(getattr(args, name)).resolve())
    viewer = open_viewer(args.foxglove, "swarm launch")  # before the world: a viewer sees it all
    now = datetime.now(timezone.utc)
    try:
        run_id, run_dir = create_run_dir(make_run_id(scenario.name, args.method, scenario.seed, now), args.out)
    except RunDirectoryTaken as exc:
        raise UsageError(f"{exc}: it may hold another run; pass a new or empty --out DIR") from None
    except OSError as exc:
        raise RunError(f"cannot create the run directory: {exc}") from None
    run_dir = run_dir.resolve()

    with StopRequest() as stop, Launcher(run_dir / "logs") as launcher, closing(viewer):
        port = args.port or free_port()
        secure = secure_setup(run_dir, scenario.agents, f"tcp/127.0.0.1:{port}") if args.secure else INSECURE
        endpoint = launcher.start_router(port, argv=secure.argv("router"))
        launcher.start("world", ["world", *run_argv(args), "--clock", timing.clock, "--run", run_id,
                                 "--out", str(run_dir), "--adopt-run-dir", "--connect", endpoint,
                                 *fault_argv(args), *secure.argv("world")])
        # The world injects the faults on both directions; the agents need no fault options.
        agent_argv = {f"agent-{i}": ["agent", "--run", run_id, "--id", str(i), "--connect", endpoint,
                                     *secure.argv(f"agent-{i}")]
                      for i in range(scenario.agents)}
        for name, argv in agent_argv.items():
            launcher.start(name, argv)
        world_argv = run_argv(args)
        timing_argv = world_argv[world_argv.index("--lockstep-deadline"):]
        resume_argv = {"world": ["world", "--resume", str(run_dir), "--connect", endpoint, *timing_argv,
                                 *fault_argv(args), *secure.argv("world")]}
        restarter = _Restarter(launcher, {**agent_argv, **resume_argv}, run_dir) if args.restart else None
        display = Display(args.headless)
        with display:
            outcome = _watch(args, launcher, endpoint, run_id, stop, display, restarter,
                             _ProcessFaults(launcher, schedule) if schedule is not None else None,
                             secure.config("observer"), viewer)
            if outcome != "world exited":
                launcher.stop_all()
        world = launcher.children["world"]
        if outcome == "router failed":
            raise RunError(f"the router failed (see {run_dir / 'logs'}):\n"
                           f"{launcher.children['router'].tail()}")
        summary = read_summary(run_dir)
        agents_gone = summary is not None and every_agent_gone(summary)
        if world.returncode not in (0, 130, 143, None) and not stop.requested and not agents_gone:
            raise RunError(f"the world failed (see {run_dir / 'logs'}):\n{world.tail()}")
        if outcome.startswith("agent failed"):
            raise RunError(f"{outcome}; see {run_dir / 'logs'}")
        if summary is not None and viewer is not None:
            viewer.end(summary)
    if summary is None:
        raise RunError(f"the run ended without a summary; see {run_dir / 'logs'}")
    display.end(summary, run_dir)
    if stop.requested:
        print(f"swarm launch: interrupted; wrote what exists to {run_dir}", file=sys.stderr)
    elif agents_gone:
        print(f"swarm launch: the run ended with every agent gone ({summary['agents']} of "
              f"{summary['agents']}): nothing drove the vehicles at the end; see "
              f"{run_dir / 'logs'}", file=sys.stderr)
        return 1
    return stop.exit_status


class _Restarter:
    """``--restart``: agents that die while the run goes on are started again; a world that
    dies is started again with ``--resume`` (it continues from its log)."""

    def __init__(self, launcher: Any, argv: dict[str, list[str]], run_dir: Any) -> None:
        self.launcher, self.argv, self.run_dir = launcher, argv, run_dir
        self.restarts: dict[str, int] = {}

    def world_resumed(self) -> bool:
        """Resume the world if it died (not if it ended or was stopped); whether it did."""
        from swarm.rundir import SUMMARY_FILE

        world = self.launcher.children["world"]
        if world.returncode in (None, 0, 130, 143) or self.restarts.get("world", 0) >= MAX_RESTARTS:
            return False
        if (self.run_dir / SUMMARY_FILE).exists():
            return False  # it ended and wrote its summary (exit 1: every agent was gone)
        self.restarts["world"] = self.restarts.get("world", 0) + 1
        world.log.write(f"--- swarm launch: the world exited with status {world.returncode}; "
                        "resuming it from its log ---\n".encode())
        world.log.close()
        self.launcher.start("world", self.argv["world"])
        return True

    def check(self) -> None:
        for child in self.launcher.exited("agent-"):
            if child.returncode == 0 or self.restarts.get(child.name, 0) >= MAX_RESTARTS:
                continue  # it ended with the run, or it keeps crashing
            self.restarts[child.name] = self.restarts.get(child.name, 0) + 1
            child.log.write(f"--- swarm launch: exited with status {child.returncode}; restart "
                            f"{self.restarts[child.name]} of {MAX_RESTARTS} ---\n".encode())
            child.log.close()
            self.launcher.start(child.name, self.argv[child.name])


class _ProcessFaults:
    """The process faults of a ``--faults`` schedule (kill, pause, kill_world), carried out
    when the world's metrics say their simulated time has come."""

    def __init__(self, launcher: Any, schedule: Any) -> None:
        import signal as _signal

        self.launcher, self.schedule, self.signal = launcher, schedule, _signal
        self.resume_at: list[tuple[float, list[str]]] = []  # (wall time, paused agents)

    def step(self, sim_time: float | None) -> None:
        import time

        now = time.monotonic()
        for at, names in [r for r in self.resume_at if r[0] <= now]:
            for name in names:
                self.launcher.signal(name, self.signal.SIGCONT)
            self.resume_at.remove((at, names))
        if sim_time is None:
            return
        for fault in self.schedule.due(sim_time):
            names = [f"agent-{i}" for i in fault.agents]
            if fault.kind == "kill":
                for name in names:
                    self.launcher.signal(name, self.signal.SIGKILL)
            elif fault.kind == "pause":
                for name in names:
                    self.launcher.signal(name, self.signal.SIGSTOP)
                self.resume_at.append((now + fault.duration, names))
            elif fault.kind == "kill_world":
                self.launcher.signal("world", self.signal.SIGKILL)


def _watch(args: argparse.Namespace, launcher: Any, endpoint: str, run_id: str, stop: Any,
           display: Any, restarter: _Restarter | None = None, faults: _ProcessFaults | None = None,
           config_file: Any = None, viewer: Any = None) -> str:
    """Show the run until it ends (``config_file``: the observer's json5 of a secure run;
    ``viewer``: the Foxglove viewer, if any); returns "world exited", "stopped", "router
    failed" or "agent failed: ..."."""
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.runtime.observer import RunFeed

    conf = build_config(ZenohOptions(connect=(endpoint,), config_file=config_file), role="client")
    started_stepping = False
    with open_session(conf, "swarm launch") as session, \
            RunFeed(session, run_id, ticks=viewer is not None) as feed:
        summary_seen = False
        while True:
            update = feed.poll(0.1)
            if update.snapshot is not None:
                started_stepping = started_stepping or update.snapshot.get("tick", 0) > 0
            display.show(update.snapshot)
            summary_seen = summary_seen or update.summary is not None
            if viewer is not None:
                viewer.show(update)
            if faults is not None:
                faults.step(None if update.snapshot is None else update.snapshot.get("sim_time"))
            if stop.requested:
                return "stopped"
            if launcher.children["world"].returncode is not None:
                if restarter is None or not restarter.world_resumed():
                    if viewer is not None and not summary_seen:
                        viewer.drain(feed)
                    return "world exited"
            if launcher.children["router"].returncode is not None:
                return "router failed"
            if restarter is not None and started_stepping:
                restarter.check()
            if not started_stepping:
                failed = [c for c in launcher.exited("agent-") if c.returncode != 0]
                if failed:
                    c = failed[0]
                    return (f"agent failed: {c.name} exited with status {c.returncode} "
                            f"before the run started:\n{c.tail()}")

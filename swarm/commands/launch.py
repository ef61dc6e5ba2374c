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

from swarm.commands.world import CLOCK_HELP, add_fault_options, add_timing_options, fault_argv
from swarm.options import add_run_options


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
    parser.add_argument("--secure", action="store_true",
                        help="fresh credentials for every part in <run dir>/secure/; the router "
                             "admits only them and lets each do only its own job (deploy/README.md)")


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

    scenario = build_scenario(args)
    resolve_policy(args.method, args.policy)
    load_decision_params(args.params)
    timing = timing_from_args(args)
    faults_from_args(args)
    if args.port is not None and not 1 <= args.port <= 65535:
        raise UsageError(f"--port must be a TCP port 1 to 65535, got {args.port}")
    for name in ("policy", "params"):
        if getattr(args, name) is not None:
            setattr(args, name, Path(getattr(args, name)).resolve())
    now = datetime.now(timezone.utc)
    try:
        run_id, run_dir = create_run_dir(make_run_id(scenario.name, args.method, scenario.seed, now), args.out)
    except RunDirectoryTaken as exc:
        raise UsageError(f"{exc}: it may hold another run; pass a new or empty --out DIR") from None
    except OSError as exc:
        raise RunError(f"cannot create the run directory: {exc}") from None
    run_dir = run_dir.resolve()

    with StopRequest() as stop, Launcher(run_dir / "logs") as launcher:
        port = args.port or free_port()
        secure = secure_setup(run_dir, scenario.agents, f"tcp/127.0.0.1:{port}") if args.secure else INSECURE
        endpoint = launcher.start_router(port, argv=secure.argv("router"))
        launcher.start("world", ["world", *run_argv(args), "--clock", timing.clock, "--run", run_id,
                                 "--out", str(run_dir), "--adopt-run-dir", "--connect", endpoint,
                                 *fault_argv(args), *secure.argv("world")])
        for i in range(scenario.agents):
            launcher.start(f"agent-{i}", ["agent", "--run", run_id, "--id", str(i), "--connect", endpoint,
                                          "--seed", str(args.seed), *fault_argv(args),
                                          *secure.argv(f"agent-{i}")])
        display = Display(args.headless)
        with display:
            outcome = _watch(args, launcher, endpoint, run_id, stop, display, secure.config("observer"))
            if outcome != "world exited":
                launcher.stop_all()
        world = launcher.children["world"]
        if outcome == "router failed":
            raise RunError(f"the router failed (see {run_dir / 'logs'}):\n"
                           f"{launcher.children['router'].tail()}")
        if world.returncode not in (0, 130, 143, None) and not stop.requested:
            raise RunError(f"the world failed (see {run_dir / 'logs'}):\n{world.tail()}")
        if outcome.startswith("agent failed"):
            raise RunError(f"{outcome}; see {run_dir / 'logs'}")
    summary = read_summary(run_dir)
    if summary is None:
        raise RunError(f"the run ended without a summary; see {run_dir / 'logs'}")
    display.end(summary, run_dir)
    if stop.requested:
        print(f"swarm launch: interrupted; wrote what exists to {run_dir}", file=sys.stderr)
    return stop.exit_status


def _watch(args: argparse.Namespace, launcher: Any, endpoint: str, run_id: str, stop: Any,
           display: Any, config_file: Any = None) -> str:
    """Show the run until it ends (``config_file``: the observer's json5 of a secure run);
    returns "world exited", "stopped", "router failed" or "agent failed: ..."."""
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.runtime.observer import RunFeed

    conf = build_config(ZenohOptions(connect=(endpoint,), config_file=config_file), role="client")
    started_stepping = False
    with open_session(conf, "swarm launch") as session, RunFeed(session, run_id) as feed:
        while True:
            update = feed.poll(0.1)
            if update.snapshot is not None:
                started_stepping = started_stepping or update.snapshot.get("tick", 0) > 0
            display.show(update.snapshot)
            if stop.requested:
                return "stopped"
            if launcher.children["world"].returncode is not None:
                return "world exited"
            if launcher.children["router"].returncode is not None:
                return "router failed"
            if not started_stepping:
                failed = [c for c in launcher.exited("agent-") if c.returncode != 0]
                if failed:
                    c = failed[0]
                    return (f"agent failed: {c.name} exited with status {c.returncode} "
                            f"before the run started:\n{c.tail()}")

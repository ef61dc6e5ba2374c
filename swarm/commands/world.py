"""``swarm world``: the world process of a run (docs/protocol.md).

    swarm world --scenario flower --agents 20 --clock lockstep
    swarm world --scenario flower --run demo --connect tcp/10.0.0.5:7447 --headless

It creates the run directory, waits until every agent process is alive (start them with
``swarm agent --run RUN_ID --id I``), runs the scenario to its end, writes summary.json and
trajectory.mcap and exits 0; Ctrl-C or SIGTERM end the run early (recorded as
"interrupted"). With ``--headless`` it prints one JSON metrics object per line on stdout
(the world's metrics messages) and the summary as the last line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarm.net.config import add_zenoh_options
from swarm.options import add_run_options

CLOCK_HELP = ("lockstep (step when every live agent has answered, or the deadline passed) "
              "or realtime (20 Hz wall clock; the default)")


def add_fault_options(parser: argparse.ArgumentParser, with_schedule: bool = True) -> None:
    group = parser.add_argument_group("fault injection (every message between world and agents)")
    group.add_argument("--latency", type=float, default=0.0, metavar="MS",
                       help="one-way delay added to every message [ms] (default 0)")
    group.add_argument("--jitter", type=float, default=0.0, metavar="MS",
                       help="uniform spread of the delay, +/- [ms] (default 0)")
    group.add_argument("--drop", type=float, default=0.0, metavar="P",
                       help="probability that a message is dropped, 0 to 1 (default 0)")
    if not with_schedule:
        return
    group.add_argument("--faults", type=Path, metavar="FILE.toml",
                       help="a fault schedule: kill, pause or cut off agents, kill the world, change "
                            "latency and drop at given simulated times (see swarm/runtime/schedule.py)")


def faults_from_args(args: argparse.Namespace):
    from swarm.errors import UsageError
    from swarm.net.faults import LinkFaults

    try:
        return LinkFaults(args.latency / 1e3, args.jitter / 1e3, args.drop)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def fault_argv(args: argparse.Namespace) -> list[str]:
    argv = ["--latency", str(args.latency), "--jitter", str(args.jitter), "--drop", str(args.drop)]
    if getattr(args, "faults", None) is not None:
        argv += ["--faults", str(Path(args.faults).resolve())]
    return argv


def add_timing_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("timing")
    group.add_argument("--lockstep-deadline", type=float, default=2.0, metavar="S",
                       help="lockstep: seconds to wait for the slowest live agent (default 2)")
    group.add_argument("--hold-ticks", type=int, default=2, metavar="K",
                       help="when no action of an agent is meant for the tick, its last one is applied "
                            "again for at most K ticks past the tick it was meant for; then its vehicle "
                            "brakes (default 2)")
    group.add_argument("--join-timeout", type=float, default=60.0, metavar="S",
                       help="seconds to wait for every agent to be alive (default 60)")
    group.add_argument("--max-rate", type=float, metavar="HZ",
                       help="lockstep: step at most this often (default: as fast as the agents "
                            "answer); the run stays exact")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "world", help="run the world process of a run (agents join over Zenoh)",
        description="Run the world of a scenario: wait for the agent processes, integrate "
                    "the bicycles, apply their actions, write the run directory.",
    )
    add_run_options(parser, clock_help=CLOCK_HELP, scenario_required=False)
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR",
                        help="continue the run in RUN_DIR whose world died, from the last tick "
                             "its log holds (instead of --scenario); its agents carry on")
    parser.add_argument("--run", metavar="ID", help="run id (default: made from the scenario, "
                                                    "method, seed and time)")
    add_timing_options(parser)
    add_fault_options(parser)
    parser.add_argument("--adopt-run-dir", action="store_true", help=argparse.SUPPRESS)
    add_zenoh_options(parser, role="client")


def timing_from_args(args: argparse.Namespace):
    from swarm.errors import UsageError
    from swarm.runtime.world import WorldTiming

    try:
        return WorldTiming(clock=args.clock or "realtime", lockstep_deadline=args.lockstep_deadline,
                           hold_ticks=args.hold_ticks, join_timeout=args.join_timeout,
                           max_rate=args.max_rate)
    except ValueError as exc:
        raise UsageError(str(exc).replace("WorldTiming.", "--").replace("_", "-")) from None


def run(args: argparse.Namespace) -> int:
    from swarm.errors import UsageError
    from swarm.evaluation import prepare_setup
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.net.keys import check_run_id
    from swarm.options import build_scenario, load_decision_params, resolve_policy
    from swarm.runtime.lifeline import parent_gone
    from swarm.runtime.world import World
    from swarm.signals import StopRequest
    from swarm.status_view import result_line

    if args.run is not None:
        try:
            check_run_id(args.run)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    resume = None
    if args.resume is not None:
        from swarm.runtime.resume import load_resume

        given = [flag for flag, value in (("--scenario", args.scenario), ("--agents", args.agents),
                                          ("--spacing", args.spacing), ("--max-time", args.max_time),
                                          ("--policy", args.policy), ("--params", args.params),
                                          ("--run", args.run), ("--out", args.out)) if value is not None]
        if given:
            raise UsageError(f"--resume takes the run from its log; drop {', '.join(given)}")
        resume = load_resume(args.resume)
        if args.clock is None:
            args.clock = resume.clock
    elif args.scenario is None:
        raise UsageError("pass --scenario NAME (or --resume RUN_DIR to continue a run)")
    timing = timing_from_args(args)
    faults = faults_from_args(args)
    conf = build_config(ZenohOptions.from_args(args), role="client")
    schedule = None
    if args.faults is not None:
        from swarm.runtime.schedule import load_schedule

        agents = resume.setup.scenario.agents if resume else build_scenario(args).agents
        schedule = load_schedule(args.faults, agents)
    if resume is None:
        build_scenario(args), resolve_policy(args.method, args.policy), load_decision_params(args.params)
    lines = None
    if args.headless:
        from swarm.dashboard.headless import JsonLines

        lines = JsonLines(sys.stdout, interval=0.0)  # every metrics message the world publishes
    on_metrics = (lambda snap: lines.update({k: v for k, v in snap.items() if k != "v"})) \
        if lines is not None else (lambda snap: None)
    with StopRequest() as stop, open_session(conf, "swarm world", args.connect_wait) as session:
        # The run directory is made once the session is up: a world that cannot reach its
        # router leaves nothing behind.
        setup = resume.setup if resume else prepare_setup(args, run_id=args.run, adopt=args.adopt_run_dir)
        _announce(args, setup)
        world = World(session, setup, timing, stop=_StopOrOrphan(stop, parent_gone), on_metrics=on_metrics,
                      faults=faults, resume=resume, schedule=schedule)
        summary = world.run()
    if lines is not None:
        lines.summary(summary)
    else:
        print(result_line(summary), flush=True)
        print(f"run directory: {setup.run_dir}", flush=True)
    if not stop.requested and every_agent_gone(summary):
        print(f"swarm world: the run ended with every agent gone ({summary['agents']} of "
              f"{summary['agents']}): nothing drove the vehicles at the end; see the agents' logs",
              file=sys.stderr, flush=True)
        return 1
    return stop.exit_status


def every_agent_gone(summary: dict) -> bool:
    """Whether a run ended with no agent process alive (the agents stopped or died before
    the world ended: their vehicles only braked). ``swarm world`` and ``swarm launch`` then
    exit 1."""
    runtime = summary.get("runtime") or {}
    return summary.get("agents", 0) > 0 and runtime.get("agents_gone_at_end") == summary.get("agents")


def _announce(args: argparse.Namespace, setup) -> None:
    if not args.headless:
        print(f"swarm world: run {setup.run_id}, {setup.scenario.agents} agents, writing "
              f"{setup.run_dir}; start the agents with `swarm agent --run {setup.run_id} --id I`",
              file=sys.stderr, flush=True)


class _StopOrOrphan:
    """Stop when a signal asked for it or when the launcher that started us is gone."""

    def __init__(self, stop, parent_gone) -> None:
        self._stop, self._parent_gone = stop, parent_gone

    @property
    def requested(self) -> bool:
        return self._stop.requested or self._parent_gone()

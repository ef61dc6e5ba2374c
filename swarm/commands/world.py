"""``swarm world``: the world process of a run (docs/protocol.md).

    swarm world --scenario flower --agents 20 --clock lockstep
    swarm world --scenario flower --run demo --connect tcp/10.0.0.5:7447 --headless
    swarm world --setup runs/X/setup.json --connect tcp/10.0.0.5:7447
    swarm world --resume runs/X --connect tcp/10.0.0.5:7447

It builds the run's setup (swarm.runsetup; from the options or from ``--setup FILE``),
creates the run directory with its setup.json, waits until every agent process is alive (start them with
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
from swarm.options import add_fault_options, add_run_options, add_timing_options

CLOCK_HELP = ("lockstep (step when every live agent has answered, or the deadline passed) "
              "or realtime (20 Hz wall clock; the default)")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "world", help="run the world process of a run (agents join over Zenoh)",
        description="Run the world of a scenario: wait for the agent processes, integrate "
                    "the bicycles, apply their actions, write the run directory.",
    )
    add_run_options(parser, clock_help=CLOCK_HELP)
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR",
                        help="continue the run in RUN_DIR whose world died, from the last tick "
                             "its log holds (instead of --scenario); its agents carry on")
    parser.add_argument("--run", metavar="ID", help="run id (default: made from the scenario, "
                                                    "method, seed and time)")
    add_timing_options(parser)
    add_fault_options(parser)
    # swarm launch: it made the run directory and wrote the run's setup.json there.
    parser.add_argument("--run-dir", type=Path, help=argparse.SUPPRESS)
    add_zenoh_options(parser, role="client")


def run(args: argparse.Namespace) -> int:
    from swarm.errors import UsageError
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.net.keys import check_run_id
    from swarm.runtime.lifeline import parent_gone
    from swarm.runtime.world import World
    from swarm.signals import StopRequest
    from swarm.status_view import result_line

    if args.run is not None:
        try:
            check_run_id(args.run)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    run, resume, fresh = _the_run(args)
    conf = build_config(ZenohOptions.from_args(args), role="client")
    lines = None
    if args.headless:
        from swarm.dashboard.headless import JsonLines

        lines = JsonLines(sys.stdout, interval=0.0)  # every metrics message the world publishes
    on_metrics = (lambda snap: lines.update({k: v for k, v in snap.items() if k != "v"})) \
        if lines is not None else (lambda snap: None)
    with StopRequest() as stop, open_session(conf, "swarm world", args.connect_wait) as session:
        # The run directory is made once the session is up: a world that cannot reach its
        # router leaves nothing behind.
        if fresh is not None:
            from swarm.evaluation import start_run

            run = start_run(*fresh, args.out)
        _announce(args, run)
        world = World(session, run, stop=_StopOrOrphan(stop, parent_gone), on_metrics=on_metrics,
                      resume=resume)
        summary = world.run()
    if lines is not None:
        lines.summary(summary)
    else:
        print(result_line(summary), flush=True)
        print(f"run directory: {run.run_dir}", flush=True)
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


def _the_run(args: argparse.Namespace):
    """``(run, resume, fresh)``: the run of ``--run-dir`` (launch made it), or of ``--resume``
    (with its :class:`swarm.runtime.resume.Resume`), or ``fresh``, the setup and policy of a
    new run whose directory is yet to be made."""
    from swarm.errors import UsageError
    from swarm.options import FAULT_FLAGS, SETUP_FLAGS, TIMING_FLAGS, given_flags, setup_from_args

    own = ("--run-dir", args.run_dir) if args.run_dir is not None else ("--resume", args.resume)
    if own[1] is not None:
        given = given_flags(args, ("setup",) + SETUP_FLAGS + TIMING_FLAGS + FAULT_FLAGS + ("run", "out"))
        if given:
            raise UsageError(f"{own[0]} takes the run from {own[1]}/setup.json; drop {', '.join(given)}")
    if args.resume is not None:
        from swarm.runtime.resume import load_resume

        resume = load_resume(args.resume)
        return resume.run, resume, None
    if args.run_dir is not None:
        from swarm.evaluation import Run
        from swarm.options import load_policy
        from swarm.runsetup import read_setup

        setup = read_setup(args.run_dir)
        return Run(setup, args.run_dir, load_policy(setup.method, setup.policy, setup.model_policies)), None, None
    if args.scenario is None and args.setup is None:
        raise UsageError("pass --scenario NAME or --setup FILE (or --resume RUN_DIR to continue a run)")
    return None, None, setup_from_args(args, run_id=args.run)


def _announce(args: argparse.Namespace, run) -> None:
    if not args.headless:
        print(f"swarm world: run {run.run_id}, {run.setup.agents} agents, writing "
              f"{run.run_dir}; start the agents with `swarm agent --run {run.run_id} --id I`",
              file=sys.stderr, flush=True)


class _StopOrOrphan:
    """Stop when a signal asked for it or when the launcher that started us is gone."""

    def __init__(self, stop, parent_gone) -> None:
        self._stop, self._parent_gone = stop, parent_gone

    @property
    def requested(self) -> bool:
        return self._stop.requested or self._parent_gone()

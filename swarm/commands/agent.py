"""``swarm agent --id I``: one agent's process.

    swarm agent --id 3                                  # the one live run, router on loopback
    swarm agent --run RUN_ID --id 3 --connect tcp/10.0.0.5:7447

It finds the run (``--run``, or the only live one), fetches the configuration from the
world, answers the world's views until the run ends, and exits 0. It imports neither torch
nor rich (docs/protocol.md).
"""

from __future__ import annotations

import argparse

from swarm.commands.world import add_fault_options
from swarm.net.config import add_zenoh_options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "agent", help="run one agent's process (the world must be reachable)",
        description="Run agent I of a run: fetch the configuration from the world, answer "
                    "its views with actions until the run ends.",
    )
    parser.add_argument("--id", type=int, required=True, metavar="I", help="agent id, 0 to N-1")
    parser.add_argument("--run", metavar="ID", help="run id (default: the only live run)")
    parser.add_argument("--wait", type=float, default=30.0, metavar="S",
                        help="seconds to wait for the world to answer (default 30)")
    parser.add_argument("--world-timeout", type=float, default=60.0, metavar="S",
                        help="exit after the world has been gone this long (default 60)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seeds this agent's fault injection with the run's seed (default 0)")
    add_fault_options(parser, with_schedule=False)
    add_zenoh_options(parser, role="client")


def run(args: argparse.Namespace) -> int:
    import sys

    from swarm.errors import UsageError
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.runtime.agent import Agent, fetch_config, find_run
    from swarm.runtime.lifeline import parent_gone
    from swarm.signals import StopRequest

    if args.id < 0:
        raise UsageError(f"--id must be 0 or more, got {args.id}")
    for name in ("wait", "world_timeout"):
        if not getattr(args, name) > 0:
            raise UsageError(f"--{name.replace('_', '-')} must be a positive number of seconds")
    if args.run is not None:
        from swarm.net.keys import check_run_id

        try:
            check_run_id(args.run)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    from swarm.commands.world import faults_from_args

    faults = faults_from_args(args)
    conf = build_config(ZenohOptions.from_args(args), role="client")
    with StopRequest() as stop:
        with open_session(conf, f"swarm agent {args.id}") as session:
            run_id = args.run or find_run(session, args.wait)
            config = fetch_config(session, run_id, args.wait)
            agent = Agent(session, config, args.id, stop=stop, world_timeout=args.world_timeout,
                          parent_gone=parent_gone, faults=faults, seed=args.seed)
            why = agent.run()
    if why == "world gone":
        print(f"swarm agent {args.id}: the world of run {run_id} has been gone for "
              f"{args.world_timeout:g} s; exiting", file=sys.stderr)
        return 1
    return 0 if why in ("ended", "parent gone") else stop.exit_status

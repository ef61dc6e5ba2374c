"""``swarm agent --id I``: one agent's process.

    swarm agent --id 3                                  # the one live run, router on loopback
    swarm agent --run RUN_ID --id 3 --connect tcp/10.0.0.5:7447
    swarm agent --ids 0-9 --zenoh-config secure/agent-{id}.json5   # ten processes, one per id

It finds the run (``--run``, or the only live one), fetches the configuration from the
world, answers the world's views until the run ends, and exits 0. It imports neither torch
nor rich (docs/protocol.md). With ``--ids A-B`` this process opens no session: it starts
one ``swarm agent --id I`` process per id (``{id}`` in ``--zenoh-config`` becomes the id),
passes Ctrl-C and SIGTERM on to them, and exits when all have, 0 if all did.
"""

from __future__ import annotations

import argparse

from swarm.options import add_fault_options
from swarm.net.config import add_zenoh_options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "agent", help="run one agent's process (the world must be reachable)",
        description="Run agent I of a run: fetch the configuration from the world, answer "
                    "its views with actions until the run ends.",
    )
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--id", type=_agent_id, metavar="I", help="agent id, 0 to N-1")
    which.add_argument("--ids", metavar="A-B", help="agents A to B, one process each (a host's share "
                                                    "of the run); {id} in --zenoh-config is each id")
    parser.add_argument("--run", metavar="ID", help="run id (default: the only live run)")
    parser.add_argument("--force", action="store_true",
                        help="with --ids: start more agent processes than this machine can take "
                             "(the ceiling from its memory and process limits: docs/runtime.md)")
    parser.add_argument("--wait", type=float, default=30.0, metavar="S",
                        help="seconds to wait for the world to answer (default 30)")
    parser.add_argument("--world-timeout", type=float, default=60.0, metavar="S",
                        help="exit after the world has been gone this long (default 60)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seeds this agent's fault injection with the run's seed (default 0)")
    parser.add_argument("--echo", action="store_true",
                        help="answer every view with a brake at once, deciding nothing: the floor of "
                             "what an agent process costs (scripts/bench_runtime.py, docs/runtime.md)")
    add_fault_options(parser, with_schedule=False)
    add_zenoh_options(parser, role="client")


def run(args: argparse.Namespace) -> int:
    import sys

    from swarm.errors import UsageError
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.runtime.agent import Agent, Stopped, fetch_config, find_run
    from swarm.runtime.lifeline import parent_gone
    from swarm.signals import StopRequest

    if args.id is not None and args.id < 0:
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
    from swarm.options import link_faults_from_args

    faults = link_faults_from_args(args)
    if args.ids is not None:
        return _run_many(args)
    conf = build_config(ZenohOptions.from_args(args), role="client")
    with StopRequest() as stop:
        with open_session(conf, f"swarm agent {args.id}", args.connect_wait) as session:
            try:
                run_id = args.run or find_run(session, args.wait, stop=stop)
                config = fetch_config(session, run_id, args.wait, stop=stop)
            except Stopped:
                return stop.exit_status
            agent = Agent(session, config, args.id, stop=stop, world_timeout=args.world_timeout,
                          parent_gone=parent_gone, faults=faults, seed=args.seed, echo=args.echo)
            why = agent.run()
    if why == "world gone":
        print(f"swarm agent {args.id}: the world of run {run_id} has been gone for "
              f"{args.world_timeout:g} s; exiting", file=sys.stderr)
        return 1
    return 0 if why in ("ended", "parent gone") else stop.exit_status


def _agent_id(text: str) -> int:
    """``--id``: an agent id as a key spells it (swarm.net.keys.parse_agent_id)."""
    from swarm.net.keys import parse_agent_id

    agent = parse_agent_id(text)
    if agent is None:
        raise argparse.ArgumentTypeError(f"{text!r} is not an agent id: write it in ASCII digits "
                                         "without a sign or leading zeros, e.g. --id 3")
    return agent


def _id_range(text: str) -> range:
    from swarm.errors import UsageError
    from swarm.net.keys import parse_agent_id

    first, dash, last = text.partition("-")
    last = last if dash else first  # "7" is the range 7-7
    a, b = parse_agent_id(first), parse_agent_id(last)
    if a is None or b is None or a > b:
        raise UsageError(f"--ids {text!r}: write A-B with 0 <= A <= B in ASCII digits, e.g. --ids 0-9")
    return range(a, b + 1)


def _run_many(args: argparse.Namespace) -> int:
    """One ``swarm agent --id I`` child per id of ``--ids``, supervised: signals passed on
    once, every child reaped. Children get their own session (Ctrl-C reaches this process
    alone) and stop by themselves should this one die (swarm.runtime.lifeline)."""
    import signal
    import subprocess
    import sys
    import time

    from swarm.net.config import ZenohOptions, option_argv
    from swarm.runtime.lifeline import child_environment
    from swarm.signals import StopRequest

    from pathlib import Path

    from swarm.errors import UsageError

    ids = _id_range(args.ids)
    from swarm.limits import check_agents

    check_agents("agent", len(ids), args.force, what=f"--ids {args.ids}: agents")  # one process each
    if args.zenoh_config is not None:
        files = [Path(str(args.zenoh_config).replace("{id}", str(i))) for i in ids]
        missing = [f for f in files if not f.is_file()]
        if missing:
            raise UsageError(f"--zenoh-config: {len(missing)} of the {len(ids)} agents' files are missing "
                             f"(first: {missing[0]}); write {{id}} where the id goes, e.g. agent-{{id}}.json5")
    # Each child is `swarm agent --id I` with this command's own options.
    common = ["--wait", str(args.wait), "--world-timeout", str(args.world_timeout), "--seed", str(args.seed),
              *(["--run", args.run] if args.run else []), *(["--echo"] if args.echo else [])]
    for flag in ("latency", "jitter", "drop"):
        if getattr(args, flag) is not None:
            common += [f"--{flag}", str(getattr(args, flag))]
    zenoh_argv = option_argv(ZenohOptions.from_args(args))
    children: dict[int, subprocess.Popen] = {}
    with StopRequest() as stop:
        try:
            for i in ids:
                argv = [sys.executable, "-m", "swarm", "agent", "--id", str(i), *common,
                        *(a.replace("{id}", str(i)) for a in zenoh_argv)]
                children[i] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, env=child_environment(),
                                               start_new_session=True)
            while not stop.requested and any(c.poll() is None for c in children.values()):
                time.sleep(0.2)
        finally:
            # The signal once (an agent stops at its next tick), again after 2 s (one still
            # looking for its run takes the second as Ctrl-C pressed twice), SIGKILL after 5 s.
            for grace in (2.0, 3.0, None):
                for c in children.values():
                    if c.poll() is not None:
                        continue
                    if grace:
                        c.send_signal(stop.signal or signal.SIGTERM)
                    else:
                        c.kill()
                deadline = time.monotonic() + (grace or 0.0)
                while any(c.poll() is None for c in children.values()) and time.monotonic() < deadline:
                    time.sleep(0.05)
            for c in children.values():
                c.wait()
    failed = {i: c.returncode for i, c in children.items() if c.returncode != 0}
    if failed and not stop.requested:
        print(f"swarm agent --ids {args.ids}: {len(failed)} of {len(ids)} agents failed (id: status "
              f"{', '.join(f'{i}: {s}' for i, s in failed.items())})", file=sys.stderr)
        return 1
    return stop.exit_status

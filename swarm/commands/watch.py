"""``swarm watch``: the dashboard of a run that is already going, from any terminal or host.

    swarm watch                                   # the newest run `swarm launch` serves here
    swarm watch --run RUN_ID --connect tcp/10.0.0.5:7447
    swarm watch --headless                        # JSON lines instead of the dashboard
    swarm watch --foxglove 8765                   # and serve it to Foxglove (docs/foxglove.md)

Without --connect, --listen, --mode or --zenoh-config it looks in this machine's registry
of launched runs (swarm.runtime.run_registry): the newest live one, or the one --run names,
with its router's endpoint (and the observer's credentials of a --secure run); else the
router at tcp/127.0.0.1:7447 and the only live run there. It attaches read-only (it
subscribes, it never publishes), waits up to --connect-wait seconds for the run's world to
be seen (then exit 1, saying which runs are live there), keeps waiting when the world goes
away later (a world restarted with the same run id is picked up again), and when the run
ends shows the summary and exits 0 (for a run of this machine's registry also when the run
ended just as it attached, before its summary message could reach it: from summary.json). ``q`` or Ctrl-C leave the watcher without touching the
run."""

from __future__ import annotations

import argparse

from swarm.net.config import add_zenoh_options
from swarm.viewer.live import add_foxglove_option


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "watch", help="show the dashboard of a run that is already going",
        description="Attach the live dashboard to a running run (read-only).",
    )
    parser.add_argument("--run", metavar="ID", help="run id (default: the only live run)")
    parser.add_argument("--headless", action="store_true",
                        help="no dashboard: one JSON object of metrics per line on stdout")
    add_foxglove_option(parser)
    add_zenoh_options(parser, role="client")


def run(args: argparse.Namespace) -> int:
    import sys
    import time
    from dataclasses import replace

    from swarm.errors import RunError, UsageError
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.net.keys import check_run_id
    from swarm.net.world_session import EndWatch
    from swarm.runtime.observer import Display, RunFeed
    from swarm.runtime.terminal_keys import KeyReader
    from swarm.signals import StopRequest
    from swarm.viewer.live import closing, open_viewer

    if args.run is not None:
        try:
            check_run_id(args.run)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    options = ZenohOptions.from_args(args)
    registered = None
    if not (options.connect or options.listen or options.mode or options.config_file):
        from swarm.runtime.run_registry import find

        registered = find(args.run)  # a run `swarm launch` serves on this machine
        if registered is not None:
            options = replace(options, connect=(registered.endpoint,),
                              config_file=registered.zenoh_config)
    conf = build_config(options, role="client")
    display = Display(args.headless)
    viewer = open_viewer(args.foxglove, "swarm watch")
    with StopRequest() as stop, open_session(conf, "swarm watch", args.connect_wait) as session, \
            KeyReader(enabled=not display.headless) as keys_pressed, closing(viewer):
        with display:
            run_id = args.run or (registered.run_id if registered is not None else None)
            run_id = _find_run(session, run_id, args.connect_wait, _endpoints(conf),
                               display, stop, keys_pressed)
            if run_id is None:
                return 0
            # A summary is the end once the world has gone (a client could publish one).
            end = EndWatch(session, run_id, time.monotonic)
            # A run of this machine: its summary.json says it ended even when its summary
            # message came before this watcher's subscription did (attached at the very end).
            run_dir = registered.run_dir if registered is not None and registered.run_id == run_id else None
            world_seen, looked = False, -float("inf")
            with RunFeed(session, run_id, ticks=viewer is not None) as feed:
                while True:
                    update = feed.poll(0.25)
                    if update.world_alive is not None:
                        world_seen = update.world_alive
                    if (run_dir is not None and end.pending is None and not world_seen
                            and time.monotonic() - looked >= 1.0):
                        looked = time.monotonic()
                        ended = _summary_on_disk(run_dir, run_id)
                        if ended is not None:
                            end.summary_came(ended)
                    display.show(update.snapshot)
                    if viewer is not None:
                        viewer.show(update)
                    if update.world_alive is False and not display.headless:
                        print("swarm watch: the world went away; waiting for it to come back",
                              file=sys.stderr)
                    if update.summary is not None and update.summary.get("run_id") == run_id:
                        end.summary_came(update.summary, replace=True)
                    if end.check() == "ended":
                        break
                    if stop.requested or "q" in keys_pressed.read():
                        return 0
        if viewer is not None:
            viewer.end(end.pending)
        display.end(end.pending)
    return 0


def _summary_on_disk(run_dir: str, run_id: str) -> dict | None:
    """The summary.json of run ``run_id`` in ``run_dir``, once the run has written it."""
    from swarm.rundir import read_summary

    try:
        summary = read_summary(run_dir)
    except (OSError, ValueError):  # being written, or not a summary: look again later
        return None
    return summary if isinstance(summary, dict) and summary.get("run_id") == run_id else None


def _endpoints(conf) -> list[str]:
    import json

    found = json.loads(conf.get_json("connect/endpoints"))
    return [str(e) for e in found] if isinstance(found, list) and found else ["the configured router"]


def _find_run(session, run_id, wait, endpoints, display, stop, keys_pressed) -> str | None:
    """The run to watch: ``run_id`` once its world is seen, or the only live run; None if
    the user left meanwhile. :class:`RunError` when it is not seen within ``wait`` [s]."""
    import time

    from swarm.errors import RunError
    from swarm.runtime.observer import live_runs

    deadline = time.monotonic() + wait
    while True:
        runs = live_runs(session)
        if run_id is not None and run_id in runs:
            return run_id
        if run_id is None and len(runs) > 1:
            raise RunError(f"{len(runs)} runs are live ({', '.join(runs)}); pick one with --run ID")
        if run_id is None and runs:
            return runs[0]
        if time.monotonic() >= deadline:
            there = f"live there: {', '.join(runs)}" if runs else "no run is live there"
            wanted = f"run {run_id} is not live" if run_id else "no run is live"
            raise RunError(f"{wanted} at {', '.join(endpoints)} after {wait:g} s (--connect-wait)"
                           f"{'; ' + there if run_id else ''}; start it with `swarm launch`, or "
                           "pass --connect ENDPOINT (`swarm launch` prints it: \"watch with: ...\")")
        display.show(None)
        if stop.requested or "q" in keys_pressed.read():
            return None
        time.sleep(0.2)

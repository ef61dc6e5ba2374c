"""``swarm watch``: the dashboard of a run that is already going, from any terminal or host.

    swarm watch                                   # the one live run, router on loopback
    swarm watch --run RUN_ID --connect tcp/10.0.0.5:7447
    swarm watch --headless                        # JSON lines instead of the dashboard
    swarm watch --foxglove 8765                   # and serve it to Foxglove (docs/foxglove.md)

It attaches read-only (it subscribes, it never publishes), waits for a run when none is
live yet, keeps waiting when the world goes away (a world restarted with the same run id
is picked up again), and when the run ends shows the summary and exits 0. ``q`` or Ctrl-C
leave the watcher without touching the run.
"""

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

    from swarm.errors import RunError, UsageError
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.net.keys import check_run_id
    from swarm.net.world_session import EndWatch
    from swarm.runtime.observer import Display, RunFeed, live_runs
    from swarm.runtime.terminal_keys import KeyReader
    from swarm.signals import StopRequest
    from swarm.viewer.live import closing, open_viewer

    if args.run is not None:
        try:
            check_run_id(args.run)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    conf = build_config(ZenohOptions.from_args(args), role="client")
    display = Display(args.headless)
    viewer = open_viewer(args.foxglove, "swarm watch")
    with StopRequest() as stop, open_session(conf, "swarm watch", args.connect_wait) as session, \
            KeyReader(enabled=not display.headless) as keys_pressed, closing(viewer):
        run_id = args.run
        with display:
            while run_id is None:  # find the run: the only live one
                runs = live_runs(session)
                if len(runs) > 1:
                    raise RunError(f"{len(runs)} runs are live ({', '.join(runs)}); pick one with --run ID")
                if runs:
                    run_id = runs[0]
                    break
                display.show(None)
                if stop.requested or "q" in keys_pressed.read():
                    return 0
                time.sleep(0.5)
            # A summary is the end once the world has gone (a client could publish one).
            end = EndWatch(session, run_id, time.monotonic)
            with RunFeed(session, run_id, ticks=viewer is not None) as feed:
                while True:
                    update = feed.poll(0.25)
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


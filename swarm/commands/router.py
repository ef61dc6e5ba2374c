"""``swarm router``: a Zenoh router (a zenoh-python session in router mode; no zenohd).

    swarm router                                   # listens on tcp/127.0.0.1:7447
    swarm router --listen tcp/0.0.0.0:7447         # reachable from other hosts
    swarm router --listen tcp/0.0.0.0:7447 --connect tcp/10.0.0.2:7447   # meshed with another

Runs until Ctrl-C or SIGTERM (exit status 0 then).
"""

from __future__ import annotations

import argparse

from swarm.net.config import add_zenoh_options


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "router", help="run a Zenoh router for the world and the agents to meet at",
        description="Run a Zenoh router (a zenoh-python session in router mode) until Ctrl-C.",
    )
    add_zenoh_options(parser, role="router")


def run(args: argparse.Namespace) -> int:
    from swarm.net.config import ZenohOptions, build_config, open_session
    from swarm.runtime.router import serve
    from swarm.signals import StopRequest

    conf = build_config(ZenohOptions.from_args(args), role="router")
    with StopRequest() as stop:
        with open_session(conf, "swarm router") as session:
            serve(session, stop=stop)
    return 0

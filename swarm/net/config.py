"""The Zenoh configuration of every swarm part, and the options that set it.

Layered as the zenoh-python examples do:

1. without ``--zenoh-config``: swarm's defaults, a ``client`` (``router`` for
   ``swarm router``) with multicast scouting and shared memory off, connected to
   (listening on) ``tcp/127.0.0.1:7447``;
2. with ``--zenoh-config FILE`` (json5): the file is the configuration, nothing of step 1
   is added;
3. then ``--mode``, ``--connect`` and ``--listen`` (each may repeat) replace what the steps
   before set.

So ``swarm agent --connect tcp/10.0.0.5:7447`` works across hosts, and anything else Zenoh
offers (TLS, authentication, access control, shared memory) comes in through a file.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.errors import UsageError

DEFAULT_PORT = 7447  # Zenoh's own default router port
CONNECT_WAIT = 10.0  # [s] how long a client keeps trying to reach its router by default
RETRY_PERIOD = 0.2  # [s] between two attempts
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
MODES = ("client", "peer", "router")


@dataclass(frozen=True)
class ZenohOptions:
    """What the command line said about the Zenoh session of one part."""

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    connect_wait: float = 0.0  #: [s] how long a client retries reaching its router

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "ZenohOptions":
        return cls(args.mode, tuple(args.connect or ()), tuple(args.listen or ()), args.zenoh_config,
                   getattr(args, "connect_wait", 0.0))


def add_zenoh_options(parser: argparse.ArgumentParser, *, role: str) -> None:
    """``--mode``, ``--connect``, ``--listen`` and ``--zenoh-config`` for a part; ``role`` is
    "router" or "client" (the default mode)."""
    group = parser.add_argument_group("zenoh")
    where = "listen on" if role == "router" else "connect to"
    group.add_argument("--mode", choices=MODES, metavar="MODE",
                       help=f"zenoh session mode: client, peer or router (default {role})")
    group.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help="endpoint to connect to, e.g. tcp/10.0.0.5:7447; may repeat "
                            f"(default: {DEFAULT_ENDPOINT if role != 'router' else 'none'})")
    group.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help="endpoint to listen on; may repeat "
                            f"(default: {DEFAULT_ENDPOINT if role == 'router' else 'none'})")
    group.add_argument("--zenoh-config", type=Path, metavar="FILE",
                       help=f"a json5 Zenoh configuration; replaces swarm's defaults (a {role} "
                            f"with multicast scouting off that {where} {DEFAULT_ENDPOINT}); "
                            "--mode, --connect and --listen still apply on top")
    if role != "router":
        group.add_argument("--connect-wait", type=_wait_seconds, default=CONNECT_WAIT, metavar="SECONDS",
                           help="a client that finds no router keeps trying this long, so the parts "
                                f"may start in any order (default {CONNECT_WAIT:g}; 0: fail at once)")


def _wait_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: give a finite number of seconds >= 0")
    return value


def _check_endpoint(endpoint: str) -> str:
    proto, sep, address = endpoint.partition("/")
    if not sep or not proto or not address:
        raise UsageError(f"endpoint {endpoint!r} is not PROTOCOL/ADDRESS; write e.g. "
                         f"{DEFAULT_ENDPOINT}")
    return endpoint


def build_config(options: ZenohOptions, *, role: str) -> Any:
    """The ``zenoh.Config`` for ``options``; ``role`` "router" or "client" picks the
    defaults. A bad file or endpoint is a :class:`UsageError`."""
    import zenoh

    if options.config_file is not None:
        path = Path(options.config_file)
        if not path.is_file():
            raise UsageError(f"--zenoh-config {path}: no such file; pass a json5 Zenoh config")
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own ZError with the parser's message
            raise UsageError(f"--zenoh-config {path} is not a valid Zenoh config: {exc}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("router" if role == "router" else "client"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        # Messages here are small; Zenoh's shared-memory pool (16 MiB mapped into every
        # process) would cost each agent more resident memory than everything else it holds.
        conf.insert_json5("transport/shared_memory/enabled", "false")
        key = "listen/endpoints" if role == "router" else "connect/endpoints"
        conf.insert_json5(key, json.dumps([DEFAULT_ENDPOINT]))
    if options.mode is not None:
        conf.insert_json5("mode", json.dumps(options.mode))
    if options.connect:
        conf.insert_json5("connect/endpoints", json.dumps([_check_endpoint(e) for e in options.connect]))
    if options.listen:
        conf.insert_json5("listen/endpoints", json.dumps([_check_endpoint(e) for e in options.listen]))
    return conf


def option_argv(options: ZenohOptions) -> list[str]:
    """The command-line flags that reproduce ``options`` (for the parts ``launch`` starts)."""
    argv: list[str] = []
    if options.mode is not None:
        argv += ["--mode", options.mode]
    for endpoint in options.connect:
        argv += ["--connect", endpoint]
    for endpoint in options.listen:
        argv += ["--listen", endpoint]
    if options.config_file is not None:
        argv += ["--zenoh-config", str(options.config_file)]
    if options.connect_wait != CONNECT_WAIT:
        argv += ["--connect-wait", repr(options.connect_wait)]
    return argv


def open_session(conf: Any, what: str, wait: float = 0.0) -> Any:
    """``zenoh.open(conf)``, with a :class:`swarm.errors.RunError` that says what to check
    when it fails. A client that finds no router tries again for up to ``wait`` [s] (saying
    so once on stderr), so that parts started together need not wait for the router."""
    import sys
    import time

    import zenoh

    from swarm.errors import RunError

    client = "client" in conf.get_json("mode")
    endpoints = conf.get_json("connect/endpoints") if client else conf.get_json("listen/endpoints")
    deadline = time.monotonic() + wait
    told = False
    while True:
        try:
            return zenoh.open(conf)
        except Exception as exc:
            reason = str(exc).split(" at /")[0].strip()  # drop the Rust source location
            if client and time.monotonic() + RETRY_PERIOD < deadline:
                if not told:
                    print(f"{what}: no router at {endpoints} yet ({reason}); trying again for up to "
                          f"{wait:g} s", file=sys.stderr, flush=True)
                    told = True
                time.sleep(RETRY_PERIOD)
                continue
            waited = f" (tried for {wait:g} s)" if client and wait > 0 else ""
            raise RunError(f"{what} could not open its Zenoh session ({reason}){waited}; endpoints "
                           f"{endpoints}: is `swarm router` running there, and is the port free?") from None

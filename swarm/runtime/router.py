"""The router: a zenoh-python session in router mode (no zenohd needed).

Clients (the world, the agents, the dashboard) connect to it; routers on several hosts
connect to each other (``--connect``) to form one network (deploy/README.md).
"""

from __future__ import annotations

import sys
import time
from typing import Any, Callable, TextIO

from swarm.runtime.lifeline import parent_gone as _parent_gone


def serve(session: Any, *, stop: Any, parent_gone: Callable[[], bool] = _parent_gone,
          stream: TextIO | None = None, poll: float = 0.2) -> str:
    """Keep the router ``session`` up until ``stop`` is requested or the launcher is gone;
    returns which."""
    stream = stream if stream is not None else sys.stdout
    info = session.info
    print(f"swarm router: up, zenoh id {info.zid()}", file=stream, flush=True)
    while True:
        if stop.requested:
            return "stopped"
        if parent_gone():
            return "parent gone"
        time.sleep(poll)

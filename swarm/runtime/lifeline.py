"""A part started by ``swarm launch`` stops when its launcher is gone.

``launch`` starts every part in a session of its own (so that it, not the terminal,
decides the order of shutdown on Ctrl-C) and sets ``SWARM_PARENT_PID`` in their
environment; should ``launch`` itself die (even by SIGKILL), each part sees its parent
change and stops by itself, so no process is left behind.
"""

from __future__ import annotations

import functools
import os

ENV = "SWARM_PARENT_PID"


def child_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a part this process starts."""
    out = dict(os.environ if env is None else env)
    out[ENV] = str(os.getpid())
    return out


def parent_gone() -> bool:
    """True when this process was started by a launcher that is no longer its parent (an
    agent asks every time it wakes: the launcher's pid is read from the environment once)."""
    expected = _expected_parent()
    return expected is not None and os.getppid() != expected


@functools.cache
def _expected_parent() -> int | None:
    value = os.environ.get(ENV)
    if value is None:
        return None
    return int(value) if value.isascii() and value.isdigit() else -1  # no such parent: gone

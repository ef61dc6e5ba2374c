"""Starting and stopping the parts of a run on this machine (``swarm launch``).

:class:`Launcher` starts the router, the world and the agents as subprocesses (plain
fork-and-exec of ``python -m swarm ...``; nothing is forked after a Zenoh session is open),
each in a session of its own and with its output in ``<run dir>/logs/``, so the terminal's
Ctrl-C reaches the launcher alone and the launcher decides the order of shutdown:

* the world first (SIGINT: it ends the run as "interrupted" and writes the run directory),
* then the agents and the router (SIGTERM, then SIGKILL for any that lingers),

within :data:`STOP_GRACE` seconds in all. Should the launcher itself die, every part sees
its parent change (:mod:`swarm.runtime.lifeline`) and stops by itself.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from swarm.errors import RunError
from swarm.runtime.lifeline import child_environment

STOP_GRACE = 4.0  # [s] from the stop request to the last child gone
ROUTER_START_TIMEOUT = 15.0  # [s]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def port_open(host: str, port: int, timeout: float = 0.2) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


@dataclass
class Child:
    """One part: its name (``router``, ``world``, ``agent-3``), process and log file."""

    name: str
    process: subprocess.Popen
    log_path: Path
    log: IO[bytes] = field(repr=False)

    @property
    def returncode(self) -> int | None:
        return self.process.poll()

    def tail(self, lines: int = 5) -> str:
        """The last ``lines`` lines of its log (what it said before it failed)."""
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class Launcher:
    """Starts parts, watches them and stops them all; a context manager that leaves no
    process behind however the block ends."""

    def __init__(self, log_dir: Path, *, python: str = sys.executable,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.python = python
        self.clock = clock
        self.children: dict[str, Child] = {}

    def start(self, name: str, argv: Sequence[str]) -> Child:
        """Start ``python -m swarm <argv>`` as part ``name``."""
        log_path = self.log_dir / f"{name}.log"
        log = open(log_path, "ab")  # noqa: SIM115 -- closed in stop_all()
        env = child_environment()
        env.setdefault("PYTHONUNBUFFERED", "1")
        try:
            process = subprocess.Popen(
                [self.python, "-m", "swarm", *argv], stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT, env=env, start_new_session=True, close_fds=True,
            )
        except OSError as exc:
            log.close()
            raise RunError(f"cannot start {name}: {exc}") from None
        child = Child(name, process, log_path, log)
        self.children[name] = child
        return child

    def start_router(self, port: int, host: str = "127.0.0.1", argv: Sequence[str] = ()) -> str:
        """Start the router on ``tcp/<host>:<port>`` (``argv``: more flags, such as its
        ``--zenoh-config``) and wait until it accepts connections; returns the endpoint."""
        endpoint = f"tcp/{host}:{port}"
        router = self.start("router", ["router", *argv, "--listen", endpoint])
        deadline = self.clock() + ROUTER_START_TIMEOUT
        while not port_open(host, port):
            if router.returncode is not None:
                raise RunError(f"the router exited ({router.returncode}) before it listened on "
                               f"{endpoint}:\n{router.tail()}")
            if self.clock() > deadline:
                raise RunError(f"the router did not listen on {endpoint} within "
                               f"{ROUTER_START_TIMEOUT:g} s; see {router.log_path}")
            time.sleep(0.05)
        return endpoint

    def exited(self, prefix: str = "") -> list[Child]:
        """Children (whose names start with ``prefix``) that have exited."""
        return [c for name, c in self.children.items()
                if name.startswith(prefix) and c.returncode is not None]

    def signal(self, name: str, signum: int) -> None:
        child = self.children.get(name)
        if child is not None and child.returncode is None:
            try:
                child.process.send_signal(signum)
            except ProcessLookupError:
                pass

    def wait(self, name: str, timeout: float) -> int | None:
        """Wait up to ``timeout`` [s] for ``name`` to exit; its status, None if still running."""
        try:
            return self.children[name].process.wait(timeout=max(timeout, 0.0))
        except subprocess.TimeoutExpired:
            return None

    def stop_all(self, grace: float = STOP_GRACE, first: Sequence[str] = ("world",)) -> None:
        """Stop everything: ``first`` with SIGINT (they write what they have), the rest with
        SIGTERM, then SIGKILL whatever is left after ``grace`` [s]."""
        deadline = self.clock() + grace
        for name in first:
            self.signal(name, signal.SIGINT)
        for name in first:
            if name in self.children:
                self.wait(name, (deadline - self.clock()) * 0.6)
        for name, child in self.children.items():
            if child.returncode is None:
                self.signal(name, signal.SIGTERM)
        for child in self.children.values():
            remaining = deadline - self.clock()
            try:
                child.process.wait(timeout=max(remaining, 0.0))
            except subprocess.TimeoutExpired:
                pass
        for child in self.children.values():
            if child.returncode is None:
                try:
                    os.killpg(child.process.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    child.process.kill()
                child.process.wait()
        for child in self.children.values():
            child.log.close()

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop_all()

"""Helpers for the tests of the networked runtime: processes, ports, a Zenoh client.

Every test that starts ``swarm launch`` (or the parts) uses :func:`launched` or
:func:`part`, which kill and reap what they started, and :func:`descendants` /
:func:`alive` to check that nothing is left behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from cli_support import swarm_command, swarm_env

TIMEOUT = 120  # [s]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def descendants(pid: int) -> set[int]:
    """Every process whose parent chain leads to ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                parents[int(entry)] = int(fields[1])
            except (OSError, IndexError, ValueError):
                pass
    out, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - out
        out |= frontier
    return out


def alive(pids: set[int]) -> set[int]:
    """Those of ``pids`` that still run (zombies count as gone)."""
    out = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.add(pid)
    return out


def processes_with(text: str) -> set[int]:
    """Pids of live processes whose command line contains ``text``."""
    out = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    cmdline = f.read().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if text in cmdline and int(entry) != os.getpid():
                out.add(int(entry))
    return alive(out)


class Lines:
    """The stdout lines of a running process, read on a thread."""

    def __init__(self, stream) -> None:
        self.queue: queue.Queue = queue.Queue()
        self.all: list[str] = []
        self.thread = threading.Thread(target=self._pump, args=(stream,), daemon=True)
        self.thread.start()

    def _pump(self, stream) -> None:
        for line in stream:
            self.queue.put(line)
        self.queue.put(None)

    def wait_for(self, predicate, timeout: float = 60.0) -> dict | None:
        """The first JSON line for which ``predicate`` holds; None at the end of output."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("no matching line in time; got:\n" + "".join(self.all[-5:]))
            try:
                line = self.queue.get(timeout=remaining)
            except queue.Empty:
                continue
            if line is None:
                return None
            self.all.append(line)
            try:
                obj = json.loads(line)
            except ValueError:
                continue
            if predicate(obj):
                return obj


@contextlib.contextmanager
def launched(*args, cwd: Path) -> Iterator[tuple[subprocess.Popen, Lines]]:
    """``swarm ARGS`` in the background with its stdout lines; on leaving, it and every
    process it started are killed and reaped, whatever happened inside."""
    proc = subprocess.Popen(swarm_command(*args), cwd=cwd, env=swarm_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines = Lines(proc.stdout)
    seen: set[int] = set()
    try:
        yield proc, lines
    finally:
        seen |= descendants(proc.pid)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=TIMEOUT)
        for pid in alive(seen):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        proc.stdout.close()
        proc.stderr.close()


def wait_gone(pids: set[int], timeout: float) -> set[int]:
    """Wait up to ``timeout`` [s] for ``pids`` to end; those still alive."""
    deadline = time.monotonic() + timeout
    while alive(pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return alive(pids)


def _established_to(port: int) -> set[int]:
    """Socket inodes of the established TCP connections (IPv4 and IPv6) to ``port``."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            fields = row.split()
            # local address, remote address (hex host:port), state (01: ESTABLISHED), ..., inode
            if int(fields[2].rsplit(":", 1)[1], 16) == port and fields[3] == "01":
                out.add(int(fields[9]))
    return out


def wait_connected(pid: int, port: int, timeout: float = TIMEOUT) -> None:
    """Wait until process ``pid`` holds an established TCP connection to ``port`` on this
    host (a part that has reached its router: it is past its start-up); TimeoutError if it
    does not within ``timeout`` [s] or ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not alive({pid}):
            raise TimeoutError(f"process {pid} ended before it connected to port {port}")
        sockets = set()
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if target.startswith("socket:["):
                        sockets.add(int(target[8:-1]))
        if sockets & _established_to(port):
            return
        time.sleep(0.05)
    raise TimeoutError(f"process {pid} did not connect to port {port} within {timeout} s")


def zenoh_client(port: int, timeout: float = 20.0):
    """A Zenoh client session to the router on ``port`` (use it with ``with``), once the
    router listens."""
    import zenoh

    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                break
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no router on port {port} after {timeout} s") from None
            time.sleep(0.05)

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(conf)

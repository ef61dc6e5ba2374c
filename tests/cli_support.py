"""Helpers for the tests that run ``swarm`` as a user would: a real subprocess, started
with ``python -m swarm`` and the repository on PYTHONPATH, always cleaned up."""

from __future__ import annotations

import contextlib
import os
import queue
import subprocess
import sys
import threading
from pathlib import Path
from typing import Iterator

import numpy as np

REPO = Path(__file__).resolve().parents[1]
TIMEOUT = 120  # [s] wall time allowed to one command; the tests use runs of a few seconds


def swarm_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("FORCE_COLOR", None)
    env.pop("FORCE_TERMINAL", None)
    return env


def swarm_command(*args: str | os.PathLike) -> list[str]:
    return [sys.executable, "-m", "swarm", *map(str, args)]


def run_swarm(*args: str | os.PathLike, cwd: Path, timeout: float = TIMEOUT
              ) -> subprocess.CompletedProcess:
    """Run ``swarm ARGS`` to its end (killed on timeout) and return its result."""
    return subprocess.run(swarm_command(*args), cwd=cwd, env=swarm_env(), capture_output=True,
                          text=True, timeout=timeout)


@contextlib.contextmanager
def started_swarm(*args: str | os.PathLike, cwd: Path) -> Iterator[subprocess.Popen]:
    """``swarm ARGS`` running in the background; killed and reaped on leaving, whatever
    happened inside."""
    proc = subprocess.Popen(swarm_command(*args), cwd=cwd, env=swarm_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=TIMEOUT)
        pump = getattr(proc, "_pump", None)
        if pump is not None:
            pump.join(timeout=TIMEOUT)
        proc.stdout.close()
        proc.stderr.close()


def random_policy(path: Path, seed: int = 0) -> Path:
    """A small random-weights policy saved at ``path`` (for rl-orca and rl runs)."""
    from rlorca.policy import Policy, num_params

    rng = np.random.default_rng(seed)
    policy = Policy.from_flat(0.3 * rng.standard_normal(num_params()),
                              obs_scale=np.array([3.0, 3.0, 1.0, 1.0, 3.0, 3.0, 1.0, 1.0]),
                              goal_clip=3.0, metadata={"made_by": "tests"})
    policy.save(path)
    return path


def read_line(proc: subprocess.Popen, timeout: float = 60.0) -> str:
    """The next line ``proc`` prints on stdout; fails the test rather than hang when none
    comes within ``timeout`` [s] of wall time."""
    lines = getattr(proc, "_lines", None)
    if lines is None:
        lines = proc._lines = queue.Queue()  # type: ignore[attr-defined]

        def pump() -> None:
            for line in proc.stdout:
                lines.put(line)
            lines.put("")

        proc._pump = threading.Thread(target=pump, daemon=True)  # type: ignore[attr-defined]
        proc._pump.start()
    try:
        line = lines.get(timeout=timeout)
    except queue.Empty:
        raise AssertionError(f"no output from {proc.args} within {timeout} s") from None
    assert line, f"{proc.args} ended (status {proc.poll()}) before printing a line"
    return line


def finish(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[str, str]:
    """Wait for ``proc`` to end; return the stdout not yet read by :func:`read_line`, and
    all of stderr."""
    proc.wait(timeout=timeout)
    stderr = proc.stderr.read()
    rest = []
    while True:
        line = read_line_or_end(proc, timeout)
        if not line:
            return "".join(rest), stderr
        rest.append(line)


def read_line_or_end(proc: subprocess.Popen, timeout: float) -> str:
    """Like :func:`read_line`, but "" at the end of stdout."""
    try:
        return read_line(proc, timeout)
    except AssertionError:
        if proc.poll() is None:
            raise
        return ""

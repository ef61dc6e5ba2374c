"""The dashboard in a real terminal: ``swarm launch`` and ``swarm watch`` on a pseudo
terminal (as a user's shell would run them), read back as text, stopped with Ctrl-C and
``q``; no process may be left."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import signal
import struct
import subprocess
import termios
import time

from cli_support import swarm_command, swarm_env
from runtime_support import alive, descendants, free_port, launched, processes_with, wait_gone

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07|\x1b[()][A-Z0-9]|\r")


class Terminal:
    """A process on a pseudo terminal of ``rows`` x ``cols``; :attr:`text` is everything it
    drew, without escape sequences."""

    def __init__(self, argv, cwd, rows=60, cols=110) -> None:
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
        env = swarm_env()
        env["TERM"] = "xterm-256color"
        env.pop("NO_COLOR", None)
        env.pop("COLUMNS", None)
        env.pop("LINES", None)
        # A session of its own whose controlling terminal is the pty, as a shell gives a job:
        # Ctrl-C typed on it becomes SIGINT.
        self.proc = subprocess.Popen(argv, cwd=cwd, env=env, stdin=slave, stdout=slave, stderr=slave,
                                     start_new_session=True,
                                     preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0))
        os.close(slave)
        self.raw = b""

    @property
    def text(self) -> str:
        return ANSI.sub("", self.raw.decode(errors="replace"))

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if ready:
                try:
                    self.raw += os.read(self.master, 65536)
                except OSError:
                    return

    def wait_for(self, pattern: str, timeout: float = 60.0) -> re.Match:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.2)
            match = re.search(pattern, self.text)
            if match:
                return match
        raise AssertionError(f"{pattern!r} never appeared; the screen ended with:\n{self.text[-3000:]}")

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit, reading its output meanwhile (a full pty would
        block its writes); its exit status."""
        end = time.monotonic() + timeout
        while self.proc.poll() is None:
            if time.monotonic() > end:
                raise AssertionError(f"still running after {timeout} s; the screen ended with:\n"
                                     f"{self.text[-2000:]}")
            self.pump(0.05)
        self.pump(0.2)
        return self.proc.returncode

    def press(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def close(self) -> None:
        kids = descendants(self.proc.pid)
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)
        for pid in alive(kids):
            os.kill(pid, signal.SIGKILL)
        os.close(self.master)


def test_launch_shows_the_dashboard_and_ctrl_c_leaves_nothing(tmp_path):
    term = Terminal(swarm_command("launch", "--scenario", "flower", "--agents", "6", "--max-time", "60",
                                  "--out", tmp_path / "run"), tmp_path)
    try:
        term.wait_for(r"flower · rl-orca · 6 agents · clock realtime · tick [1-9]")
        term.wait_for(r"collisions 0")
        for agent in range(6):
            term.wait_for(rf"\n│ +{agent} ━.*(driving|arrived)")
        term.wait_for(r"─ arena ─")
        children = descendants(term.proc.pid)
        assert len(children) >= 8  # router, world and six agents
        term.press(b"\x03")  # Ctrl-C, through the terminal driver: SIGINT to the launcher
        assert term.wait(timeout=5) == 130
        assert wait_gone(children, 5) == set()
        term.pump(0.5)
        assert "interrupted" in term.text
    finally:
        term.close()


def test_watch_attaches_to_a_running_launch_and_q_leaves_it_running(tmp_path):
    port = free_port()
    # The watcher first: it waits for the router and the run (so it is attached while the
    # run goes, however slowly it starts on a busy machine).
    term = Terminal(swarm_command("watch", "--connect", f"tcp/127.0.0.1:{port}", "--connect-wait", "60"), tmp_path)
    try:
        with launched("launch", "--scenario", "flower", "--agents", "6", "--port", str(port),
                      "--headless", "--out", tmp_path / "run", cwd=tmp_path) as (launch, lines):
            term.wait_for(r"flower · rl-orca · 6 agents", timeout=120)
            term.wait_for(r"last update \d\.\d s ago")
            term.press(b"q")
            assert term.wait(timeout=30) == 0
            assert launch.poll() is None  # the watcher left; the run goes on
            # the run went on to its own end (whether all six get home in real time on a
            # loaded machine is the method's business, not the watcher's: not asserted)
            end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=120)
            assert launch.wait(timeout=10) == 0 and end["agents"] == 6 and end["stop_reason"]
    finally:
        term.close()


def test_watch_shows_the_summary_when_the_run_ends(tmp_path):
    port = free_port()
    term = Terminal(swarm_command("watch", "--connect", f"tcp/127.0.0.1:{port}", "--connect-wait", "0.5"), tmp_path)
    try:
        # The watcher is started first: it fails to connect (no router yet) and says so.
        assert term.wait(timeout=20) == 1
        term.pump(0.3)
        assert "is `swarm router` running there" in term.text
    finally:
        term.close()
    # Now it waits (for the router, then for the run) and follows the run to its end.
    term = Terminal(swarm_command("watch", "--connect", f"tcp/127.0.0.1:{port}", "--connect-wait", "60"), tmp_path)
    try:
        with launched("launch", "--scenario", "swap", "--agents", "3", "--port", str(port), "--headless",
                      "--out", tmp_path / "run", cwd=tmp_path) as (launch, lines):
            term.wait_for(r"arrived\s+3 / 3", timeout=120)
            term.wait_for(r"collisions\s+0")
            assert term.wait(timeout=30) == 0
            assert launch.wait(timeout=20) == 0
    finally:
        term.close()


def test_watch_survives_the_world_restarting_and_ends_with_the_summary(tmp_path):
    import json

    port = free_port()
    out = tmp_path / "run"
    # The watcher first (it waits for the router and then for the run), so that it is
    # attached long before the first world could end.
    with launched("watch", "--connect", f"tcp/127.0.0.1:{port}", "--connect-wait", "120", "--headless",
                  cwd=tmp_path) as (watch, seen), \
            launched("launch", "--scenario", "flower", "--agents", "6", "--restart", "--port", str(port),
                     "--headless", "--out", out, cwd=tmp_path) as (launch, lines):
        # The watcher shows the first world (past its first log flush, a simulated second)
        # before that world is killed, as a kill_world fault kills it.
        seen.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 30, timeout=120)
        (world,) = processes_with(f"world --run-dir {out.resolve()} ")
        os.kill(world, signal.SIGKILL)
        end = seen.wait_for(lambda m: m.get("type") == "summary", timeout=120)
        assert watch.wait(timeout=10) == 0
        assert launch.wait(timeout=20) == 0
    records = [json.loads(line) for line in seen.all if line.startswith("{")]
    resumed_at = end["runtime"]["resumed_at_tick"]
    assert resumed_at is not None
    # Watched across the restart: the first world's metrics, then the resumed world's
    # (which went back to its last logged tick and on), and nothing of the first after.
    worlds = [r["resumed_at_tick"] for r in records if r["type"] == "metrics"]
    assert worlds[0] is None and worlds[-1] == resumed_at
    assert worlds == sorted(worlds, key=lambda w: w is not None)
    assert max(r["tick"] for r in records if r["type"] == "metrics" and r["resumed_at_tick"] == resumed_at) \
        > resumed_at

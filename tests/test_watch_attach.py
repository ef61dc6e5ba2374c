"""`swarm watch` from another terminal finds the run `swarm launch` serves on this machine
with no flags (swarm.runtime.run_registry), as a user would try it: two tmux panes. And a
watcher asked for a run that does not exist says so within its --connect-wait."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import time

import pytest

from cli_support import run_swarm, swarm_command, swarm_env
from runtime_support import descendants, free_port, launched, processes_with

pytestmark = pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux")


class Tmux:
    """A private tmux server (its own socket) whose panes stay after their command ends."""

    def __init__(self, name: str, env: dict[str, str], directory) -> None:
        self.name, self.env, self.directory = name, env, directory
        self._status: dict[str, object] = {}
        self("new-session", "-d", "-s", "t", "-x", "130", "-y", "60", "sleep 600")
        self("set-option", "-g", "remain-on-exit", "on")

    def __call__(self, *args: str) -> str:
        done = subprocess.run(["tmux", "-L", self.name, "-f", "/dev/null", *args], env=self.env,
                              capture_output=True, text=True, timeout=30)
        if done.returncode != 0:  # say what tmux said: a bare CalledProcessError hides it
            raise AssertionError(f"tmux {args[0]} exited {done.returncode}: {done.stderr.strip()!r}; "
                                 f"tmux servers: {self._servers()}")
        return done.stdout

    def _servers(self) -> str:
        """The tmux processes alive now (what killed ours?)."""
        return ", ".join(str(pid) for pid in sorted(processes_with("tmux -L"))) or "none"

    def window(self, argv: list[str]) -> str:
        """A new window running ``argv`` with this server's environment; its pane id. The
        pane's shell writes the command's exit status to a file when it ends: tmux's own
        view of it is not to be trusted (tmux 3.3 marks a pane dead when its terminal
        closes, before it has reaped the process, and 1 loaded run in 6 left the process a
        zombie, unreaped and its pane alive, for 2 minutes)."""
        line = " ".join(f"{k}={shlex.quote(v)}" for k, v in self.env.items()
                        if k in ("PYTHONPATH", "PYTHONUNBUFFERED", "SWARM_RUNTIME_DIR", "PATH"))
        self._count = getattr(self, "_count", 0) + 1
        status = self.directory / f"status-{self._count}"
        pane = self("new-window", "-d", "-P", "-F", "#{pane_id}", "-t", "t:",  # "t:": the session, its next free index
                    f"env {line} {shlex.join(argv)}; echo $? > {shlex.quote(str(status))}").strip()
        self._status[pane] = status
        return pane

    def status(self, pane: str) -> tuple[bool, int | None]:
        """Whether the pane's command has ended, and its exit status (128 + N: signal N)."""
        try:
            text = self._status[pane].read_text()
        except FileNotFoundError:
            return False, None
        if not text.endswith("\n"):
            return False, None  # being written
        return True, int(text)

    def processes(self, pane: str) -> str:
        """The pane's process and every process under it, with their states (for a failure
        message)."""
        pid = int(self("display-message", "-p", "-t", pane, "#{pane_pid}").strip())
        out = []
        for p in sorted({pid} | descendants(pid)):
            try:
                with open(f"/proc/{p}/stat") as f:
                    state = f.read().rsplit(")", 1)[1].split()[0]
                with open(f"/proc/{p}/cmdline", "rb") as f:
                    cmdline = f.read().replace(b"\0", b" ").decode(errors="replace")[:150]
            except OSError:
                continue
            out.append(f"{p} {state} {cmdline}")
        return "\n".join(out) or f"{pid} gone"

    def text(self, pane: str) -> str:
        return self("capture-pane", "-p", "-J", "-S", "-", "-t", pane)

    def kill(self) -> None:
        subprocess.run(["tmux", "-L", self.name, "kill-server"], env=self.env, capture_output=True, timeout=30)


def _wait(predicate, timeout: float, what):
    """``predicate()`` once it is true; TimeoutError after ``timeout`` [s] saying ``what``
    (a string, or a function that describes what is seen then)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = predicate()
        if found:
            return found
        time.sleep(0.2)
    raise TimeoutError(what if isinstance(what, str) else what())


def _ticks(text: str) -> tuple[int, int]:
    """The last dashboard tick and the summary's ticks drawn in a pane."""
    header = [int(t) for t in re.findall(r"· tick (\d+) ·", text)]
    summary = [int(t) for t in re.findall(r"^\s*ticks\s+(\d+)\s*$", text, re.M)]
    assert header and summary, text
    return header[-1], summary[-1]


def test_plain_watch_in_another_pane_finds_the_launch_and_shows_the_same_tick(tmp_path):
    registry = tmp_path / "registry"
    env = {**swarm_env(), "SWARM_RUNTIME_DIR": str(registry)}
    out = tmp_path / "run"
    tmux = Tmux(f"swarm-test-{os.getpid()}", env, tmp_path)
    try:
        # lockstep at 5 ticks a second: about 50 ticks (10 s), long enough for a watcher to attach
        launch = tmux.window(swarm_command("launch", "--scenario", "swap", "--agents", "3", "--clock",
                                           "lockstep", "--max-rate", "5", "--out", str(out)))
        _wait(lambda: list(registry.glob("*.json")), 60, "launch registered no run")
        watch = tmux.window(swarm_command("watch"))
        _wait(lambda: tmux.status(launch)[0] and tmux.status(watch)[0], 120,
              lambda: "the panes did not end: " + "\n\n".join(
                  f"{name} {tmux.status(pane)}:\n{tmux.processes(pane)}\n{tmux.text(pane)[-3000:]}"
                  for name, pane in (("launch", launch), ("watch", watch))))
        assert tmux.status(launch) == (True, 0), tmux.text(launch)
        assert tmux.status(watch) == (True, 0), tmux.text(watch)
        launched_text, watched_text = tmux.text(launch), tmux.text(watch)
    finally:
        tmux.kill()
    assert "watch with: swarm watch --run " in launched_text
    summary = json.loads((out / "summary.json").read_text())
    # Both end on the run's own tick count in their summary table. The dashboard's last
    # header is the last metrics message each received: the world's final one may be lost
    # to congestion on a loaded machine (metrics are published with DROP), so it may be
    # a snapshot earlier, never later.
    (launch_header, launch_ticks), (watch_header, watch_ticks) = _ticks(launched_text), _ticks(watched_text)
    assert launch_ticks == watch_ticks == summary["ticks"]
    assert 0 < launch_header <= summary["ticks"] and 0 < watch_header <= summary["ticks"]
    assert "swap · rl-orca · 3 agents" in watched_text
    record = json.loads((out / "endpoint.json").read_text())
    assert record["run_id"] == summary["run_id"] and record["endpoint"].startswith("tcp/127.0.0.1:")
    assert not list(registry.glob("*.json"))  # launch removed its record
    assert not processes_with(str(out))


def test_watch_of_a_run_that_does_not_exist_fails_within_its_connect_wait(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with launched("router", "--listen", endpoint, cwd=tmp_path):
        started = time.monotonic()
        ran = run_swarm("watch", "--run", "NONEXISTENT", "--connect", endpoint, "--connect-wait", "3",
                        "--headless", cwd=tmp_path, timeout=60)
        took = time.monotonic() - started
    assert ran.returncode == 1, ran.stderr
    assert f"run NONEXISTENT is not live at {endpoint} after 3 s (--connect-wait)" in ran.stderr
    assert "no run is live there" in ran.stderr and "Traceback" not in ran.stderr
    assert took < 60


def test_a_stale_record_of_a_dead_launcher_is_not_a_live_run(tmp_path, monkeypatch):
    from swarm.runtime import run_registry

    monkeypatch.setenv(run_registry.REGISTRY_ENV, str(tmp_path / "registry"))
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    path = run_registry.register("old", "tcp/127.0.0.1:1", run_dir)
    record = json.loads(path.read_text())
    path.write_text(json.dumps({**record, "pid": dead.pid}))
    newer = run_registry.register("new", "tcp/127.0.0.1:2", run_dir)
    assert [e.run_id for e in run_registry.registered()] == ["new"]
    assert not path.exists()  # the stale record is cleaned away
    assert run_registry.find("old") is None and run_registry.find().endpoint == "tcp/127.0.0.1:2"
    run_registry.unregister(newer)
    assert run_registry.find() is None


def test_a_watcher_that_missed_the_summary_message_takes_the_run_directorys(tmp_path):
    from swarm.commands.watch import _summary_on_disk

    run_dir = tmp_path / "r"
    run_dir.mkdir()
    assert _summary_on_disk(str(run_dir), "mine") is None  # still running
    (run_dir / "summary.json").write_text('{"run_id": "mi')
    assert _summary_on_disk(str(run_dir), "mine") is None  # being written
    (run_dir / "summary.json").write_text(json.dumps({"run_id": "other", "ticks": 3}))
    assert _summary_on_disk(str(run_dir), "mine") is None
    (run_dir / "summary.json").write_text(json.dumps({"run_id": "mine", "ticks": 3}))
    assert _summary_on_disk(str(run_dir), "mine") == {"run_id": "mine", "ticks": 3}

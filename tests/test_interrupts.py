"""Ctrl-C at any moment ends a command with status 130 and a line, never a traceback: while
its modules load, mid-run, twice in a row, and while the process shuts down."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from cli_support import swarm_command, swarm_env
from runtime_support import processes_with


def test_ctrl_c_while_the_command_line_loads_is_one_line_and_130(tmp_path):
    code = ("import swarm.cli as cli\n"
            "def loading():\n"
            "    raise KeyboardInterrupt  # as a Ctrl-C that lands while the commands are imported\n"
            "cli.build_parser = loading\n"
            "cli.main()\n")
    ran = subprocess.run([sys.executable, "-c", code, "eval"], env=swarm_env(), capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    assert ran.returncode == 130
    assert ran.stderr == "swarm: interrupted\n"


def test_the_process_ends_with_the_command_s_status_whatever_its_threads_do(tmp_path):
    # A thread still running when the command returns (torch's, Zenoh's) does not hold the
    # process, nor does the interpreter's shutdown get a chance to turn a Ctrl-C into -2.
    code = ("import threading, time, swarm.cli as cli\n"
            "def command(argv):\n"
            "    threading.Thread(target=time.sleep, args=(600,)).start()\n"
            "    return 7\n"
            "cli._main = command\n"
            "cli.main()\n")
    started = time.monotonic()
    ran = subprocess.run([sys.executable, "-c", code], env=swarm_env(), capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    assert ran.returncode == 7 and ran.stderr == ""
    assert time.monotonic() - started < 60


@pytest.mark.parametrize("first, second", [(0.0, 0.05), (0.3, 0.01), (0.8, 0.2), (1.5, 0.3)])
def test_two_ctrl_c_in_a_row_stop_a_launch_with_130_and_no_traceback(tmp_path, first, second):
    out = tmp_path / "run"
    proc = subprocess.Popen(swarm_command("launch", "--scenario", "swap", "--agents", "3", "--headless",
                                          "--out", out),
                            env={**swarm_env(), "SWARM_RUNTIME_DIR": str(tmp_path / "registry")},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        assert "watch with: swarm watch" in proc.stderr.readline()  # launch's own code runs
        time.sleep(first)
        proc.send_signal(signal.SIGINT)
        time.sleep(second)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    deadline = time.monotonic() + 10  # the parts stop by themselves once their launcher is gone
    while processes_with(str(out)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not processes_with(str(out))

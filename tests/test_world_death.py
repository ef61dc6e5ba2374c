"""A world killed under `swarm launch` without --restart: the router and the agents stay up
and launch says how to resume it; `swarm world --resume` from another terminal then ends
the run, exactly as `swarm eval` ends it (docs/protocol.md, "Resume and restart")."""

from __future__ import annotations

import json
import subprocess
import threading
import time

import numpy as np

from cli_support import run_swarm, swarm_command, swarm_env
from runtime_support import free_port, processes_with


def test_a_world_killed_without_restart_is_resumed_by_hand_as_launch_says(tmp_path):
    scenario = ("--scenario", "flower", "--agents", "6")
    ran = run_swarm("eval", *scenario, "--headless", "--out", tmp_path / "eval", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    faults = tmp_path / "faults.toml"
    faults.write_text("[[fault]]\nat = 1.5\nkill_world = true\n")
    port = free_port()
    out = tmp_path / "run"
    launch = subprocess.Popen(swarm_command("launch", *scenario, "--clock", "lockstep", "--max-rate", "40",
                                            "--faults", faults, "--port", str(port), "--headless", "--out", out),
                              env={**swarm_env(), "SWARM_RUNTIME_DIR": str(tmp_path / "registry")},
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(launch.stderr.readline, "")), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 90
        while not any("Resume the run from another terminal" in line for line in lines):
            assert launch.poll() is None, "".join(lines)
            assert time.monotonic() < deadline, "".join(lines)
            time.sleep(0.1)
        said = "".join(lines)
        command = next(line.split() for line in lines if line.strip().startswith("swarm world --resume"))
        assert command == ["swarm", "world", "--resume", str(out), "--connect", f"tcp/127.0.0.1:{port}"], said
        resumed = run_swarm(*command[1:], "--headless", cwd=tmp_path, timeout=120)
        assert resumed.returncode == 0, resumed.stderr
        assert launch.wait(timeout=60) == 0, "".join(lines)
    finally:
        if launch.poll() is None:
            launch.kill()
        launch.wait(timeout=30)
        reader.join(timeout=10)
    ref = json.loads((tmp_path / "eval" / "summary.json").read_text())
    net = json.loads((out / "summary.json").read_text())
    assert net["runtime"]["resumed_at_tick"] is not None
    assert net["ticks"] == ref["ticks"] and net["arrival_times"] == ref["arrival_times"]
    np.testing.assert_allclose(net["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert not processes_with(str(out))

"""The networked runtime as a user runs it: ``swarm launch`` and the parts as subprocesses,
real Zenoh sessions on loopback, real signals. Every test checks that no process is left."""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from cli_support import run_swarm
from runtime_support import (
    descendants,
    free_port,
    launched,
    processes_with,
    wait_connected,
    wait_gone,
    zenoh_client,
)
from swarm.net.messages import SCHEMA_VERSION
from swarm.rundir import VOLATILE_FIELDS
from swarm.runlog import read_run_log


def _summary(run_dir):
    return json.loads((run_dir / "summary.json").read_text())


@pytest.mark.parametrize("scenario, from_setup", [
    (("--scenario", "swap", "--agents", "4"), False),
    (("--scenario", "random", "--agents", "6", "--seed", "2"), True),
    (("--scenario", "flower", "--agents", "12", "--dynamics", "mix", "--radius", "0.2:0.4", "--seed", "3"), False),
    (("--scenario", "corridor", "--agents", "4", "--max-time", "12"), False),  # the map and the routes too
    # detours round parked agents (rlorca.detour, on by default; each agent is told its
    # neighbours' arrival in the view): tests/test_detour.py counts them in this run
    (("--scenario", "random", "--agents", "6", "--spacing", "2.5", "--seed", "3"), False),
    # knotted agents (stalled nose to nose with one still driving) detour round their knot
    # (rlorca.recovery, "Knots", a switch): knotted agent-ticks with the goal moved in this run
    (("--scenario", "random", "--agents", "6", "--spacing", "2.5", "--seed", "0", "--params", "knots.json"), False),
    # and the earlier form, round standing agents (the ablation's)
    (("--scenario", "random", "--agents", "6", "--spacing", "2.5", "--seed", "3", "--params", "standing.json"),
     False),
    # and round the standing ones of higher priority too (the "priority" form, an ablation)
    (("--scenario", "circle", "--agents", "8", "--spacing", "2", "--seed", "5", "--params", "priority.json"),
     False),
])
def test_lockstep_launch_is_exact_against_eval(tmp_path, scenario, from_setup):
    """And each reproduces the other from its setup.json: `swarm launch --setup` from the
    eval's (which steps in lockstep), `swarm eval --setup` from the launch's."""
    (tmp_path / "standing.json").write_text('{"detour_round": "standing"}')
    (tmp_path / "priority.json").write_text('{"detour_round": "priority"}')
    (tmp_path / "knots.json").write_text('{"knot_detour": true}')
    eval_dir, launch_dir = tmp_path / "eval", tmp_path / "launch"
    ran = run_swarm("eval", *scenario, "--headless", "--out", eval_dir, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    how = ("--setup", eval_dir / "setup.json") if from_setup else (*scenario, "--clock", "lockstep")
    ran = run_swarm("launch", *how, "--headless", "--out", launch_dir, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    ref, net = _summary(eval_dir), _summary(launch_dir)
    assert net["clock"] == "lockstep" and net["ticks"] == ref["ticks"]
    np.testing.assert_allclose(net["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert [t is None for t in net["arrival_times"]] == [t is None for t in ref["arrival_times"]]
    np.testing.assert_allclose([t or 0 for t in net["arrival_times"]],
                               [t or 0 for t in ref["arrival_times"]], rtol=0, atol=1e-9)
    assert net["collisions"] == ref["collisions"]
    assert net["dynamics"] == ref["dynamics"] and net["radii"] == ref["radii"]  # each agent its model and radius
    assert net.get("obstacle_collisions") == ref.get("obstacle_collisions")
    assert net.get("min_obstacle_clearance") == pytest.approx(ref.get("min_obstacle_clearance"), abs=1e-9)
    assert net["deadline_misses"] == 0 and net["invalid_messages"] == 0
    # The last stdout line is the summary; the log is complete and the parts logged.
    assert json.loads(ran.stdout.strip().splitlines()[-1])["type"] == "summary"
    log = read_run_log(launch_dir / "trajectory.mcap")
    assert len(log.ticks) == net["ticks"]
    assert {p.name for p in (launch_dir / "logs").iterdir()} >= {"router.log", "world.log", "agent-0.log"}
    assert not processes_with(str(launch_dir))
    again_dir = tmp_path / "again"
    ran = run_swarm("eval", "--setup", launch_dir / "setup.json", "--headless", "--out", again_dir, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    again = _summary(again_dir)
    assert set(again) <= set(net)
    for key in set(again) - set(VOLATILE_FIELDS) - {"final_states", "arrival_times", "min_clearance"}:
        assert again[key] == net[key], key
    np.testing.assert_allclose(again["final_states"], net["final_states"], rtol=0, atol=1e-9)
    assert again["min_clearance"] == pytest.approx(net["min_clearance"], abs=1e-9)


def test_a_realtime_run_goes_to_its_end(tmp_path):
    out = tmp_path / "rt"
    ran = run_swarm("launch", "--scenario", "swap", "--agents", "3", "--headless", "--out", out,
                    cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    s = _summary(out)
    assert s["clock"] == "realtime" and s["stop_reason"] == "arrived"
    assert s["arrived"] == 3 and s["collisions"] == 0
    # 20 Hz: the run took about as long in wall time as in simulated time.
    assert s["wall_time"] >= 0.9 * s["sim_time"]
    # the stepping alone: from the first tick, within the run's wall time (which adds the
    # wait for the last decision records and the log's close)
    assert 0.9 * s["sim_time"] <= s["runtime"]["stepping_wall_time"] <= s["wall_time"]
    assert s["runtime"]["tick_latency_ms"]["p50"] is not None
    lag = s["runtime"]["publish_lag_ms"]  # the tick's start to its views: the world's own work
    assert 0.0 <= lag["p50"] <= lag["p99"] <= lag["max"]


def test_ctrl_c_stops_every_process_within_five_seconds(tmp_path):
    out = tmp_path / "int"
    with launched("launch", "--scenario", "flower", "--agents", "8", "--headless", "--out", out,
                  cwd=tmp_path) as (proc, lines):
        assert lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 20) is not None
        children = descendants(proc.pid)
        assert len(children) >= 10  # router, world, 8 agents
        proc.send_signal(signal.SIGINT)
        start = time.monotonic()
        assert proc.wait(timeout=5) == 130
        assert wait_gone(children, 5 - (time.monotonic() - start)) == set()
    s = _summary(out)
    assert s["stop_reason"] == "interrupted" and 20 <= s["ticks"] < 400


def test_an_agent_killed_with_sigkill_is_noticed_and_the_run_goes_on(tmp_path):
    out = tmp_path / "kill"
    with launched("launch", "--scenario", "flower", "--agents", "8", "--max-time", "12", "--headless",
                  "--out", out, cwd=tmp_path) as (proc, lines):
        first = lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 20)
        # This launch's own agent 2: a run id is only unique to the second, and another
        # suite on the machine may be running the same scenario.
        victims = processes_with(f"--run {first['run_id']} --id 2 ") & descendants(proc.pid)
        assert len(victims) == 1
        victim = victims.pop()
        killed_at = lines.wait_for(lambda m: m.get("type") == "metrics")["tick"]
        import os

        os.kill(victim, signal.SIGKILL)
        # How soon is checked on the log's ticks below; this limit only guards against a hang.
        noticed = lines.wait_for(lambda m: m.get("type") == "metrics" and m["dead"] == 1, timeout=30)
        assert noticed is not None
        end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=60)
        assert proc.wait(timeout=10) == 0
    assert end["runtime"]["agents_died"] == 1
    log = read_run_log(out / "trajectory.mcap")
    died = [e for e in log.events if e["kind"] == "agent_died"]
    assert [e["agents"] for e in died] == [[2]]
    assert died[0]["tick"] - killed_at <= 25  # within about a second (plus a metrics period)
    assert end["ticks"] > died[0]["tick"] + 20  # the run went on
    assert end["collisions"] == 0
    # The dead agent's vehicle brakes and stays: it ends at rest, short of its goal.
    assert abs(end["final_states"][2][3]) < 1e-9 and end["arrival_times"][2] is None


def test_malformed_messages_are_counted_and_change_nothing(tmp_path):
    """Garbage on the action keys (the world's input) and on an agent's view key (that
    agent's input) in the middle of a lockstep run: all counted, the run exact as eval."""
    scenario = ("--scenario", "flower", "--agents", "8")
    ran = run_swarm("eval", *scenario, "--headless", "--out", tmp_path / "eval", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    port = free_port()
    out = tmp_path / "fuzz"
    bad_actions = [b"", b"\xc1\xc1", msgpack.packb([1, 2]), msgpack.packb({"v": SCHEMA_VERSION}),
                   msgpack.packb({"v": SCHEMA_VERSION, "id": 4, "tick": 0, "action": [0.0, 0.0],
                                  "combined": [0, 0], "status": 0, "backing": False,
                                  "compute_us": 1.0, "rejected": 0, "dropped": 0, "lead": 0}),
                   msgpack.packb({"v": SCHEMA_VERSION, "id": 1, "tick": 0, "action": [float("nan"), 0.0],
                                  "combined": [0, 0], "status": 0, "backing": False,
                                  "compute_us": 1.0, "rejected": 0, "dropped": 0, "lead": 0})]
    with launched("launch", *scenario, "--clock", "lockstep", "--port", str(port), "--headless",
                  "--out", out, cwd=tmp_path) as (proc, lines), zenoh_client(port) as session:
        run_id = lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 1)["run_id"]
        sent = 0
        for round_ in range(10):
            for payload in bad_actions:
                # agent 3's key carrying id 4, NaN on agent 1's key, garbage everywhere
                session.put(f"swarm/{run_id}/agents/{1 if round_ % 2 else 3}/action", payload)
                sent += 1
            session.put(f"swarm/{run_id}/agents/99/action", b"\x00")
            session.put(f"swarm/{run_id}/agents/5/view", b"not a view")
            sent += 2
        end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=60)
        assert proc.wait(timeout=10) == 0
    ref = _summary(tmp_path / "eval")
    assert end["invalid_messages"] == sent
    np.testing.assert_allclose(end["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert end["collisions"] == ref["collisions"] == 0


def test_an_agent_hears_only_of_its_neighbourhood(tmp_path):
    """Eavesdrop on every view of a wide circle: in lockstep nobody is told about an agent
    out of its sensing range (its K nearest within it; swarm.runtime.neighbourhood), though
    such agents exist."""
    port = free_port()
    views = []
    with launched("launch", "--scenario", "circle", "--agents", "16", "--spacing", "8", "--max-time", "2",
                  "--clock", "lockstep", "--port", str(port), "--headless", "--out", tmp_path / "c",
                  cwd=tmp_path) as (proc, lines), zenoh_client(port) as session:
        run_id = lines.wait_for(lambda m: m.get("type") == "metrics")["run_id"]
        sub = session.declare_subscriber(f"swarm/{run_id}/agents/*/view",
                                         lambda s: views.append(s.payload.to_bytes()))
        lines.wait_for(lambda m: m.get("type") == "summary", timeout=60)
        sub.undeclare()
        assert proc.wait(timeout=10) == 0
    assert len(views) > 16
    sensing_range = 5.0
    far = 0
    for payload in views:
        m = msgpack.unpackb(payload, raw=False)
        me = np.array(m["state"][:2])
        nbr = np.frombuffer(m["nbr"], dtype="<f8").reshape(-1, 4)
        assert np.all(np.linalg.norm(nbr[:, :2] - me, axis=1) < sensing_range + 1e-6)
        far = max(far, 16 - len(nbr))
    assert far >= 8  # most of the circle is out of every agent's view


def test_bad_arguments_start_nothing(tmp_path):
    ran = run_swarm("launch", "--scenario", "swap", "--agents", "1", "--out", tmp_path / "x", cwd=tmp_path)
    assert ran.returncode == 2 and "at least" in ran.stderr
    assert not (tmp_path / "x").exists()
    ran = run_swarm("launch", "--scenario", "swap", "--lockstep-deadline", "0", cwd=tmp_path)
    assert ran.returncode == 2 and "lockstep-deadline" in ran.stderr


@pytest.mark.parametrize("argv, text", [
    (("--dynamics", "tank"), "--dynamics: unknown robot model 'tank'"),
    (("--radius", "-0.2"), "--radius: radius '-0.2' must be a positive number"),
    (("--radius", "0:0.3"), "must be a positive number"),
    (("--dynamics", "bicycle", "--policy", "rlorca/policies/unicycle.npz"), "trained for unicycle robots"),
    (("--dynamics", "mix", "--policy", "rlorca/policies/double-integrator.npz"), "trained for double-integrator"),
])
def test_launch_refuses_a_bad_robot_model_radius_or_policy_before_starting_anything(tmp_path, argv, text):
    from rlorca.policy import default_policy_path

    argv = tuple(str(default_policy_path().parent / Path(a).name) if a.endswith(".npz") else a for a in argv)
    ran = run_swarm("launch", "--scenario", "swap", "--agents", "3", *argv, "--out", tmp_path / "x", cwd=tmp_path)
    assert ran.returncode == 2 and text in ran.stderr, ran.stderr
    assert "Traceback" not in ran.stderr and not (tmp_path / "x").exists()


def test_the_parts_run_on_their_own(tmp_path):
    """``swarm router``, ``swarm world`` and ``swarm agent`` started by hand, as on several
    hosts: the agents find the only live run and fetch its configuration."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "parts"
    # The router from a json5 Zenoh config file (comments and all), as on a real host.
    config = tmp_path / "router.json5"
    config.write_text('{\n  // one router on loopback\n  mode: "router",\n'
                      f'  listen: {{ endpoints: ["{endpoint}"] }},\n'
                      '  scouting: { multicast: { enabled: false } },\n}\n')
    with launched("router", "--zenoh-config", config, cwd=tmp_path) as (router, _):
        time.sleep(0.5)
        with launched("world", "--scenario", "swap", "--agents", "3", "--clock", "lockstep", "--run", "byhand",
                      "--out", out, "--connect", endpoint, "--headless", cwd=tmp_path) as (world, lines):
            agents = [launched("agent", "--id", str(i), "--connect", endpoint, cwd=tmp_path) for i in range(3)]
            started = [a.__enter__() for a in agents]
            try:
                end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=60)
                assert world.wait(timeout=10) == 0
                assert [p.wait(timeout=10) for p, _ in started] == [0, 0, 0]
            finally:
                for a in agents:
                    a.__exit__(None, None, None)
        router.send_signal(signal.SIGINT)
        assert router.wait(timeout=10) == 0
    assert end["run_id"] == "byhand" and end["arrived"] == 3


def test_an_agent_with_an_id_outside_the_run_says_so(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with launched("router", "--listen", endpoint, cwd=tmp_path), \
            launched("world", "--scenario", "swap", "--agents", "3", "--run", "ids", "--out", tmp_path / "w",
                     "--connect", endpoint, "--join-timeout", "120", cwd=tmp_path):
        time.sleep(0.5)
        # It answers as soon as the world's configuration comes: the wait only guards
        # against a world slow to start on a busy machine.
        ran = run_swarm("agent", "--id", "7", "--run", "ids", "--connect", endpoint, "--wait", "60",
                        cwd=tmp_path, timeout=120)
    assert ran.returncode == 1
    assert "agent id 7 is not in this run of 3 agents" in ran.stderr


def test_a_bad_zenoh_config_file_is_a_usage_error(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    ran = run_swarm("router", "--zenoh-config", bad, cwd=tmp_path, timeout=30)
    assert ran.returncode == 2 and "is not a valid Zenoh config" in ran.stderr
    ran = run_swarm("agent", "--id", "0", "--zenoh-config", tmp_path / "missing.json5", cwd=tmp_path,
                    timeout=30)
    assert ran.returncode == 2 and "no such file" in ran.stderr
    ran = run_swarm("agent", "--id", "0", "--connect", "127.0.0.1:7447", cwd=tmp_path, timeout=30)
    assert ran.returncode == 2 and "PROTOCOL/ADDRESS" in ran.stderr


def test_an_agent_without_a_router_fails_with_a_hint_once_its_wait_is_over(tmp_path):
    ran = run_swarm("agent", "--id", "0", "--connect", f"tcp/127.0.0.1:{free_port()}", "--connect-wait", "0",
                    cwd=tmp_path, timeout=30)
    assert ran.returncode == 1 and "is `swarm router` running there" in ran.stderr
    assert "trying again" not in ran.stderr
    started = time.monotonic()
    ran = run_swarm("agent", "--id", "0", "--connect", f"tcp/127.0.0.1:{free_port()}", "--connect-wait", "1.5",
                    cwd=tmp_path, timeout=30)
    assert time.monotonic() - started >= 1.5
    assert ran.returncode == 1 and "trying again for up to 1.5 s" in ran.stderr
    assert "(tried for 1.5 s)" in ran.stderr and "is `swarm router` running there" in ran.stderr
    ran = run_swarm("agent", "--id", "0", "--connect-wait", "-1", cwd=tmp_path, timeout=30)
    assert ran.returncode == 2 and "--connect-wait" in ran.stderr


def test_parts_started_before_their_router_wait_for_it(tmp_path):
    """The world and an agent started first, the router 2 s later: both join and the run
    ends as usual (parts of a deployment come up in any order)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "late-router"
    with launched("world", "--scenario", "swap", "--agents", "2", "--run", "late", "--out", out, "--connect",
                  endpoint, "--headless", cwd=tmp_path) as (world, lines):
        agents = [launched("agent", "--id", str(i), "--run", "late", "--connect", endpoint, cwd=tmp_path)
                  for i in range(2)]
        started = [a.__enter__() for a in agents]
        said = []  # the world's stderr, read as it comes: the router must start only once the
        # world has looked for it and found none (a fixed sleep was too short on a loaded host)
        reader = threading.Thread(target=lambda: said.extend(world.stderr), daemon=True)
        reader.start()
        try:
            deadline = time.monotonic() + 60
            while not any("no router at" in line for line in said) and time.monotonic() < deadline:
                assert world.poll() is None, "".join(said)
                time.sleep(0.05)
            assert any("no router at" in line for line in said), "".join(said)
            assert world.poll() is None and all(p.poll() is None for p, _ in started)
            with launched("router", "--listen", endpoint, cwd=tmp_path):
                end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=90)
                assert world.wait(timeout=10) == 0
                assert [p.wait(timeout=10) for p, _ in started] == [0, 0]
        finally:
            for a in agents:
                a.__exit__(None, None, None)
    assert end["arrived"] == 2 and end["collisions"] == 0


def test_with_latency_jitter_and_drops_the_swarm_still_arrives_without_contact(tmp_path):
    out = tmp_path / "faults"
    ran = run_swarm("launch", "--scenario", "swap", "--agents", "4", "--latency", "50", "--jitter", "10",
                    "--drop", "0.1", "--seed", "3", "--headless", "--out", out, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    s = _summary(out)
    faults = s["runtime"]["faults"]
    assert (faults["latency_ms"], faults["jitter_ms"], faults["drop"]) == (50.0, 10.0, 0.1)
    # About a tenth of the messages are lost each way (views and actions, ~2 per agent-tick).
    assert 0.05 < faults["drops_injected"] / (2 * 4 * s["ticks"]) < 0.15
    assert s["collisions"] == 0 and s["arrived"] == 4
    # The faults were real: drops cost deadline misses, and a round trip of 100 +- 20 ms
    # (more than two periods) had the agents plan their answers two or three ticks ahead.
    assert s["deadline_misses"] > 0
    assert s["runtime"]["lead_ticks"]["p50"] >= 2


def test_fault_options_are_checked(tmp_path):
    for flags, text in ((("--drop", "1.5"), "--drop"), (("--latency", "-1"), "--latency")):
        ran = run_swarm("launch", "--scenario", "swap", *flags, cwd=tmp_path, timeout=30)
        assert ran.returncode == 2 and text in ran.stderr


def test_a_world_killed_with_sigkill_resumes_from_its_log_and_the_run_is_still_exact(tmp_path):
    """Lockstep run by hand: SIGKILL the world mid-run, `swarm world --resume` it; the agents
    carry on and the run ends exactly as `swarm eval` ends it."""
    scenario = ("--scenario", "flower", "--agents", "6")
    ran = run_swarm("eval", *scenario, "--headless", "--out", tmp_path / "eval", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "resumed"
    with launched("router", "--listen", endpoint, cwd=tmp_path):
        agents = [launched("agent", "--id", str(i), "--run", "res", "--connect", endpoint, cwd=tmp_path)
                  for i in range(6)]
        started = [a.__enter__() for a in agents]
        try:
            # A slow lockstep (the deadline is never hit: agents answer in milliseconds) so
            # that the kill lands mid-run: 1 s of log flushed, then SIGKILL.
            with launched("world", *scenario, "--clock", "lockstep", "--max-rate", "40", "--run", "res",
                          "--out", out, "--connect", endpoint, "--headless", cwd=tmp_path) as (world, lines):
                lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 50)
                world.send_signal(signal.SIGKILL)
                world.wait(timeout=10)
            assert not (out / "summary.json").exists()
            ran = run_swarm("world", "--resume", out, "--connect", endpoint, "--headless", cwd=tmp_path,
                            timeout=120)
            assert ran.returncode == 0, ran.stderr
            assert [p.wait(timeout=10) for p, _ in started] == [0] * 6
        finally:
            for a in agents:
                a.__exit__(None, None, None)
    ref, net = _summary(tmp_path / "eval"), _summary(out)
    assert net["runtime"]["resumed_at_tick"] >= 20
    assert net["ticks"] == ref["ticks"]
    np.testing.assert_allclose(net["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert net["arrival_times"] == ref["arrival_times"]
    assert list(out.glob("trajectory.before-resume-*.mcap"))
    assert len(read_run_log(out / "trajectory.mcap").ticks) == net["ticks"]


def test_with_restart_killed_agents_and_world_come_back_and_the_run_ends_well(tmp_path):
    import os

    out = tmp_path / "restart"
    with launched("launch", "--scenario", "flower", "--agents", "8", "--restart", "--headless", "--out", out,
                  cwd=tmp_path) as (proc, lines):
        first = lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 20)
        run_id = first["run_id"]
        # Both found first, then killed back to back: a scan of /proc takes long on a busy
        # machine, and agent 2 could be restarted and back before agent 5 died.
        mine = descendants(proc.pid)  # a run id is unique to the second only, not machine-wide
        victims = [processes_with(f"--run {run_id} --id {i} ") & mine for i in (2, 5)]
        for (pid,) in victims:
            os.kill(pid, signal.SIGKILL)
        lines.wait_for(lambda m: m.get("type") == "metrics" and m["dead"] == 2, timeout=30)
        # Two fresh agent processes start, connect and fetch the configuration: on a busy
        # machine that takes a while (the limit only guards against a hang).
        back = lines.wait_for(lambda m: m.get("type") == "metrics" and m["dead"] == 0 and m["live"] == 8,
                              timeout=90)
        # The log is flushed every simulated second: let the rejoins reach the disk.
        lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= back["tick"] + 30)
        (world,) = processes_with(f"world --run-dir {out.resolve()} ")
        os.kill(world, signal.SIGKILL)
        end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=90)
        assert proc.wait(timeout=10) == 0
    assert end["runtime"]["resumed_at_tick"] is not None
    log = read_run_log(out)
    events = [e for e in log.events if e["kind"] in ("agent_died", "agent_joined")]
    contacts = [e for e in log.events if e["kind"] == "contact"]
    for i in (2, 5):
        mine = [e for e in events if e["agents"] == [i]]
        assert [e["kind"] for e in mine[:2]] == ["agent_died", "agent_joined"]
        died, rejoined = mine[0]["tick"], mine[1]["tick"]
        # Nobody ran into the stopped vehicle while its agent was dead.
        assert not [c for c in contacts if i in c["agents"] and died <= c["tick"] <= rejoined + 5]
        # Once back, the restarted agent drives its vehicle on.
        moved = np.linalg.norm(log.states[-1, i, :2] - log.states[rejoined - 1, i, :2])
        assert moved > 0.5 or end["arrival_times"][i] is not None
    assert "resuming it from its log" in (out / "logs" / "world.log").read_text()


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def test_a_flood_of_hostile_messages_is_counted_and_changes_nothing(tmp_path):
    """Thousands of malformed messages on every key the world and the agents listen to,
    in the middle of a lockstep run: nothing crashes, every one is counted, memory stays
    bounded, and the run ends exactly as `swarm eval` ends it."""
    scenario = ("--scenario", "flower", "--agents", "6")
    ran = run_swarm("eval", *scenario, "--headless", "--out", tmp_path / "eval", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    rng = np.random.default_rng(0)

    def action(**changes):
        m = {"v": SCHEMA_VERSION, "id": 1, "tick": 0, "action": [0.0, 0.0], "combined": [0.0, 0.0], "status": 0,
             "backing": False, "compute_us": 1.0, "rejected": 0, "dropped": 0, "lead": 0}
        m.update(changes)
        return msgpack.packb(m)

    hostile = [
        lambda: rng.bytes(int(rng.integers(0, 300))),  # garbage
        lambda: action(action=[float("nan"), 0.0]), lambda: action(action=[0.0, float("inf")]),
        lambda: action(action=[9.0, 0.0]), lambda: action(tick=10**9), lambda: action(tick=-5),
        lambda: action(tick="7"), lambda: action(id=7), lambda: action(status=99),
        lambda: action(action=list(range(100000))),  # a huge array: too big to be kept
        lambda: msgpack.packb({"v": SCHEMA_VERSION, "x": b"\0" * 5000}), lambda: action(v=1),
        lambda: action(v=float(SCHEMA_VERSION)), lambda: action(v=True),
    ]
    port = free_port()
    out = tmp_path / "flood"
    # The lockstep deadline is long: the flood (some 100 MB of oversized arrays) can hold an
    # honest action up behind it for longer than the default 2 s, and a held action would
    # change the run for timing reasons, which is not what this test is about.
    with launched("launch", *scenario, "--clock", "lockstep", "--max-rate", "10", "--lockstep-deadline", "30",
                  "--port", str(port), "--headless", "--out", out, cwd=tmp_path) as (proc, lines), \
            zenoh_client(port) as session:
        run_id = lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 1)["run_id"]
        (world,) = processes_with(f"world --run-dir {out.resolve()} ")
        before = _rss_mb(world)
        at_world = at_agents = 0
        import zenoh

        block = zenoh.CongestionControl.BLOCK  # every one delivered (the default drops on a full queue)
        put = session.put
        session = type("Blocking", (), {"put": staticmethod(lambda k, v: put(k, v, congestion_control=block))})
        for n in range(3000):
            make = hostile[n % len(hostile)]
            key = f"swarm/{run_id}/agents/{n % 6}/action" if n % 3 else f"swarm/{run_id}/agents/99/action"
            session.put(key, make())
            at_world += 1
            if n % 10 == 0:  # garbage on the agents' own keys and on the summary key
                session.put(f"swarm/{run_id}/agents/{n % 6}/view", make())
                at_agents += 1
            if n % 100 == 0:
                session.put(f"swarm/{run_id}/world/summary", b"\xc1 not a summary")
                at_agents += 6  # every agent listens to it
        after = _rss_mb(world)
        end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=120)
        assert proc.wait(timeout=10) == 0
    ref = _summary(tmp_path / "eval")
    assert end["invalid_messages"] == at_world + at_agents
    assert end["runtime"]["inbox_overflow"] == 0
    assert end["deadline_misses"] == 0
    assert after - before < 50  # [MB]
    np.testing.assert_allclose(end["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert end["arrival_times"] == ref["arrival_times"] and end["collisions"] == 0


def test_an_agent_still_looking_for_its_run_stops_at_the_first_ctrl_c(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with launched("router", "--listen", endpoint, cwd=tmp_path):
        with launched("agent", "--id", "0", "--connect", endpoint, "--wait", "60", cwd=tmp_path) as (agent, _):
            # Connected to its router (so past its start-up, its Ctrl-C handler in place),
            # polling for a live world that never comes.
            wait_connected(agent.pid, port)
            agent.send_signal(signal.SIGINT)
            # Ignored, it would look on for its 60 s --wait and then exit 1.
            assert agent.wait(timeout=30) == 130


def test_resume_refuses_what_it_cannot_continue(tmp_path):
    ran = run_swarm("eval", "--scenario", "swap", "--agents", "3", "--headless", "--out", tmp_path / "done",
                    cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    for argv, text in ((("--resume", tmp_path / "done"), "has ended already"),
                       (("--resume", tmp_path / "nowhere"), "no trajectory.mcap"),
                       (("--resume", tmp_path / "done", "--scenario", "swap"), "drop --scenario"),
                       ((), "pass --scenario NAME")):
        ran = run_swarm("world", *argv, "--connect", f"tcp/127.0.0.1:{free_port()}", cwd=tmp_path, timeout=60)
        assert ran.returncode == 2 and text in ran.stderr, (argv, ran.stderr)

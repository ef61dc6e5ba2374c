"""Running the benchmark: one ``swarm launch`` per N, sampled while it steps and stopped
cleanly (:func:`run_one`), the view sizes and costs from geometry alone (:func:`view_sweep`),
and the facts of the code and the machine the figures belong to."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from runtime_bench import PERIOD, ROOT
from runtime_bench.analysis import analyse, stepping_wall_time
from runtime_bench.sampler import (
    LaunchOutput,
    Liveliness,
    Part,
    descendants,
    log,
    machine_cpu,
    now,
    read_cmdline,
    read_pss_kb,
    read_rss_kb,
    read_stat,
    role_of,
    tcp_bytes,
    thread_cpu,
    thread_split,
    wait_for_quiet,
)

OLD_VIEW = 0.1  # [s] the age of an "old" view in the agent's cost per view


def leftovers(port: int, known: set[int]) -> list[tuple[int, str]]:
    """Processes of this run still there, from ``ps``: any known pid, or any command line
    naming the run's router port."""
    out = subprocess.run(["ps", "-eo", "pid=,args="], capture_output=True, text=True).stdout
    mine = os.getpid()
    found = []
    for line in out.splitlines():
        pid_s, _, args = line.strip().partition(" ")
        if not pid_s.isdigit() or int(pid_s) == mine:
            continue
        pid = int(pid_s)
        if pid in known or f"127.0.0.1:{port}" in args or f"--port {port}" in args:
            if "ps -eo" not in args:
                found.append((pid, args))
    return found


def stop_everything(launch: subprocess.Popen, port: int, known: set[int]) -> list[tuple[int, str]]:
    """Stop the launch (SIGINT, then SIGKILL) and every part; return what had to be killed."""
    if launch.poll() is None:
        try:
            launch.send_signal(signal.SIGINT)
            launch.wait(timeout=10)
        except subprocess.TimeoutExpired:
            launch.kill()
            launch.wait()
    killed = []
    deadline = time.monotonic() + 10.0  # parts whose launcher died stop by themselves
    while True:
        left = leftovers(port, known)
        if not left:
            break
        if time.monotonic() > deadline:
            for pid, args in left:
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.append((pid, args))
                except ProcessLookupError:
                    pass
            time.sleep(0.5)
            deadline = time.monotonic() + 5.0
            if not leftovers(port, known):
                break
        time.sleep(0.3)
    return killed


def run_one(n: int, args: argparse.Namespace, base: Path, attempt: int = 1,
            echo: bool = False) -> dict[str, Any]:
    """One launch of ``n`` agents, sampled; ``echo``: with echo agents (``--echo-agents``,
    answering every view with a brake without deciding), the floor the real run is
    compared with."""
    from swarm.runtime.launcher import free_port, port_open

    quiet = wait_for_quiet(args.max_load, args.load_wait, args.max_busy, args.busy_wait)
    what = f"N={n}{' echo' if echo else ''}"
    log(f"{what}: load average {quiet['load1']:.2f}, machine {quiet['busy_before_pct']:.0f} % "
        f"of a core busy before the run; starting")
    out = base / f"n{n}{'-echo' if echo else ''}-{attempt}"
    port = free_port()
    cmd = [sys.executable, "-m", "swarm", "launch", "--scenario", args.scenario, "--agents", str(n),
           "--seed", str(args.seed), "--method", args.method, "--clock", "realtime", "--headless",
           "--max-time", f"{args.seconds:g}", "--join-timeout", f"{args.join_timeout:g}",
           "--out", str(out), "--port", str(port), *(["--echo-agents"] if echo else []),
           *([] if getattr(args, "diagnostics", None) is None else ["--diagnostics", args.diagnostics])]
    shown = ("swarm launch " + " ".join(cmd[4:])).replace(str(out), "DIR").replace(f"--port {port}", "--port P")
    stderr_path = base / f"{out.name}.launch.stderr"
    parts: dict[int, Part] = {}
    result: dict[str, Any] = {"n": n, "echo": echo, "command": shown, "attempt": attempt, **quiet}
    t_launch = now()
    launch = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=open(stderr_path, "wb"), start_new_session=True)
    reader = LaunchOutput(launch.stdout)
    reader.start()
    live: Liveliness | None = None
    machine: list[tuple] = []  # (t, busy, tasks, irq, steal) cpu s
    bench_cpu: list[tuple[float, float]] = []
    launch_part = Part(launch.pid, "launch", None, t_launch)
    pss_done = False
    timed_out = False
    # ss and per-thread CPU, read every sample from 1 s after stepping started (the run may
    # end before --seconds: an echo run's vehicles stand still, so it ends in a deadlock)
    tcp: list[tuple[float, dict[int, tuple[int, int]]]] = []
    threads: list[tuple[float, dict[int, dict[str, float]]]] = []
    try:
        deadline = time.monotonic() + args.join_timeout + 4 * args.seconds + 120
        while time.monotonic() < deadline and not port_open("127.0.0.1", port):
            if launch.poll() is not None:
                break
            time.sleep(0.02)
        try:
            live = Liveliness(f"tcp/127.0.0.1:{port}")
        except Exception as exc:  # start-up times are then missing, the rest stands
            log(f"{what}: no liveliness subscriber ({exc}); start-up times will be missing")
        last_note = 0.0
        while launch.poll() is None and time.monotonic() < deadline:
            t = now()
            if sum(p.role == "agent" for p in parts.values()) < n or not any(p.role == "world" for p in parts.values()):
                for pid in descendants(launch.pid):
                    if pid in parts:
                        continue
                    role = role_of(read_cmdline(pid))
                    st = read_stat(pid)
                    if role is not None and st is not None:
                        parts[pid] = Part(pid, role[0], role[1], st[2])
            for p in [launch_part, *parts.values()]:
                st, rss = read_stat(p.pid), read_rss_kb(p.pid)
                if st is not None and rss is not None:
                    p.samples.append((t, st[1], rss))
            machine.append((t, *machine_cpu()))
            ot = os.times()
            bench_cpu.append((t, ot.user + ot.system))
            start = reader.stepping_start
            if start is not None and t >= start + 1.0:
                tcp.append((now(), tcp_bytes(port)))
                threads.append((now(), {p.pid: thread_cpu(p.pid) for p in parts.values() if p.role == "agent"}))
            if (not pss_done and start is not None and t > start + min(args.seconds / 2, 5.0)):
                for p in parts.values():
                    p.pss_kb = read_pss_kb(p.pid)
                pss_done = True
            if t - last_note >= 5.0:
                last_note = t
                snap = reader.latest
                if start is None:
                    alive = len(live.first_seen) if live is not None else snap.get("live", 0)
                    log(f"{what}: joining, {alive}/{n} agents alive, {t - t_launch:.0f} s since launch")
                else:
                    log(f"{what}: stepping, tick {snap.get('tick', 0)}/{round(args.seconds / PERIOD)}, "
                        f"{t - start:.0f} s stepping ({t - t_launch:.0f} s since launch)")
            time.sleep(args.sample_interval)
        timed_out = launch.poll() is None
        if timed_out:
            log(f"{what}: launch still running after the time allowed; stopping it")
    finally:
        known = {p.pid for p in parts.values()} | {launch.pid}
        killed = stop_everything(launch, port, known)
        if live is not None:
            try:
                live.close()
            except Exception:
                pass
        reader.join(timeout=5)
    result["launch_status"] = launch.returncode
    result["timed_out"] = timed_out
    result["killed_leftovers"] = [f"{pid} {a[:80]}" for pid, a in killed]
    result["leftovers_after"] = [f"{pid} {a[:80]}" for pid, a in leftovers(port, known)]
    result["launch_stderr"] = stderr_path.read_text(errors="replace")[-2000:]
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else reader.summary
    if summary is None or reader.stepping_start is None:
        world_log = out / "logs" / "world.log"
        result["failed"] = True
        result["world_log_tail"] = world_log.read_text(errors="replace")[-2000:] if world_log.exists() else ""
        result["summary"] = summary
        result["agents_found"] = sum(p.role == "agent" for p in parts.values())
        if live is not None:
            result["agents_alive"] = len(live.first_seen)
        result["since_launch_s"] = round(now() - t_launch, 1)
        return result
    result["failed"] = False
    start = reader.stepping_start
    end = start + stepping_wall_time(summary)
    tcp, threads = _stepping(tcp, end), _stepping(threads, end)
    result.update(analyse(n, summary, parts, launch_part, machine, bench_cpu, start, end, t_launch, live, tcp))
    result["threads_ms_per_tick"] = thread_split(threads, result["ticks"] / stepping_wall_time(summary))
    return result


def _stepping(readings: list, end: float, margin: float = 1.5) -> list:
    """The first and the last of ``readings`` (time, ...) taken ``margin`` s or more before
    stepping ended at ``end``, when there are two."""
    inside = [r for r in readings if r[0] <= end - margin]
    return [inside[0], inside[-1]] if len(inside) >= 2 else []


def view_sweep(sizes: list[int], seed: int) -> list[dict[str, Any]]:
    """Mean view bytes and neighbours per view at the start positions of ``random`` at the
    default spacing: what the world would send, without running anything."""
    import numpy as np

    from rlorca import make_scenario
    from rlorca.decision import DecisionParams
    from swarm.net.messages import pack_view

    from rlorca.dynamics.bicycle import BicycleParams
    from rlorca.policy import Policy, default_policy_path
    from rlorca.recovery import RecoveryParams
    from swarm.net.messages import unpack_view
    from swarm.runtime.agent import Agent, RunConfig
    from swarm.runtime.world import _neighbourhoods

    from swarm.runtime.actions import REACH_SLACK
    from swarm.runtime.agent import MAX_LEAD

    rows = []
    hood = _neighbourhoods(DecisionParams(), [BicycleParams()], "realtime", PERIOD)  # as the world's
    for n in sizes:
        sc = make_scenario("random", agents=n, seed=seed)
        pos = sc.starts[:, :2]
        public = np.concatenate([pos, np.zeros((n, 2))], axis=1)
        speeds = sc.starts[:, 3]  # the agents' own speeds, as the world passes them
        blocks = hood.views(pos, public, None, speeds)  # before any answer: the widest reach
        sizes_b = [len(pack_view(0, i, sc.starts[i], np.zeros(2), sc.goals[i], False, *blocks[i], 0.0, MAX_LEAD))
                   for i in range(n)]
        quick = hood.views(pos, public, np.full(n, REACH_SLACK * PERIOD), speeds)  # answers on time: lead 0
        quick_b = [len(pack_view(0, i, sc.starts[i], np.zeros(2), sc.goals[i], False, *quick[i], 0.0, REACH_SLACK))
                   for i in range(n)]
        costs = []  # [ms] the world's packing of one tick's views (World._publish_views less the puts)
        for _ in range(max(5, 2000 // n)):
            t0 = time.perf_counter()
            bl = hood.views(pos, public, None, speeds)
            for i in range(n):
                pack_view(0, i, sc.starts[i], public[i, 2:], sc.goals[i], False, *bl[i], 0.0, MAX_LEAD)
            costs.append((time.perf_counter() - t0) * 1e3)
        # one agent process's Python work per view (Agent.answer: decode and check the view,
        # recovery, the decision, pack the action), for the agent with the median neighbours
        counts = np.array([len(b[0]) // 4 for b in blocks])
        a = int(np.argsort(counts)[n // 2])
        cfg = RunConfig("bench", n, "rl-orca", PERIOD, "realtime", BicycleParams(), DecisionParams(),
                        RecoveryParams(), Policy.load(default_policy_path()))
        # fresh and old views answered in turn by two agents, so that a change in the
        # machine's load meanwhile weighs on both alike
        answer: dict[float, list[float]] = {0.0: [], OLD_VIEW: []}
        agents = {age: (Agent(None, cfg, a), []) for age in answer}  # (agent, what it sent)
        unpack: list[float] = []
        for k in range(400):
            for age, (agent, sent) in agents.items():  # age [s]: the view's "sent" that long ago
                v = pack_view(k, a, sc.starts[a], np.zeros(2), sc.goals[a], False, *blocks[a],
                              time.time() - age, MAX_LEAD)
                t0 = time.perf_counter()
                unpack_view(v, a, n)
                t1 = time.perf_counter()
                agent.answer([v], sent.append)
                t2 = time.perf_counter()
                if k >= 100:
                    unpack.append((t1 - t0) * 1e6)
                    answer[age].append((t2 - t1) * 1e6)
        rows.append({"n": n, "side": float(np.ptp(np.concatenate([sc.starts[:, :2], sc.goals]), axis=0).max()),
                     "neighbours": float(np.mean([len(b[0]) // 4 for b in blocks])),
                     "bytes_per_s": float(np.mean(sizes_b)) / PERIOD,
                     "quick_neighbours": float(np.mean([len(b[0]) // 4 for b in quick])),
                     "quick_bytes_per_s": float(np.mean(quick_b)) / PERIOD,
                     "pack_ms": float(np.median(costs)),
                     "answer_us": float(np.median(answer[0.0])),
                     "answer_old_us": float(np.median(answer[OLD_VIEW])),
                     "unpack_us": float(np.median(unpack))})
    return rows


def run_views(sizes: list[int], seed: int, seconds: float, every: int = 5) -> list[dict[str, Any]]:
    """Neighbours per view over an in-process run of ``random`` (``swarm eval``'s simulator,
    ``seconds`` simulated, every ``every``-th tick): what the world would tell each agent at
    the widest reach and at the shortest, against the K nearest within range alone (what a
    decision uses, and a lockstep view holds), and how many agents are on the move."""
    import numpy as np

    from rlorca import load_policy, make_scenario
    from rlorca.decision import DecisionParams
    from rlorca.dynamics.bicycle import BicycleParams
    from rlorca.simulator import Simulator
    from swarm.runtime.actions import REACH_SLACK
    from swarm.runtime.world import _neighbourhoods

    hood = _neighbourhoods(DecisionParams(), [BicycleParams()], "realtime", PERIOD)
    nearest = _neighbourhoods(DecisionParams(), [BicycleParams()], "lockstep", PERIOD)
    policy = load_policy()
    rows = []
    for n in sizes:
        sim = Simulator(make_scenario("random", agents=n, seed=seed, max_time=seconds), policy=policy)
        widest, short, k_nearest, moving = [], [], [], []
        while not sim.finished:
            if sim.tick % every == 0:
                pos = sim.states[:, :2]
                public = np.concatenate([pos, sim.velocities], axis=1)
                speeds = sim.states[:, 3]  # the agents' own speeds, as the world passes them
                widest.append(np.mean([len(t) for t in hood.told(pos, public, None, speeds)]))
                short.append(np.mean([len(t) for t in hood.told(pos, public, np.full(n, REACH_SLACK * PERIOD), speeds)]))
                k_nearest.append(np.mean([len(t) for t in nearest.told(pos, public)]))
                moving.append(float(np.mean(np.hypot(sim.velocities[:, 0], sim.velocities[:, 1]) > 0.05)))
            sim.step()
        rows.append({"n": n, "ticks": sim.tick, "widest": float(np.mean(widest)), "short": float(np.mean(short)),
                     "k_nearest": float(np.mean(k_nearest)), "moving": float(np.mean(moving)),
                     "arrived": int(sim.metrics.arrived.sum())})
    return rows


def code_state() -> dict[str, Any]:
    """The commit, the files of swarm/ and rlorca/ that differ from it, and a fingerprint of
    their contents (others may edit the working tree while the benchmark runs)."""
    import hashlib

    def git(*argv: str) -> str:
        return subprocess.run(["git", *argv], cwd=ROOT, capture_output=True, text=True,
                              check=False).stdout

    h = hashlib.sha1()
    for path in sorted([*ROOT.glob("swarm/**/*.py"), *ROOT.glob("rlorca/**/*.py")]):
        try:
            h.update(str(path.relative_to(ROOT)).encode() + b"\0" + path.read_bytes())
        except OSError:
            pass
    dirty = [line[3:] for line in git("status", "--porcelain", "--", "swarm", "rlorca").splitlines()]
    return {"commit": git("rev-parse", "--short", "HEAD").strip() or "?", "dirty": dirty, "fingerprint": h.hexdigest()[:12]}


def machine_facts() -> dict[str, str]:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 1024 ** 2:.1f} GiB"
    except OSError:
        pass
    from importlib.metadata import PackageNotFoundError, version

    def ver(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "?"

    return {"cpu": model, "cores": str(os.cpu_count()), "memory": mem,
            "kernel": platform.release(), "python": platform.python_version(),
            "zenoh": ver("eclipse-zenoh"), "numpy": ver("numpy"), "msgpack": ver("msgpack"),
            }

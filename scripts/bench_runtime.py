#!/usr/bin/env python3
"""Benchmark: the networked realtime runtime (``swarm launch``) with N agent processes.

For each N, ``swarm launch --scenario random --agents N --clock realtime --headless`` runs
for ``--seconds`` simulated seconds (20 Hz wall clock). The ``random`` scenario's square has
side ``spacing * 2 r * sqrt(N)`` (4 diameters per agent by default), so density is the same
at every N. While it runs, every part's CPU time, RSS and bytes read are sampled from
``/proc`` (``stat`` utime+stime, ``status`` VmRSS; ``smaps_rollup`` Pss once mid-run), and
each agent's TCP bytes to and from the router twice with ``ss``; a Zenoh client on the run's router timestamps each agent's liveliness token to
measure start-up (exec of the process to its token seen). The world's ``summary.json``
gives the per-tick latency (the world starting to publish the views -> the last action of
that tick received), deadline misses, late actions, world overruns and view bytes per agent
per second. Writes ``docs/runtime.md``.

    python scripts/bench_runtime.py [--agents 20 50 100 200] [--seconds 15]

Before each run it waits (up to ``--load-wait`` s) for the 1-minute load average to drop
below ``--max-load`` and records the load and the CPU other processes used during the run.
Every process it started is stopped on exit or Ctrl-C; leftovers are looked for with ``ps``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import itertools
import json
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLK_TCK = os.sysconf("SC_CLK_TCK")
DOC = ROOT / "docs" / "runtime.md"
PERIOD = 0.05  # [s] one tick at 20 Hz
OLD_VIEW = 0.1  # [s] the age of an "old" view in the agent's cost per view


def now() -> float:
    """[s] since boot: the clock of /proc/PID/stat's starttime."""
    return time.clock_gettime(time.CLOCK_BOOTTIME)


def log(msg: str) -> None:
    print(f"[bench_runtime] {msg}", file=sys.stderr, flush=True)


# -- /proc --------------------------------------------------------------------------------
def read_stat(pid: int) -> tuple[int, float, float] | None:
    """(ppid, cpu seconds utime+stime, start time [s since boot]) or None if gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            raw = f.read().decode(errors="replace")
    except OSError:
        return None
    rest = raw[raw.rfind(")") + 2:].split()
    return int(rest[1]), (int(rest[11]) + int(rest[12])) / CLK_TCK, int(rest[19]) / CLK_TCK


def read_cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def read_rss_kb(pid: int) -> int | None:
    """VmRSS of /proc/PID/status [kB]."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, IndexError, ValueError):
        return None
    return None


def read_pss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def tcp_bytes(port: int) -> dict[int, tuple[int, int]]:
    """{pid: (bytes received, bytes sent)} of the TCP connections to the router's ``port``
    (``ss -tinp``: the kernel's per-socket counters, TCP payload)."""
    import re

    try:
        text = subprocess.run(["ss", "-tinpH", "state", "established"], capture_output=True,
                              text=True, timeout=10).stdout
    except (OSError, subprocess.TimeoutExpired):
        return {}
    out: dict[int, tuple[int, int]] = {}
    lines = text.splitlines()
    for head, info in itertools.pairwise(lines):
        words = head.split()
        if len(words) < 5 or head.startswith(("\t", " ")) or not words[3].endswith(f":{port}"):
            continue
        pid = re.search(r"pid=(\d+)", head)
        rx, tx = re.search(r"bytes_received:(\d+)", info), re.search(r"bytes_sent:(\d+)", info)
        if pid:
            r0, t0 = out.get(int(pid.group(1)), (0, 0))
            out[int(pid.group(1))] = (r0 + (int(rx.group(1)) if rx else 0), t0 + (int(tx.group(1)) if tx else 0))
    return out


def machine_cpu() -> tuple[float, float, float, float]:
    """CPU seconds of the whole machine since boot, all cores: (busy, user+nice+system,
    irq+softirq, steal)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:9]]
    user, nice, system, idle, iowait, irq, softirq, steal = v
    tasks = user + nice + system
    return (tasks + irq + softirq + steal) / CLK_TCK, tasks / CLK_TCK, (irq + softirq) / CLK_TCK, steal / CLK_TCK


def children_map() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = read_stat(int(name))
            if st is not None:
                kids.setdefault(st[0], []).append(int(name))
    return kids


def descendants(root: int) -> list[int]:
    kids, out, todo = children_map(), [], [root]
    while todo:
        for c in kids.get(todo.pop(), ()):
            out.append(c)
            todo.append(c)
    return out


def role_of(cmdline: str) -> tuple[str, int | None] | None:
    """("agent", id) / ("world", None) / ("router", None) from a part's command line."""
    padded = f" {cmdline} "
    if " -m swarm " not in padded:
        return None
    if " agent " in padded:
        words = cmdline.split()
        try:
            return "agent", int(words[words.index("--id") + 1])
        except (ValueError, IndexError):
            return "agent", None
    if " world " in padded:
        return "world", None
    if " router " in padded:
        return "router", None
    return None


# -- one run ------------------------------------------------------------------------------
@dataclass
class Part:
    pid: int
    role: str
    agent: int | None
    start: float  # [s since boot] exec
    samples: list = field(default_factory=list)  # (t, cpu_s, rss_kb)
    pss_kb: int | None = None


class LaunchOutput(threading.Thread):
    """Reads ``swarm launch --headless``'s JSON lines: metrics snapshots, then the summary."""

    def __init__(self, stream) -> None:
        super().__init__(daemon=True)
        self.stream = stream
        self.stepping_start: float | None = None  # [s since boot] world's first tick
        self.latest: dict[str, Any] = {}
        self.summary: dict[str, Any] | None = None
        self.other: list[str] = []

    def run(self) -> None:
        for raw in self.stream:
            t = now()
            try:
                obj = json.loads(raw)
            except ValueError:
                self.other.append(raw.decode(errors="replace").rstrip())
                continue
            if obj.get("type") == "summary":
                self.summary = obj
                continue
            self.latest = obj
            if self.stepping_start is None and obj.get("tick", 0) > 0 and obj.get("wall_time") is not None:
                self.stepping_start = t - float(obj["wall_time"])


class Liveliness:
    """When each agent's liveliness token was first seen (Zenoh client on the router)."""

    def __init__(self, endpoint: str) -> None:
        from swarm.net.config import ZenohOptions, build_config, open_session
        from swarm.net.keys import agent_of

        self._agent_of = agent_of
        self.first_seen: dict[int, float] = {}
        self.at_subscription: set[int] = set()
        self._subscribed_at: float | None = None
        conf = build_config(ZenohOptions(connect=(endpoint,)), role="client")
        self._ctx = open_session(conf, "bench_runtime")
        self.session = self._ctx.__enter__() if hasattr(self._ctx, "__enter__") else self._ctx
        self.sub = self.session.liveliness().declare_subscriber("swarm/*/alive/agents/*", self._on, history=True)
        self._subscribed_at = now()

    def _on(self, sample: Any) -> None:
        t = now()
        if not str(sample.kind).endswith("PUT"):
            return
        agent = self._agent_of(str(sample.key_expr))
        if agent is not None and agent not in self.first_seen:
            self.first_seen[agent] = t
            if self._subscribed_at is None or t - self._subscribed_at < 0.05:
                self.at_subscription.add(agent)  # may have been alive before we listened

    def close(self) -> None:
        try:
            self.sub.undeclare()
        finally:
            if hasattr(self._ctx, "__exit__"):
                self._ctx.__exit__(None, None, None)
            else:
                self.session.close()


def busy_now(window: float = 2.0) -> float:
    """% of one core the whole machine was busy over the next ``window`` seconds."""
    b0 = machine_cpu()[0]
    time.sleep(window)
    return 100.0 * (machine_cpu()[0] - b0) / window


def wait_for_quiet(max_load: float, load_wait: float, max_busy: float, busy_wait: float) -> dict[str, Any]:
    """Wait up to ``load_wait`` s for the 1-minute load average to fall to ``max_load``, then
    up to ``busy_wait`` s more for a 2 s window with the machine under ``max_busy`` % of a
    core busy (the load average lags: after a big run it reflects that run for minutes)."""
    t0 = time.monotonic()
    last_note = -1e9
    while True:
        load1 = os.getloadavg()[0]
        waited = time.monotonic() - t0
        if load1 <= max_load or waited >= load_wait:
            break
        if waited - last_note >= 10:
            log(f"load average {load1:.2f} > {max_load:g}: waiting ({waited:.0f}/{load_wait:.0f} s)")
            last_note = waited
        time.sleep(2.0)
    load_at = os.getloadavg()[0]
    t1 = time.monotonic()
    while True:
        busy = busy_now()
        waited = time.monotonic() - t1
        if busy <= max_busy or waited >= busy_wait:
            break
        log(f"machine {busy:.0f} % of a core busy (> {max_busy:g} %): waiting ({waited:.0f}/{busy_wait:.0f} s)")
    return {"load1": round(load_at, 2), "waited_s": round(time.monotonic() - t0 - 2.0, 1),
            "busy_before_pct": round(busy, 1)}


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


def run_one(n: int, args: argparse.Namespace, base: Path, attempt: int = 1) -> dict[str, Any]:
    from swarm.runtime.launcher import free_port, port_open

    quiet = wait_for_quiet(args.max_load, args.load_wait, args.max_busy, args.busy_wait)
    log(f"N={n}: load average {quiet['load1']:.2f}, machine {quiet['busy_before_pct']:.0f} % "
        f"of a core busy before the run; starting")
    out = base / f"n{n}-{attempt}"
    port = free_port()
    cmd = [sys.executable, "-m", "swarm", "launch", "--scenario", args.scenario, "--agents", str(n),
           "--seed", str(args.seed), "--method", args.method, "--clock", "realtime", "--headless",
           "--max-time", f"{args.seconds:g}", "--join-timeout", f"{args.join_timeout:g}",
           "--out", str(out), "--port", str(port)]
    shown = ("swarm launch " + " ".join(cmd[4:])).replace(str(out), "DIR").replace(f"--port {port}", "--port P")
    stderr_path = base / f"n{n}-{attempt}.launch.stderr"
    parts: dict[int, Part] = {}
    result: dict[str, Any] = {"n": n, "command": shown, "attempt": attempt, **quiet}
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
    tcp: list[tuple[float, dict[int, tuple[int, int]]]] = []  # two ss samples while stepping
    try:
        deadline = time.monotonic() + args.join_timeout + 4 * args.seconds + 120
        while time.monotonic() < deadline and not port_open("127.0.0.1", port):
            if launch.poll() is not None:
                break
            time.sleep(0.02)
        try:
            live = Liveliness(f"tcp/127.0.0.1:{port}")
        except Exception as exc:  # start-up times are then missing, the rest stands
            log(f"N={n}: no liveliness subscriber ({exc}); start-up times will be missing")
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
            if start is not None and len(tcp) < 2 and t >= start + (1.0 if not tcp else args.seconds - 1.5):
                tcp.append((now(), tcp_bytes(port)))
            if (not pss_done and start is not None and t > start + min(args.seconds / 2, 5.0)):
                for p in parts.values():
                    p.pss_kb = read_pss_kb(p.pid)
                pss_done = True
            if t - last_note >= 5.0:
                last_note = t
                snap = reader.latest
                if start is None:
                    alive = len(live.first_seen) if live is not None else snap.get("live", 0)
                    log(f"N={n}: joining, {alive}/{n} agents alive, {t - t_launch:.0f} s since launch")
                else:
                    log(f"N={n}: stepping, tick {snap.get('tick', 0)}/{round(args.seconds / PERIOD)}, "
                        f"{t - start:.0f} s stepping ({t - t_launch:.0f} s since launch)")
            time.sleep(args.sample_interval)
        timed_out = launch.poll() is None
        if timed_out:
            log(f"N={n}: launch still running after the time allowed; stopping it")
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
    end = start + float(summary["wall_time"])
    result.update(analyse(n, summary, parts, launch_part, machine, bench_cpu, start, end, t_launch, live, tcp))
    return result


def _window(samples: list, start: float, end: float) -> tuple[Any, Any] | None:
    """First sample at or after ``start`` and last at or before ``end``."""
    inside = [s for s in samples if start <= s[0] <= end]
    if len(inside) < 2:
        return None
    return inside[0], inside[-1]


def _rate(samples: list, start: float, end: float, col: int) -> float | None:
    w = _window(samples, start, end)
    if w is None:
        return None
    a, b = w
    return (b[col] - a[col]) / (b[0] - a[0]) if b[0] > a[0] else None


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    k = (len(s) - 1) * q / 100.0
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def analyse(n, summary, parts, launch_part, machine, bench_cpu, start, end, t_launch, live, tcp) -> dict[str, Any]:
    rt = summary["runtime"]
    agents = [p for p in parts.values() if p.role == "agent"]
    world = next((p for p in parts.values() if p.role == "world"), None)
    router = next((p for p in parts.values() if p.role == "router"), None)
    # a margin of one sample at each end keeps start-up and shutdown out of the window
    cpu = [r for r in (_rate(p.samples, start, end, 1) for p in agents) if r is not None]
    rx, tx = [], []  # TCP payload bytes per second of each agent's connection to the router
    if len(tcp) == 2 and tcp[1][0] > tcp[0][0]:
        (ta, a), (tb, b) = tcp
        for p in agents:
            if p.pid in a and p.pid in b:
                rx.append((b[p.pid][0] - a[p.pid][0]) / (tb - ta))
                tx.append((b[p.pid][1] - a[p.pid][1]) / (tb - ta))
    rss_med = [statistics.median(s[2] for s in p.samples if start <= s[0] <= end) for p in agents
               if any(start <= s[0] <= end for s in p.samples)]
    rss_max = [max(s[2] for s in p.samples if start <= s[0] <= end) for p in agents
               if any(start <= s[0] <= end for s in p.samples)]
    pss = [p.pss_kb for p in agents if p.pss_kb is not None]

    def part_cpu(p):
        r = None if p is None else _rate(p.samples, start, end, 1)
        return None if r is None else round(100 * r, 1)

    def part_rss(p):
        if p is None:
            return None
        v = [s[2] for s in p.samples if start <= s[0] <= end]
        return round(max(v) / 1024, 1) if v else None

    mach = _rate(machine, start, end, 1)
    mach_tasks, mach_irq, mach_steal = (_rate(machine, start, end, c) for c in (2, 3, 4))
    bench = _rate(bench_cpu, start, end, 1)
    ours = sum(cpu) + sum(r for r in (_rate(p.samples, start, end, 1) for p in (world, router, launch_part)
                                      if p is not None) if r is not None) + (bench or 0.0)
    # start-up: exec of each agent process -> its liveliness token seen
    startup = []
    if live is not None:
        by_id = {p.agent: p for p in agents}
        for agent, seen in live.first_seen.items():
            if agent in by_id and agent not in live.at_subscription:
                startup.append(seen - by_id[agent].start)
    # idle agents: CPU rate between 0.5 s after the token was seen and stepping's start, for
    # agents alive at least 3 s before it (the session and the loop's wake-ups, no views)
    idle = []
    if live is not None:
        for p in agents:
            seen = live.first_seen.get(p.agent)
            if seen is not None and start - seen >= 3.0:
                r = _rate(p.samples, seen + 0.5, start, 1)
                if r is not None:
                    idle.append(r)
    # CPU seconds an agent had used when stepping started (its start-up cost): the first
    # sample after the start, less the stepping rate times the lag
    boot_cpu = []
    for p in agents:
        after = [s for s in p.samples if s[0] >= start]
        r = _rate(p.samples, start, end, 1)
        if after and r is not None:
            boot_cpu.append(max(after[0][1] - r * (after[0][0] - start), 0.0))
    ticks = int(summary["ticks"])
    lat = rt["tick_latency_ms"]
    return {
        "ticks": ticks, "wall_time": summary["wall_time"], "stop_reason": summary.get("stop_reason"),
        "p50": lat["p50"], "p99": lat["p99"], "max": lat["max"],
        "decision_us": rt.get("decision_us"),
        "deadline_misses": summary["deadline_misses"],
        "miss_rate": summary["deadline_misses"] / (n * ticks) if ticks else None,
        "late_actions": rt["late_actions"], "world_overruns": rt["world_overruns"],
        "inbox_overflow": rt.get("inbox_overflow"), "agents_died": rt["agents_died"],
        "invalid_messages": summary["invalid_messages"],
        "arrived": summary["arrived"], "collisions": summary["collisions"],
        "view_bytes": rt["view_bytes_per_agent_per_s"],
        "tcp_rx": statistics.median(rx) if rx else None,
        "tcp_tx": statistics.median(tx) if tx else None,
        "tcp_window_s": round(tcp[1][0] - tcp[0][0], 1) if len(tcp) == 2 else None,
        "agents_sampled": len(cpu),
        "cpu_mean": 100 * statistics.fmean(cpu) if cpu else None,
        "cpu_max": 100 * max(cpu) if cpu else None,
        "rss_median_mb": statistics.median(rss_med) / 1024 if rss_med else None,
        "rss_max_mb": max(rss_max) / 1024 if rss_max else None,
        "pss_median_mb": statistics.median(pss) / 1024 if pss else None,
        "world_cpu": part_cpu(world), "world_rss_mb": part_rss(world),
        "router_cpu": part_cpu(router), "router_rss_mb": part_rss(router),
        "launch_cpu": part_cpu(launch_part),
        "bench_cpu": None if bench is None else round(100 * bench, 1),
        "machine_cpu": None if mach is None else round(100 * mach, 1),
        "ours_cpu": round(100 * ours, 1),
        "others_cpu": None if mach_tasks is None else round(100 * (mach_tasks - ours), 1),
        "irq_cpu": None if mach_irq is None else round(100 * mach_irq, 1),
        "steal_cpu": None if mach_steal is None else round(100 * mach_steal, 1),
        "idle_cpu_pct": 100 * statistics.median(idle) if idle else None,
        "idle_count": len(idle),
        "cpu_ms_per_tick": (statistics.fmean(cpu) * (end - start) / ticks * 1e3) if cpu and ticks else None,
        "join_s": round(start - t_launch, 2),
        "startup_median_s": statistics.median(startup) if startup else None,
        "startup_max_s": max(startup) if startup else None,
        "startup_count": len(startup),
        "boot_cpu_median_s": statistics.median(boot_cpu) if boot_cpu else None,
    }


# -- view sizes from geometry alone ---------------------------------------------------------
def view_sweep(sizes: list[int], seed: int) -> list[dict[str, Any]]:
    """Mean view bytes and neighbours per view at the start positions of ``random`` at the
    default spacing: what the world would send, without running anything."""
    import numpy as np

    from rlorca import make_scenario
    from rlorca.decision import DecisionParams
    from swarm.net.messages import pack_view
    from swarm.runtime.neighbourhood import Neighbourhoods

    from rlorca.dynamics.bicycle import BicycleParams
    from rlorca.policy import Policy, default_policy_path
    from rlorca.recovery import RecoveryParams
    from swarm.net.messages import unpack_view
    from swarm.runtime.agent import Agent, RunConfig

    rows = []
    hood = Neighbourhoods(DecisionParams().sensing_range)
    for n in sizes:
        sc = make_scenario("random", agents=n, seed=seed)
        pos = sc.starts[:, :2]
        public = np.concatenate([pos, np.zeros((n, 2))], axis=1)
        blocks = hood.blocks(pos, public)
        sizes_b = [len(pack_view(0, i, sc.starts[i], np.zeros(2), sc.goals[i], False, *blocks[i], 0.0))
                   for i in range(n)]
        costs = []  # [ms] the world's packing of one tick's views (World._publish_views less the puts)
        for _ in range(max(5, 2000 // n)):
            t0 = time.perf_counter()
            bl = hood.blocks(pos, public)
            for i in range(n):
                pack_view(0, i, sc.starts[i], public[i, 2:], sc.goals[i], False, *bl[i], 0.0)
            costs.append((time.perf_counter() - t0) * 1e3)
        # one agent process's Python work per view (Agent.answer: decode and check the view,
        # recovery, the decision, pack the action), for the agent with the median neighbours
        counts = np.array([len(b[0]) // 4 for b in blocks])
        a = int(np.argsort(counts)[n // 2])
        cfg = RunConfig("bench", n, "rl-orca", PERIOD, "realtime", BicycleParams(), DecisionParams(),
                        RecoveryParams(), Policy.load(default_policy_path()))
        answer: dict[float, list[float]] = {}
        unpack: list[float] = []
        for age in (0.0, OLD_VIEW):  # [s] how old the view is when it arrives (its "sent")
            agent, sent = Agent(None, cfg, a), []
            answer[age] = []
            for k in range(400):
                v = pack_view(k, a, sc.starts[a], np.zeros(2), sc.goals[a], False, *blocks[a],
                              time.time() - age)
                t0 = time.perf_counter()
                unpack_view(v, a, n)
                t1 = time.perf_counter()
                agent.answer([v], sent.append)
                t2 = time.perf_counter()
                if k >= 100:
                    unpack.append((t1 - t0) * 1e6)
                    answer[age].append((t2 - t1) * 1e6)
        rows.append({"n": n, "side": float(np.ptp(np.concatenate([sc.starts[:, :2], sc.goals]), axis=0).max()),
                     "neighbours": float(np.mean([len(b[0]) // 4 - 1 for b in blocks])),
                     "bytes_per_s": float(np.mean(sizes_b)) / PERIOD,
                     "pack_ms": float(np.median(costs)),
                     "answer_us": float(np.median(answer[0.0])),
                     "answer_old_us": float(np.median(answer[OLD_VIEW])),
                     "unpack_us": float(np.median(unpack))})
    return rows


def view_overhead() -> int:
    """Bytes of a view with no neighbour (each neighbour adds 4 + 32 bytes)."""
    import numpy as np

    from swarm.net.messages import pack_view

    return len(pack_view(0, 0, np.zeros(4), np.zeros(2), np.zeros(2), False, b"", b"", 0.0))


# -- the document ---------------------------------------------------------------------------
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


def fmt(v: Any, spec: str = ".1f", none: str = "-") -> str:
    return none if v is None else format(v, spec)


def render(results: list[dict[str, Any]], sweep: list[dict[str, Any]], args: argparse.Namespace,
           facts: dict[str, str], started: str, code: tuple[dict[str, Any], dict[str, Any]]) -> str:
    ok = [r for r in results if not r["failed"]]
    overhead = view_overhead()
    agents = " ".join(str(r["n"]) for r in results)
    L = [
        "# Runtime benchmark: N agent processes at 20 Hz",
        "",
        f"Measured {started} by `scripts/bench_runtime.py` (rerun it to refresh this file).",
        "",
        f"Command: `python scripts/bench_runtime.py --agents {agents} --seconds {args.seconds:g} "
        f"--seed {args.seed}`, which runs, for each N,",
        "",
        f"    {results[0]['command']}" if results else "",
        "",
        f"Machine: {facts['cpu']}, {facts['cores']} cores, {facts['memory']} RAM, Linux {facts['kernel']}; "
        f"Python {facts['python']}, eclipse-zenoh {facts['zenoh']}, numpy {facts['numpy']}, "
        f"msgpack {facts['msgpack']}. Every part (router, world, N "
        "agents, the launcher) is its own OS process on this one machine, over TCP loopback.",
        "",
        code_line(*code),
        "",
        f"Scenario: `{args.scenario}`, default spacing (4 diameters per agent: the square's side "
        "grows as sqrt(N), so density is fixed), method "
        f"`{args.method}` with the shipped policy, seed {args.seed}, {args.seconds:g} simulated seconds "
        f"= {round(args.seconds / PERIOD)} ticks at 20 Hz wall clock.",
        "",
        "## Latency and deadlines",
        "",
        "Per tick, from the world starting to publish the views to the last action of that tick "
        "received (the world's `summary.json`, `runtime.tick_latency_ms`, all ticks of the run). "
        "Deadline misses and late actions are the world's counts: a deadline miss is a live "
        "agent with no action meant for tick k when the 50 ms of tick k are over (a realtime "
        "agent that expects its answer to land late predicts ahead, and its answer to the view "
        "of tick t is meant for tick t + its lead, so an earlier answer can cover tick k); a late "
        "action is an answer that arrived after the tick it was meant for (its view's tick plus "
        "its lead) had been stepped (late actions per agent-tick: the share of the N x ticks views whose answer "
        "came late). The latency of a tick is measured to the last action received before its "
        "deadline that gave an agent an action for that tick; agents already covered by an "
        "earlier predicted answer add nothing to it, so with prediction it is not the round "
        "trip of that tick's views alone. Decision times are the agents' own `compute_us` "
        "(wall time of the decision in the agent, so time spent descheduled counts). The "
        "real-time factor is simulated over wall time while stepping (1.00: the world kept "
        "20 Hz).",
        "",
        "| agents | ticks | stepping wall time [s] (real-time factor) | p50 [ms] | p99 [ms] | max [ms] | deadline misses | per agent-tick | late actions (per agent-tick) | world overruns | decision p50 / p99 [us] | arrived | collisions |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in results:
        if r["failed"]:
            L.append(f"| {r['n']} | failed: see below | | | | | | | | | | | |")
            continue
        d = r["decision_us"] or {}
        L.append(f"| {r['n']} | {r['ticks']} | {r['wall_time']:.1f} ({r['ticks'] * PERIOD / r['wall_time']:.2f}) | "
                 f"{fmt(r['p50'], '.2f')} | {fmt(r['p99'], '.2f')} | "
                 f"{fmt(r['max'], '.2f')} | {r['deadline_misses']} | {fmt(r['miss_rate'], '.2%')} | "
                 f"{r['late_actions']} ({fmt(r['late_actions'] / (r['n'] * r['ticks']) if r['ticks'] else None, '.2%')}) | {r['world_overruns']} | {fmt(d.get('p50'), '.0f')} / "
                 f"{fmt(d.get('p99'), '.0f')} | {r['arrived']}/{r['n']} | {r['collisions']} |")
    L += [
        "",
        "## CPU, memory and bytes per agent",
        "",
        "Sampled from `/proc` every "
        f"{args.sample_interval:g} s; CPU is utime+stime over the stepping period (first to last "
        "sample inside it) in % of one core, and per agent per tick (CPU over the stepping period / ticks); idle agent "
        "CPU is the median rate of agents alive at least 3 s before the first tick, from 0.5 s "
        "after their token was seen to the first tick (a session and a loop with no views; in "
        "brackets how many agents qualified); RSS (`VmRSS`) is each agent's median over the "
        "stepping period, median over agents, and the largest single sample of any agent; PSS "
        "(`smaps_rollup`, shared library pages split between the processes that map them) once, "
        "mid-run. View bytes are the world's count of view payload bytes per agent per (simulated "
        "= wall) second; received and sent bytes are the kernel's counters (`ss -tinp`: "
        "`bytes_received`, `bytes_sent`) of each agent's TCP connection to the router, i.e. the "
        "views (sent: actions) with Zenoh's framing and whatever else Zenoh exchanges, per wall "
        "second between two readings taken 1 s after stepping started and 1.5 s before its end, "
        "median over agents. These are per wall second: when the world runs slower than real "
        "time (real-time factor under 1) it also sends fewer views per wall second. Neighbours "
        "per view is derived from the view bytes "
        f"({overhead} bytes of a view without neighbours, then 36 per neighbour), averaged over the "
        "run (agents crowd towards the middle on their way, so more than at the start).",
        "",
        "| agents | CPU/agent mean (max) [% core] | CPU/agent/tick [ms] | idle agent CPU [% core] | RSS/agent median (max) [MB] | PSS/agent [MB] | view bytes/agent/s | neighbours/view | TCP received bytes/agent/s | TCP sent bytes/agent/s |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in ok:
        nbrs = None if r["view_bytes"] is None else (r["view_bytes"] * PERIOD - overhead) / 36
        L.append(f"| {r['n']} | {fmt(r['cpu_mean'], '.2f')} ({fmt(r['cpu_max'], '.2f')}) | "
                 f"{fmt(r['cpu_ms_per_tick'], '.2f')} | {fmt(r['idle_cpu_pct'], '.2f')} ({r['idle_count']}) | "
                 f"{fmt(r['rss_median_mb'])} ({fmt(r['rss_max_mb'])}) | {fmt(r['pss_median_mb'])} | "
                 f"{fmt(r['view_bytes'], ',.0f')} | {fmt(nbrs, '.1f')} | {fmt(r['tcp_rx'], ',.0f')} | "
                 f"{fmt(r['tcp_tx'], ',.0f')} |")
    L += [
        "",
        "The rest of the machine during the stepping period (% of one core; the machine has "
        f"{facts['cores']} cores, so {100 * int(facts['cores'])} % in all). \"All parts\" adds the "
        "agents, world, router, launcher and this script's sampler; \"machine busy\" is all the "
        "machine's non-idle time: user, nice and system time of every process, interrupts and "
        "soft interrupts (loopback TCP is processed there) and time stolen by the hypervisor; "
        "\"others\" is user+nice+system time of processes that are not this run's (someone "
        "else's work on the machine; a few % either way, negative included, is the noise of "
        "subtracting jiffy counters read at slightly different moments).",
        "",
        "| agents | agents, all [%] | world [%] | router [%] | launcher [%] | sampler [%] | all parts [%] | machine busy [%] | irq+softirq [%] | steal [%] | others [%] | world RSS [MB] | router RSS [MB] |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in ok:
        all_agents = None if r["cpu_mean"] is None else r["cpu_mean"] * r["agents_sampled"]
        L.append(f"| {r['n']} | {fmt(all_agents)} | {fmt(r['world_cpu'])} | {fmt(r['router_cpu'])} | "
                 f"{fmt(r['launch_cpu'])} | {fmt(r['bench_cpu'])} | {fmt(r['ours_cpu'])} | "
                 f"{fmt(r['machine_cpu'])} | {fmt(r['irq_cpu'])} | {fmt(r['steal_cpu'])} | {fmt(r['others_cpu'])} | {fmt(r['world_rss_mb'])} | "
                 f"{fmt(r['router_rss_mb'])} |")
    L += [
        "",
        "## Start-up and the machine's load",
        "",
        "Join: wall time from starting `swarm launch` to the world's first tick (every agent "
        "alive). Agent start-up: from the agent process's exec (`/proc/PID/stat` starttime, 10 ms "
        "resolution) to its liveliness token seen by a Zenoh client of this script on the run's "
        "router; all N agents start at once, so this is start-up under contention for the "
        f"{facts['cores']} cores. Start-up CPU: CPU seconds an agent process had used when the "
        "first tick ran (interpreter, imports, session, configuration, policy), median over agents. "
        "Load: the 1-minute load average when the run started (after waiting up to "
        f"{args.load_wait:g} s for it to fall below {args.max_load:g}: after a big run it still "
        "reflects that run for minutes, as it averages the run queue over a minute) and the "
        "machine's busy CPU over the last 2 s before the run (after waiting up to "
        f"{args.busy_wait:g} s for it to be under {args.max_busy:g} % of a core). A run during "
        f"which other processes used more than {args.max_others:g} % of a core is run again (up "
        f"to {args.reruns} times) and the attempt with the least of that is kept (attempt column).",
        "",
        "| agents | join [s] | agent start-up median (max) [s] | start-up CPU/agent [s] | load at start | busy before [% core] | waited [s] | attempt |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in results:
        if r["failed"]:
            L.append(f"| {r['n']} | failed | | | {r['load1']:.2f} | {r['busy_before_pct']:.0f} | {r['waited_s']:.0f} | {r['attempt']} |")
            continue
        L.append(f"| {r['n']} | {r['join_s']:.1f} | {fmt(r['startup_median_s'], '.2f')} "
                 f"({fmt(r['startup_max_s'], '.2f')}) | {fmt(r['boot_cpu_median_s'], '.2f')} | "
                 f"{r['load1']:.2f} | {r['busy_before_pct']:.0f} | {r['waited_s']:.0f} | {r['attempt']}"
                 f"{attempts(r)} |")
    L += ["", "## Targets", ""]
    L += verdicts(results)
    cores = int(facts["cores"])
    burst = [r for r in ok if r["cpu_ms_per_tick"] is not None]
    if burst:
        L += ["", "## Where the time goes", "",
              "Every agent is woken by its view at about the same moment, and the "
              f"{cores} cores serve them one after another: while the machine keeps up "
              "(real-time factor 1), the CPU all N agents need for one tick divided by "
              f"{cores} estimates the time until the last answer is in (the world's own publishing "
              "comes on top). When the CPU of all parts nears the machine's "
              f"{100 * cores} %, the world (one process among N + 2, with no priority over the "
              "agents) falls behind too: ticks stretch (real-time factor under 1), and the "
              "latency no longer follows the estimate, since agents then answer old views with "
              "predicted actions that cover later ticks (see the definitions above).", ""]
        for r in burst:
            L.append(f"- N = {r['n']}: {r['n']} x {r['cpu_ms_per_tick']:.2f} ms of agent CPU per tick / "
                     f"{cores} cores = {r['n'] * r['cpu_ms_per_tick'] / cores:.1f} ms; measured p50 "
                     f"{fmt(r['p50'], '.1f')} ms, p99 {fmt(r['p99'], '.1f')} ms; all parts used "
                     f"{fmt(r['ours_cpu'], '.0f')} % of {100 * cores} %.")
    if sweep:
        L += [
            "",
            "## View bytes against N at fixed density, from geometry alone",
            "",
            "What the world would send each agent per second at the start positions of the same "
            "scenario (no processes run): an agent is told about the agents of the 3 x 3 block of "
            "cells one sensing range (5 m) wide around it, i.e. a 15 m square. While the arena's "
            "side is not much larger than that, the block holds a large share of the whole "
            "swarm, so the bytes grow with N; once it is, they stay flat. The packing column is the "
            "world's CPU time to cut the blocks and pack every view of one tick (median, this "
            "script's process, before the benchmark runs): work done inside the measured latency, "
            "before the last view is even sent. `answer()` is one agent's Python work per view "
            "(`swarm.runtime.agent.Agent.answer`: decode and check the view, recovery, the "
            "decision, pack the action; median over 300 views, the agent with the median "
            "neighbour count, standing at its start), for a view sent just now and for one sent "
            f"{OLD_VIEW * 1e3:.0f} ms ago (a realtime agent then rolls its own bicycle forward over "
            "the ticks its answer will take to land, before deciding). Compare it with the CPU "
            "an agent process really uses per tick above; the rest is Zenoh (receive and send, "
            "its threads), the wake-up of the agent's main thread and the kernel.",
            "",
            f"| agents | arena side [m] | neighbours/view (mean) | view bytes/agent/s | world: packing one tick's views [ms] | agent: answer() per fresh view [us] | per view {OLD_VIEW * 1e3:.0f} ms old [us] | of which decoding the view [us] |",
            "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for s in sweep:
            L.append(f"| {s['n']} | {s['side']:.1f} | {s['neighbours']:.1f} | {s['bytes_per_s']:,.0f} | "
                     f"{s['pack_ms']:.2f} | {s['answer_us']:.0f} | {s['answer_old_us']:.0f} | {s['unpack_us']:.0f} |")
    failed = [r for r in results if r["failed"]]
    if failed:
        L += ["", "## Failed runs", ""]
        for r in failed:
            L += [f"N = {r['n']}: launch exited with status {r['launch_status']}"
                  f"{' after the time allowed' if r['timed_out'] else ''}, {r.get('since_launch_s')} s after "
                  f"it started; {r.get('agents_found')} agent processes found, "
                  f"{r.get('agents_alive', '?')} seen alive. The end of its stderr and of the world's log:",
                  "", "```", (r["launch_stderr"].strip()[-1200:] or "(empty)"), "---",
                  (r.get("world_log_tail", "").strip()[-1200:] or "(empty)"), "```", ""]
    notes = []
    for r in results:
        if r.get("killed_leftovers") or r.get("leftovers_after"):
            notes.append(f"N = {r['n']}: processes left after the launch stopped, killed by pid: "
                         f"{r['killed_leftovers']}; still there: {r['leftovers_after']}.")
    if notes:
        L += ["", "## Clean-up", ""] + notes
    return "\n".join(L).rstrip() + "\n"


def attempts(r: dict[str, Any]) -> str:
    tried = r.get("others_by_attempt") or []
    if len(tried) < 2:
        return ""
    return " of " + str(len(tried)) + " (others: " + ", ".join(
        "failed" if o is None else f"{o:.0f} %" for o in tried) + ")"


def code_line(before: dict[str, Any], after: dict[str, Any]) -> str:
    line = f"Code: commit {before['commit']}"
    if before["dirty"]:
        line += f" with uncommitted changes to {', '.join(f'`{p}`' for p in before['dirty'])}"
    line += f" (swarm/ and rlorca/ fingerprint {before['fingerprint']})"
    if after["fingerprint"] == before["fingerprint"]:
        if after["commit"] != before["commit"]:
            line += (f"; commits made while the benchmark ran (to {after['commit']}) left swarm/ and "
                     "rlorca/ as they were (same fingerprint at the end)")
    else:
        changed = set(before["dirty"]) | set(after["dirty"])
        if after["commit"] != before["commit"]:
            changed |= set(subprocess.run(
                ["git", "diff", "--name-only", before["commit"], after["commit"], "--", "swarm", "rlorca"],
                cwd=ROOT, capture_output=True, text=True, check=False).stdout.split())
        line += (f"; **the code changed while the benchmark ran** (commit {after['commit']}, "
                 f"fingerprint {after['fingerprint']} at the end; files that differ: "
                 f"{', '.join(f'`{p}`' for p in sorted(changed)) or 'none listed'}), so later runs "
                 "may have measured different code")
    return line + "."


def verdicts(results: list[dict[str, Any]]) -> list[str]:
    by_n = {r["n"]: r for r in results}
    out = []
    for n, label in ((100, "Target"), (200, "Stretch")):
        r = by_n.get(n)
        if r is None:
            out.append(f"- {label} ({n} agent processes, p99 under 25 ms, no deadline misses or late actions): not measured.")
        elif r["failed"]:
            out.append(f"- {label} ({n} agent processes, p99 under 25 ms, no deadline misses or late actions): **not met**, the run failed.")
        else:
            met = r["p99"] is not None and r["p99"] < 25 and r["deadline_misses"] == 0 and r["late_actions"] == 0
            out.append(f"- {label} ({n} agent processes, p99 under 25 ms, no deadline misses or late actions): "
                       f"{'**met**' if met else '**not met**'}: p99 {fmt(r['p99'], '.2f')} ms, "
                       f"{r['deadline_misses']} deadline misses in {r['ticks']} ticks"
                       f"{', ' + str(r['late_actions']) + ' late actions' if r['late_actions'] else ''}"
                       f"{', ' + str(r['world_overruns']) + ' world overruns' if r['world_overruns'] else ''}.")
    ok = [r for r in results if not r["failed"] and r["view_bytes"]]
    if len(ok) >= 2:
        lo, hi = ok[0], ok[-1]
        out.append(f"- View bytes per agent per second from N = {lo['n']} to {hi['n']}: "
                   f"{lo['view_bytes']:,.0f} to {hi['view_bytes']:,.0f} "
                   f"(x{hi['view_bytes'] / lo['view_bytes']:.2f} for x{hi['n'] / lo['n']:g} agents); "
                   "see the geometry table below for why small swarms send less.")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[20, 50, 100, 200])
    parser.add_argument("--seconds", type=float, default=15.0, help="simulated seconds per run (--max-time)")
    parser.add_argument("--scenario", default="random")
    parser.add_argument("--method", default="rl-orca")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--join-timeout", type=float, default=600.0,
                        help="the world's --join-timeout [s] (default 600: 200 processes start slowly on 2 cores)")
    parser.add_argument("--sample-interval", type=float, default=1.0, help="[s] between /proc samples")
    parser.add_argument("--max-load", type=float, default=0.5)
    parser.add_argument("--load-wait", type=float, default=60.0, help="[s] at most, for the load to drop")
    parser.add_argument("--max-busy", type=float, default=25.0,
                        help="[%% of a core] then wait for the machine to be less busy than this over 2 s")
    parser.add_argument("--busy-wait", type=float, default=120.0, help="[s] at most, for that")
    parser.add_argument("--max-others", type=float, default=25.0,
                        help="[%% of a core] rerun an N if other processes used more than this during it")
    parser.add_argument("--reruns", type=int, default=2, help="at most this many reruns per N (default 2)")
    parser.add_argument("--sweep", type=int, nargs="*", default=[20, 50, 100, 200, 500, 1000, 2000],
                        help="N of the view-size table from geometry alone (none: skip it)")
    parser.add_argument("--keep", type=Path, help="keep the run directories here")
    parser.add_argument("--no-write", action="store_true", help="print, do not write docs/runtime.md")
    parser.add_argument("--render-from", type=Path, metavar="RESULTS.json",
                        help="write the document again from the results.json that --keep kept; run nothing")
    args = parser.parse_args()
    if args.render_from is not None:
        saved = json.loads(args.render_from.read_text())
        text = render(saved["results"], saved["sweep"], argparse.Namespace(**saved["args"]),
                      saved["facts"], saved["started"], tuple(saved["code"]))
        print(text)
        if not args.no_write:
            DOC.write_text(text)
        return 0

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even if started with SIGINT ignored
    started = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    base = Path(tempfile.mkdtemp(prefix="bench_runtime.")) if args.keep is None else args.keep
    base.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    sweep: list[dict[str, Any]] = []
    code_before = code_state()
    try:
        sweep = view_sweep(args.sweep, args.seed) if args.sweep else []
        for n in args.agents:
            t0 = time.monotonic()
            r = run_one(n, args, base)
            tried = [r]
            while (not r["failed"] and (r.get("others_cpu") or 0) > args.max_others
                   and len(tried) <= args.reruns):
                log(f"N={n}: other processes used {r['others_cpu']:.0f} % of a core during the run; "
                    "running it again")
                again = run_one(n, args, base, attempt=len(tried) + 1)
                tried.append(again)
                if not again["failed"] and (again.get("others_cpu") or 0) < r["others_cpu"]:
                    r = again
            r["others_by_attempt"] = [None if t["failed"] else t.get("others_cpu") for t in tried]
            results.append(r)
            if r["failed"]:
                log(f"N={n}: FAILED (launch status {r['launch_status']}) after {time.monotonic() - t0:.0f} s")
            else:
                log(f"N={n}: p50 {r['p50']} ms, p99 {r['p99']} ms, max {r['max']} ms, "
                    f"{r['deadline_misses']} misses, {r['late_actions']} late, {r['world_overruns']} overruns, "
                    f"CPU/agent {fmt(r['cpu_mean'], '.2f')} %, world {r['world_cpu']} %, "
                    f"RSS/agent {fmt(r['rss_median_mb'])} MB, {r['view_bytes']} B/agent/s "
                    f"({time.monotonic() - t0:.0f} s)")
    except KeyboardInterrupt:
        log("interrupted; every process of the run has been stopped")
        return 130
    finally:
        saved = {"started": started, "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
                 "facts": machine_facts(), "sweep": sweep, "code": [code_before, code_state()],
                 "results": results}
        (base / "results.json").write_text(json.dumps(saved, indent=1, default=str))
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
        else:
            log(f"run directories and results.json kept in {base}")
    text = render(results, sweep, args, saved["facts"], started, tuple(saved["code"]))
    print(text)
    if not args.no_write:
        DOC.write_text(text)
        log(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

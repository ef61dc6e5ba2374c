"""Sampling a running launch from the outside: ``/proc`` (CPU, RSS, PSS, start times, the
process tree), ``ss`` (each agent's TCP bytes), the machine's busy time, a Zenoh client
timestamping the agents' liveliness tokens, and the launch's own JSON lines."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

CLK_TCK = os.sysconf("SC_CLK_TCK")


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


# -- where an agent process's CPU goes, thread by thread -----------------------------------
def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of each thread of ``pid`` so far, summed by what the thread is: "main"
    (the Python main thread: the loop, decoding, the decision), and the others by their
    name (``/proc/PID/task/TID/comm``, trailing digits dropped: Zenoh's runtime threads,
    the agent's waker). The scheduler's own count of the thread's time on a CPU
    (``/proc/PID/task/TID/schedstat``, ns), where the kernel has it; else ``stat``'s
    utime+stime, in clock ticks (10 ms) per thread, which read the short bursts of Zenoh's
    threads 15 to 25 % low (20 agents on this machine, 2026-12-18)."""
    out: dict[str, float] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                name = f.read().strip()
            cpu = _schedstat_s(pid, tid)
            if cpu is None:
                with open(f"/proc/{pid}/task/{tid}/stat", "rb") as f:
                    raw = f.read().decode(errors="replace")
                rest = raw[raw.rfind(")") + 2:].split()
                cpu = (int(rest[11]) + int(rest[12])) / CLK_TCK
        except (OSError, ValueError, IndexError):
            continue
        kind = "main" if tid == str(pid) else name.rstrip("0123456789-_") or name
        out[kind] = out.get(kind, 0.0) + cpu
    return out


def _schedstat_s(pid: int, tid: str) -> float | None:
    """[s] the thread's time on a CPU (schedstat's first field, ns), or None without it."""
    try:
        with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
            return int(f.read().split()[0]) * 1e-9
    except (OSError, ValueError, IndexError):
        return None


def thread_split(readings: list[tuple[float, dict[int, dict[str, float]]]],
                 ticks_per_s: float) -> dict[str, float] | None:
    """[ms of CPU per agent per tick] by thread kind, mean over the agents read both times,
    between the two ``readings`` (time, {pid: thread_cpu(pid)}); None without two."""
    if len(readings) != 2 or not ticks_per_s > 0:
        return None
    (ta, a), (tb, b) = readings
    if tb <= ta:
        return None
    pids = [pid for pid in a if pid in b]
    if not pids:
        return None
    total: dict[str, float] = {}
    for pid in pids:
        for kind, cpu in b[pid].items():
            total[kind] = total.get(kind, 0.0) + cpu - a[pid].get(kind, 0.0)
    ticks = (tb - ta) * ticks_per_s
    return {kind: 1e3 * cpu / len(pids) / ticks for kind, cpu in sorted(total.items(), key=lambda kv: -kv[1])}

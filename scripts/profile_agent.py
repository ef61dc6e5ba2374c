#!/usr/bin/env python3
"""Where an agent process's time goes: py-spy on one agent of a running ``swarm launch``,
or (``--cpu``) the CPU time of each part of every agent's work.

    python scripts/profile_agent.py [--agents 20] [--agent 7] [--seconds 4] [--echo]
    python scripts/profile_agent.py --cpu [--agents 20] [--seconds 10] [--echo]

``--cpu`` runs the launch with ``scripts/runtime_bench/cpu_hook.py`` installed as
``sitecustomize`` in the agent processes: each part of the main loop's work (taking the
samples, decoding the view, recovery, planning the lead, the decision (with the roll-forward), the diagnostics
record, packing and putting the action, ...) is timed with the thread's own CPU clock, so
a part never counts time its thread spent waiting for a core, and a table gives each
part's CPU per call (median over every agent's calls after its first 10) and per tick.

Starts ``swarm launch --scenario random --agents N --clock realtime --headless`` (with
``--echo-agents`` for the echo floor), waits for the world to step, samples agent
``--agent``'s threads with ``py-spy record --native`` for ``--seconds`` and sorts the main
thread's samples into the parts of an agent's work (waiting in Zenoh's channel, taking the
samples, decoding the view, planning the lead, the decision, ...). py-spy samples the wall
clock: on a loaded machine a part also counts the time its thread waited for a core while
in it. Needs py-spy (``pip install py-spy``, the ``profile`` extra) and permission to
ptrace the agent (same user). Prints a Markdown table; ``--raw FILE`` keeps the samples.
"""

from __future__ import annotations

import argparse
import collections
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (part, what identifies it in a main-thread stack), the first that matches wins
PARTS = (
    ("decoding and checking the view", ("unpack_view",)),
    ("planning the lead (realtime prediction)", ("Agent._predict",)),
    ("the decision (rlorca.decision.decide)", ("decide (rlorca",)),
    ("recovery and route", ("update_one", "Recovery", "RouteFollower", "policy_goal")),
    ("the view's digest (for a resumed world)", ("_digest",)),
    ("packing the action", ("pack_action",)),
    ("answer(): the rest", ("Agent.answer",)),
    ("taking the samples from Zenoh's channel", ("_take",)),
    ("waiting for a view (blocked in Zenoh's channel)", ("recv",)),
    ("the loop's checks (run ended, launcher, world)", ("Agent._loop",)),
)


def part_of(frames: list[str]) -> str:
    stack = ";".join(frames)
    for name, marks in PARTS:
        if any(mark in stack for mark in marks):
            return name
    return "elsewhere"


def summarise(raw: Path) -> tuple[int, collections.Counter]:
    """Main-thread samples of py-spy's raw (collapsed) output, by part."""
    parts: collections.Counter = collections.Counter()
    total = 0
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = stack.split(";")
        if not any(f.startswith("_run_module_as_main") for f in frames):
            continue  # Zenoh's threads, the waker
        parts[part_of(frames)] += int(count)
        total += int(count)
    return total, parts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=20)
    parser.add_argument("--agent", type=int, default=7, help="the agent to sample (default 7; not with --cpu)")
    parser.add_argument("--seconds", type=float, default=4.0, help="[s] of sampling")
    parser.add_argument("--rate", type=int, default=200, help="samples per second (default 200)")
    parser.add_argument("--echo", action="store_true", help="profile an echo agent (the floor)")
    parser.add_argument("--raw", type=Path, help="keep py-spy's raw samples here")
    parser.add_argument("--cpu", action="store_true",
                        help="time each part of every agent's work with its thread's CPU clock instead")
    args = parser.parse_args()
    if args.cpu:  # every agent
        return cpu_parts(args)
    if not 0 <= args.agent < args.agents:
        parser.error(f"--agent must be 0 to {args.agents - 1}")
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        print("profile_agent: py-spy is not installed: pip install py-spy", file=sys.stderr)
        return 2
    out = Path(tempfile.mkdtemp(prefix="profile_agent."))
    raw = args.raw or out / "samples.txt"
    cmd = [sys.executable, "-m", "swarm", "launch", "--scenario", "random", "--agents", str(args.agents),
           "--seed", "1", "--clock", "realtime", "--headless", "--max-time", f"{args.seconds + 600:g}",
           "--out", str(out / "run"), *(["--echo-agents"] if args.echo else [])]
    launch = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              stdin=subprocess.DEVNULL, text=True)
    try:
        for line in launch.stdout:  # the metrics lines: wait for stepping
            try:
                if json.loads(line).get("tick", 0) > 20:
                    break
            except ValueError:
                continue
        threading.Thread(target=launch.stdout.read, daemon=True).start()  # never let the pipe fill
        pid = _agent_pid(launch.pid, args.agent)
        subprocess.run([spy, "record", "--pid", str(pid), "--native", "--rate", str(args.rate),
                        "--duration", f"{args.seconds:g}", "--format", "raw", "-o", str(raw)],
                       check=True, capture_output=True)
    finally:
        launch.terminate()  # swarm launch stops every part it started
        try:
            launch.wait(timeout=30)
        except subprocess.TimeoutExpired:
            launch.kill()
    total, parts = summarise(raw)
    waiting = parts.get("waiting for a view (blocked in Zenoh's channel)", 0)
    busy = total - waiting
    print(f"Agent {args.agent} of {args.agents} ({'echo' if args.echo else 'real'} agents), "
          f"{total} samples of its main thread, {busy} not blocked in Zenoh's channel:\n")
    print("| part of the main thread's time | samples | share of the samples not blocked |")
    print("| --- | ---: | ---: |")
    for name, count in parts.most_common():
        share = "-" if name.startswith("waiting") else f"{100 * count / max(busy, 1):.1f} %"
        print(f"| {name} | {count} | {share} |")
    if args.raw is None:
        shutil.rmtree(out, ignore_errors=True)
    return 0


SKIP = 10  # [calls] an agent's first calls of a part (imports, first use, caches) are left out


def cpu_parts(args: argparse.Namespace) -> int:
    """``--cpu``: the launch to its end, every agent's parts timed; prints the table."""
    import os
    import statistics

    out = Path(tempfile.mkdtemp(prefix="profile_agent."))
    (out / "hook").mkdir()
    (out / "parts").mkdir()
    shutil.copy(ROOT / "scripts" / "runtime_bench" / "cpu_hook.py", out / "hook" / "sitecustomize.py")
    env = dict(os.environ, AGENT_CPU_PARTS=str(out / "parts"),
               PYTHONPATH=os.pathsep.join([str(out / "hook"), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    ticks = round(args.seconds / 0.05)
    cmd = [sys.executable, "-m", "swarm", "launch", "--scenario", "random", "--agents", str(args.agents),
           "--seed", "1", "--clock", "realtime", "--headless", "--max-time", f"{args.seconds:g}",
           "--out", str(out / "run"), *(["--echo-agents"] if args.echo else [])]
    try:
        subprocess.run(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, check=True)
        summary = json.loads((out / "run" / "summary.json").read_text())
        ticks = int(summary["ticks"]) or ticks
        records = [json.loads(f.read_text()) for f in sorted((out / "parts").glob("*.json"))]
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if not records:
        print("profile_agent: no agent wrote its parts", file=sys.stderr)
        return 1
    for record in records:  # answer()'s own lines: its total less the parts it called
        parts = record["parts"]
        inside = ("decode the view", "brake", "recovery", "policy goal", "detour", "planning the lead", "nudge",
                  "decide", "summary record", "diagnostics record", "pack the action",
                  "put the action")
        total = parts.get("answer()", [])
        called = sum(sum(parts.get(p, [])) for p in inside)
        if total:
            parts["answer(): its own lines"] = [(sum(total) - called) // len(total)] * len(total)
    names = sorted({p for r in records for p in r["parts"]},
                   key=lambda p: -sum(sum(r["parts"].get(p, [])[SKIP:]) for r in records))
    print(f"{len(records)} {'echo' if args.echo else 'real'} agents of {args.agents}, {ticks} ticks; "
          f"CPU time of each agent's main thread in each part (after each agent's first {SKIP} calls):\n")
    print("| part | calls per tick | CPU per call, median [us] | CPU per tick, mean over agents [us] |")
    print("| --- | ---: | ---: | ---: |")
    for name in names:
        skip = 0 if name.startswith("gc") else SKIP  # a few passes a run: every one counts
        calls = [x for r in records for x in r["parts"].get(name, [])[skip:]]
        if not calls:
            continue
        per_tick = statistics.fmean(sum(r["parts"].get(name, [])[skip:]) for r in records) / max(ticks - skip, 1)
        count = statistics.fmean(len(r["parts"].get(name, [])) for r in records) / ticks
        print(f"| {name} | {count:.2f} | {statistics.median(calls) / 1e3:.1f} | {per_tick / 1e3:.1f} |")
    return 0


def _agent_pid(launch_pid: int, agent: int, timeout: float = 60.0) -> int:
    """The pid of ``swarm agent ... --id AGENT`` under the launch."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ps = subprocess.run(["ps", "-eo", "pid=,ppid=,args="], capture_output=True, text=True).stdout
        for line in ps.splitlines():
            pid, ppid, *rest = line.split(None, 2)
            words = rest[0].split() if rest else []
            if int(ppid) == launch_pid and "agent" in words and "--id" in words \
                    and words[words.index("--id") + 1] == str(agent):
                return int(pid)
        time.sleep(0.5)
    raise SystemExit(f"profile_agent: no agent {agent} found under the launch")


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The robustness table: the networked runtime under injected latency and drops.

For each scenario (default: flower 20 and circle 42), each one-way latency (default 0, 20,
50, 100 ms, jitter a fifth of it) and each drop rate (default 0, 5, 10, 20 %), one
``swarm launch --clock realtime --headless`` run (a router, the world, one process per
agent) with ``--latency L --jitter L/5 --drop P --seed S`` per seed (default 0 and 1: the
seed draws the injected delays and drops, so each seed is another draw of the same cell);
the table reports, per cell over its seeds, the runs that were clean (no contact, everyone
home), collisions, arrivals, minimum clearance, mean and worst extra time, deadline misses
and the messages dropped, and writes docs/robustness.md with the exact command. Runs are one after another
(each one is already as many processes as agents). Realtime runs depend on the machine's
load: the script waits for a quiet machine before each run and records the load. A run
left finished under ``--out`` by the same code (commit, and any change under rlorca/ and
swarm/) is reused, so an interrupted table resumes; anything else is run again.

    python scripts/robustness.py [--scenarios flower:20 circle:42] [--latency 0 20 50 100]
                                 [--drop 0 0.05 0.1 0.2] [--seeds 0 1] [--out runs/robustness]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "robustness.md"
TARGET = "no collision up to 50 ms and 10 % drop, with every agent arriving"


def wait_for_quiet(limit: float = 3.0, patience: float = 15.0) -> float:
    """Wait up to ``patience`` seconds for the 1-minute load to fall below ``limit`` (the
    average lags: right after a run it still counts that run's processes)."""
    end = time.monotonic() + patience
    while os.getloadavg()[0] > limit and time.monotonic() < end:
        time.sleep(2.0)
    return os.getloadavg()[0]


def code_version() -> str:
    """The commit and, if the tree has changes under rlorca/ or swarm/, a digest of them:
    a finished run is only reused by a table made from the same code."""
    import hashlib

    def git(*argv: str) -> str:
        return subprocess.run(["git", *argv], cwd=ROOT, capture_output=True, text=True, check=False).stdout

    head = git("rev-parse", "HEAD").strip() or "unknown"
    changes = git("diff", "HEAD", "--", "rlorca", "swarm")
    return head + ("+" + hashlib.sha256(changes.encode()).hexdigest()[:12] if changes else "")


def run_one(name: str, agents: int, latency: float, drop: float, seed: int, out: Path) -> dict:
    run_dir = out / f"{name}{agents}-lat{latency:g}-drop{drop:g}-s{seed}"
    marker = run_dir / "code-version.txt"
    if (run_dir / "summary.json").exists() and marker.exists() and marker.read_text().strip() == code_version():
        done = json.loads((run_dir / "summary.json").read_text())
        if done.get("stop_reason") != "interrupted":
            return done  # a resumable table: finished runs of the same code are kept
    if run_dir.exists():
        subprocess.run(["rm", "-rf", str(run_dir)], check=True)
    argv = [sys.executable, "-m", "swarm", "launch", "--scenario", name, "--agents", str(agents),
            "--latency", f"{latency:g}", "--jitter", f"{latency / 5:g}", "--drop", f"{drop:g}",
            "--seed", str(seed), "--headless", "--join-timeout", "180", "--out", str(run_dir)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run(argv, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True, timeout=900)
    if done.returncode != 0:
        raise RuntimeError(f"{shlex.join(argv)} failed ({done.returncode}): {done.stderr[-2000:]}")
    marker.write_text(code_version() + "\n")
    return json.loads((run_dir / "summary.json").read_text())


def fmt(value, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["flower:20", "circle:42"], metavar="NAME:N")
    parser.add_argument("--latency", type=float, nargs="+", default=[0, 20, 50, 100], metavar="MS")
    parser.add_argument("--drop", type=float, nargs="+", default=[0, 0.05, 0.1, 0.2], metavar="P")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], metavar="S")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "robustness")
    parser.add_argument("--no-write", action="store_true", help="print the table, do not write the doc")
    args = parser.parse_args()
    scenarios = []
    for spec in args.scenarios:
        name, _, n = spec.partition(":")
        scenarios.append((name, int(n)))
    args.out.mkdir(parents=True, exist_ok=True)
    total = len(scenarios) * len(args.latency) * len(args.drop) * len(args.seeds)
    rows, loads, started = [], [], time.monotonic()
    count = 0
    for name, agents in scenarios:
        for latency in args.latency:
            for drop in args.drop:
                runs = []
                for seed in args.seeds:
                    count += 1
                    load = wait_for_quiet()
                    loads.append(load)
                    print(f"[{count}/{total}] {name} {agents}, latency {latency:g} ms, drop {drop:.0%}, "
                          f"seed {seed} (load {load:.2f}, {time.monotonic() - started:.0f} s so far)",
                          file=sys.stderr, flush=True)
                    runs.append(run_one(name, agents, latency, drop, seed, args.out))
                rows.append((name, agents, latency, drop, runs))
    lines = [
        "| scenario | latency [ms] | jitter [ms] | drop | clean runs | collisions | arrived | min clearance [m] | "
        "mean extra [s] | worst extra [s] | deadline misses per run | dropped per run | stops |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    met = True
    clean_total = runs_total = 0
    for name, agents, latency, drop, runs in rows:
        clean = sum(s["collisions"] == 0 and s["arrived"] == s["agents"] for s in runs)
        clean_total += clean
        runs_total += len(runs)
        if latency <= 50 and drop <= 0.1 and clean < len(runs):
            met = False
        collisions = sum(s["collisions"] for s in runs)
        coll = f"**{collisions}**" if collisions else "0"
        extras = [s["mean_extra_time"] for s in runs if s.get("mean_extra_time") is not None]
        worst = [s["max_extra_time"] for s in runs if s.get("max_extra_time") is not None]
        stops = ", ".join(sorted({s["stop_reason"] for s in runs}))
        lines.append(
            f"| {name} {agents} | {latency:g} | {latency / 5:g} | {drop:.0%} | {clean}/{len(runs)} | {coll} | "
            f"{sum(s['arrived'] for s in runs)}/{sum(s['agents'] for s in runs)} | "
            f"{fmt(min(s['min_clearance'] for s in runs))} | "
            f"{fmt(sum(extras) / len(extras) if extras else None, '.2f')} | {fmt(max(worst) if worst else None, '.2f')} | "
            f"{sum(s['deadline_misses'] for s in runs) / len(runs):.0f} | "
            f"{sum(s['runtime']['faults']['drops_injected'] for s in runs) / len(runs):.0f} | {stops} |")
    command = "python scripts/robustness.py " + shlex.join(sys.argv[1:])
    body = "\n".join([
        "# Robustness under injected latency and drops",
        "",
        f"Made by `{command.strip()}` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M UTC}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}; "
        f"{time.monotonic() - started:.0f} s in all; 1-minute load before the runs "
        f"{min(loads):.2f} to {max(loads):.2f}.",
        "",
        "Every run is `swarm launch --clock realtime` (a router, the world, one OS process per agent, "
        "20 Hz) with `--latency L --jitter L/5 --drop P`: every view (world to agent) and every action "
        "(agent to world) is delayed by L ± L/5 (uniform) and dropped with probability P, seeded by "
        f"`--seed S`, one run per seed of {', '.join(map(str, args.seeds))} in every cell. The agents "
        "predict where the snapshot will be when their answer lands (docs/protocol.md, \"stale data\"); "
        "the world applies each action at the tick it was meant for, holds the last one for at most "
        "`hold_ticks` (2) ticks when none is meant for the tick, then brakes that vehicle. Clean: no contact and every agent home. Collisions, arrivals and "
        "misses are summed over the cell's runs, the clearance is the smallest, the mean extra time "
        "(arrival time minus the straight-line time at top speed) is the mean of the runs' means. "
        "A realtime run is not repeatable to the bit (it depends on the machine's timing and load).",
        "",
        *lines,
        "",
        f"Clean runs: {clean_total} of {runs_total}. Target ({TARGET}): "
        f"**{'met' if met else 'not met'}** in these runs.",
        "",
    ])
    print(body)
    if not args.no_write:
        DOC.write_text(body)
        print(f"wrote {DOC}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""Benchmark: the networked realtime runtime with a mixed fleet against a bicycle fleet.

Runs ``swarm launch --scenario random --agents N --clock realtime --headless`` for each fleet
of ``--fleets`` (default: ``bicycle`` and ``mix``, the three models in turn by id, each agent
deciding with its own model's policy and linearisation), the fleets **alternating** run by
run, ``--reps`` times each, so that whatever else loads the machine falls on both alike. Each
run's world ``summary.json`` gives the per-tick latency (``runtime.tick_latency_ms``: the
world starting to publish the views to the last action of that tick received), the agents'
decision times, deadline misses and late actions; the 1-minute load average is read before
every run. Writes a markdown page (``--out``, default docs/runtime-fleets.md):

    python scripts/bench_fleets.py [--agents 20] [--reps 5] [--seconds 10]

The ratio that matters is the mixed fleet's median p50 latency over the bicycle fleet's, both
measured in the same session; absolute figures on this shared machine depend on its load.
Every ``swarm launch`` it starts ends within its own run (``--max-time``) or is stopped by
SIGINT and then killed after ``--timeout`` seconds; its children are swarm launch's to stop.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

FLEET_OPTIONS = {
    "bicycle": ["--dynamics", "bicycle"],
    "mix": ["--dynamics", "mix"],
    "mix-radii": ["--dynamics", "mix", "--radius", "0.2:0.4"],
}
"""The fleets a run may have, by name: their ``swarm launch`` options."""


def load_average() -> float:
    """The 1-minute load average (``/proc/loadavg``)."""
    return float(Path("/proc/loadavg").read_text().split()[0])


def launch(fleet: str, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """One ``swarm launch`` of ``fleet``; its summary's figures, and the load before it."""
    cmd = [sys.executable, "-m", "swarm", "launch", "--scenario", "random", "--agents", str(args.agents),
           "--seed", str(args.seed), "--clock", "realtime", "--headless", "--max-time", f"{args.seconds:g}",
           *FLEET_OPTIONS[fleet], "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    load = load_average()
    started = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=args.timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # swarm launch stops its router, world and agents
        try:
            _, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    except BaseException:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
        raise
    row: dict[str, Any] = {"fleet": fleet, "load": load, "wall": time.monotonic() - started,
                           "exit": proc.returncode,
                           "command": "swarm launch " + shlex.join(cmd[4:]).replace(str(out), "DIR")}
    summary_path = out / "summary.json"
    if proc.returncode != 0 or not summary_path.exists():
        row["error"] = (err or "").strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
        return row
    s = json.loads(summary_path.read_text())
    rt = s.get("runtime") or {}
    lat, dec = rt.get("tick_latency_ms") or {}, rt.get("decision_us") or {}
    row.update(ticks=s["ticks"], p50=lat.get("p50"), p99=lat.get("p99"), max=lat.get("max"),
               decision_p50=dec.get("p50"), decision_p99=dec.get("p99"), misses=s["deadline_misses"],
               late=rt.get("late_actions"), overruns=rt.get("world_overruns"), collisions=s["collisions"],
               arrived=s["arrived"], agents=s["agents"], dynamics=sorted(set(s.get("dynamics") or ["bicycle"])),
               model_policies=sorted((s.get("model_policies") or {}).keys()))
    return row


def number(value: Any, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def render(rows: list[dict[str, Any]], args: argparse.Namespace, argv: list[str], started: str) -> str:
    fleets = list(dict.fromkeys(r["fleet"] for r in rows))
    ok = {f: [r for r in rows if r["fleet"] == f and "error" not in r] for f in fleets}

    def median(fleet: str, key: str) -> float | None:
        values = [r[key] for r in ok[fleet] if r.get(key) is not None]
        return statistics.median(values) if values else None

    base = fleets[0]
    out = ["# Realtime latency: a mixed fleet against a bicycle fleet", "",
           "Generated by `scripts/bench_fleets.py`; every figure is read from a run's summary.json. "
           "Do not edit it by hand: rerun the command.", "",
           f"- command: `python scripts/bench_fleets.py{' ' + shlex.join(argv) if argv else ''}`",
           f"- each run: `{rows[0]['command']}` with the fleet's options: "
           + "; ".join(f"{f}: `{' '.join(FLEET_OPTIONS[f])}`" for f in fleets),
           f"- {args.reps} runs per fleet, the fleets alternating run by run; started {started}",
           f"- machine: {os.cpu_count()} CPUs, shared; the 1-minute load average before the runs: "
           f"{min(r['load'] for r in rows):.1f} to {max(r['load'] for r in rows):.1f}", "",
           "Latency per tick: the world starting to publish the views to the last action of that tick "
           "received (`runtime.tick_latency_ms`, docs/runtime.md). A deadline miss is a live agent "
           "with no action meant for a tick when its 50 ms are over.", "",
           "| run | fleet | load before | ticks | p50 [ms] | p99 [ms] | max [ms] | decision p50 / p99 [µs] "
           "| deadline misses | late actions | world overruns | arrived | contacts |",
           "| ---: | --- | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
    for i, r in enumerate(rows, 1):
        if "error" in r:
            out.append(f"| {i} | {r['fleet']} | {r['load']:.1f} | failed: {' '.join(r['error'])} "
                       "| | | | | | | | | |")
            continue
        out.append(f"| {i} | {r['fleet']} | {r['load']:.1f} | {r['ticks']} | {number(r['p50'])} | "
                   f"{number(r['p99'])} | {number(r['max'])} | {number(r['decision_p50'], 0)} / "
                   f"{number(r['decision_p99'], 0)} | {r['misses']} | {number(r['late'])} | "
                   f"{number(r['overruns'])} | {r['arrived']}/{r['agents']} | {r['collisions']} |")
    out += ["", "## Side by side (medians over each fleet's runs)", "",
            "| fleet | runs | p50 [ms] | p99 [ms] | decision p50 [µs] | deadline misses (all runs) | "
            f"p50 against {base} |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for f in fleets:
        p50, ref = median(f, "p50"), median(base, "p50")
        ratio = "–" if p50 is None or not ref else f"{p50 / ref:.2f}"
        out.append(f"| {f} | {len(ok[f])} | {number(p50)} | {number(median(f, 'p99'))} | "
                   f"{number(median(f, 'decision_p50'), 0)} | {sum(r['misses'] for r in ok[f])} | {ratio} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=20)
    parser.add_argument("--reps", type=int, default=5, help="runs per fleet (default 5)")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fleets", nargs="+", choices=list(FLEET_OPTIONS), default=["bicycle", "mix"])
    parser.add_argument("--timeout", type=float, default=120.0, help="[s] wall time before a run is stopped")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "runtime-fleets.md")
    args = parser.parse_args(argv)
    if args.agents < 1 or args.reps < 1 or not args.seconds > 0:
        parser.error("--agents and --reps must be 1 or more, --seconds positive")
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-fleets-") as tmp:
        for rep in range(args.reps):
            for fleet in args.fleets:
                row = launch(fleet, args, Path(tmp) / f"{fleet}-{rep}")
                rows.append(row)
                print(f"[{len(rows)}/{args.reps * len(args.fleets)}] {fleet}: load {row['load']:.1f}, "
                      + (f"p50 {number(row.get('p50'))} ms, p99 {number(row.get('p99'))} ms, "
                         f"{row.get('misses')} deadline misses" if "error" not in row else f"failed: {row['error']}"),
                      file=sys.stderr)
    args.out.write_text(render(rows, args, argv, started))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

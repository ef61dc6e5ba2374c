#!/usr/bin/env python3
"""Benchmark: what ``--diagnostics off|summary|full`` costs, at N agents (docs/diagnostics.md).

1. The log: ``swarm eval --scenario random --agents N --diagnostics LEVEL`` for each level;
   the size of ``trajectory.mcap`` (zstd-compressed, as written) and, against ``off``, the
   bytes a level adds per agent and tick.
2. The world: ``swarm launch --scenario random --agents N --clock realtime --max-time T
   --diagnostics LEVEL``, ``--repeat`` times per level (interleaved, so a change of the
   machine's load falls on every level alike); the world's own CPU time per tick stepped
   (summary.json ``runtime.world_cpu_ms_per_tick``: ``time.process_time`` over the stepping,
   every thread of the world's process), as a share of the 50 ms realtime tick.

    python scripts/bench_diagnostics.py [--agents 50] [--max-time 20] [--repeat 3]

Prints a Markdown table; the runs go to a temporary directory, removed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEVELS = ("off", "summary", "full")
TICK_MS = 50.0  # [ms] the realtime tick


def swarm(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(ROOT), os.environ.get("PYTHONPATH")))))
    ran = subprocess.run([sys.executable, "-m", "swarm", *args], cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=1800)
    if ran.returncode != 0:
        raise SystemExit(f"swarm {' '.join(args)} failed:\n{ran.stderr[-2000:]}")
    return ran


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=50)
    parser.add_argument("--max-time", type=float, default=20.0, help="[s] simulated, per launch")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    n = args.agents
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        sizes, ticks = {}, {}
        for level in LEVELS:
            out = tmp / f"eval-{level}"
            swarm("eval", "--scenario", "random", "--agents", str(n), "--seed", str(args.seed),
                  "--diagnostics", level, "--headless", "--out", str(out), cwd=tmp)
            sizes[level] = (out / "trajectory.mcap").stat().st_size
            ticks[level] = json.loads((out / "summary.json").read_text())["ticks"]
        cpu: dict[str, list[float]] = {level: [] for level in LEVELS}
        misses: dict[str, list[int]] = {level: [] for level in LEVELS}
        for rep in range(args.repeat):
            for level in LEVELS:
                out = tmp / f"launch-{level}-{rep}"
                swarm("launch", "--scenario", "random", "--agents", str(n), "--seed", str(args.seed),
                      "--max-time", str(args.max_time), "--diagnostics", level, "--headless",
                      "--out", str(out), cwd=tmp)
                summary = json.loads((out / "summary.json").read_text())
                cpu[level].append(summary["runtime"]["world_cpu_ms_per_tick"])
                misses[level].append(summary["deadline_misses"])
    print(f"random, {n} agents, seed {args.seed}; eval: {ticks['off']} ticks; launch: realtime, "
          f"{args.max_time:g} s simulated, {args.repeat} runs per level (interleaved)\n")
    print("| level | trajectory.mcap | added per agent and tick | world CPU per tick (runs) | median | "
          "share of the 50 ms tick | added to it | deadline misses |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    base = statistics.median(cpu["off"])
    for level in LEVELS:
        added = (sizes[level] - sizes["off"]) / (n * ticks[level])
        median = statistics.median(cpu[level])
        print(f"| {level} | {sizes[level] / 1e6:.2f} MB | {added:.1f} B | "
              f"{', '.join(f'{c:.2f}' for c in cpu[level])} ms | {median:.2f} ms | {median / TICK_MS:.1%} | "
              f"{(median - base) / TICK_MS:+.1%} | {', '.join(map(str, misses[level]))} |")


if __name__ == "__main__":
    main()

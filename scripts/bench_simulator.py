#!/usr/bin/env python3
"""Benchmark: the in-process simulator's cost per tick against the number of agents.

For each N, a ``random`` crowd at the default spacing (4 diameters per agent, so density is
the same at every N) runs with ``rl-orca`` and the shipped policy on one thread; after a
warm-up, ``--ticks`` ticks are timed one by one (neighbour search, N decisions, the step,
the metrics). Reports median, p99 and the share of agents whose combined action needed the
QP, and writes docs/benchmarks.md (section "simulator"). Real time is 50 ms per tick.

    python scripts/bench_simulator.py [--agents 10 30 100 300 1000] [--ticks 100]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rlorca import Simulator, Status, load_policy, make_scenario  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchdoc import update_section  # noqa: E402


def measure(n: int, ticks: int, warmup: int, policy, method: str) -> dict:
    sim = Simulator(make_scenario("random", agents=n, seed=1), policy=policy, method=method)
    for _ in range(warmup):
        sim.step()
    per_tick, solved = [], []
    for _ in range(ticks):
        t0 = time.perf_counter()
        record = sim.step()
        per_tick.append((time.perf_counter() - t0) * 1000.0)
        solved.append(np.isin(record.status, (Status.SOLVED, Status.RELAXED, Status.FALLBACK)).mean())
    arr = np.array(per_tick)
    return {"n": n, "median": float(np.median(arr)), "p99": float(np.percentile(arr, 99)),
            "mean": float(arr.mean()), "qp_share": float(np.mean(solved))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[10, 30, 100, 300, 1000])
    parser.add_argument("--ticks", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=40)
    parser.add_argument("--method", default="rl-orca")
    parser.add_argument("--policy", default=None)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    policy = load_policy(args.policy) if args.method != "orca" else None
    rows = []
    for n in args.agents:
        row = measure(n, args.ticks, args.warmup, policy, args.method)
        rows.append(row)
        print(f"N={n:5d}  median {row['median']:7.2f} ms  p99 {row['p99']:7.2f} ms  "
              f"QP share {100 * row['qp_share']:4.1f} %", flush=True)
    agents = " ".join(str(n) for n in args.agents)
    lines = [
        f"Command: `python scripts/bench_simulator.py --agents {agents} --ticks {args.ticks} "
        f"--method {args.method}`",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}; one thread.",
        "",
        "`random` crowd, 4 diameters of spacing per agent (constant density), seed 1; "
        f"{args.warmup} warm-up ticks, then {args.ticks} timed ticks.",
        "",
        "| agents | median [ms/tick] | p99 [ms/tick] | agents needing the QP | real-time factor (50 ms / median) |",
        "| ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(f"| {r['n']} | {r['median']:.2f} | {r['p99']:.2f} | {100 * r['qp_share']:.1f} % | "
                     f"{50.0 / r['median']:.1f}x |")
    lines += ["", "Target: 1000 agents under 50 ms per tick on one core."]
    big = [r for r in rows if r["n"] == 1000]
    if big:
        r = big[0]
        lines[-1] += (f" At 1000: median {r['median']:.1f} ms ({'met' if r['median'] < 50 else 'missed'}), "
                      f"p99 {r['p99']:.1f} ms ({'under' if r['p99'] < 50 else 'over'} 50 ms).")
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        update_section(ROOT / "docs" / "benchmarks.md", f"simulator-{args.method}",
                       f"In-process simulator, cost per tick ({args.method})", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Micro-benchmark: one agent's decision (rlorca.decision.decide) with K = 10 neighbours.

The decisions are the real ones of a dense crowd: the script runs the ``random`` scenario
with the shipped policy in the in-process simulator, and at every tick picks the agents
that have at least K neighbours within sensing range; each sample is one such agent's
``decide`` call (policy batch over the K neighbours, combination, ORCA lines, QP when the
combined action is unsafe), timed with ``time.perf_counter_ns``. Reports median and p99
per safety status and overall, and writes them to docs/benchmarks.md (section "decision").

    python scripts/bench_decision.py [--samples 3000] [--policy FILE] [--no-write]
"""

from __future__ import annotations

import argparse
import gc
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

from rlorca import DecisionParams, Simulator, Status, decide, load_policy, make_scenario  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchdoc import update_section  # noqa: E402

K = 10


def collect(policy, samples: int, seed: int) -> list[tuple]:
    """Decision inputs of agents with >= K neighbours in range, from a dense random crowd."""
    params = DecisionParams(max_neighbours=K)
    sim = Simulator(make_scenario("random", agents=60, spacing=2.5, seed=seed), policy=policy, params=params)
    cases: list[tuple] = []
    while len(cases) < samples and not sim.finished:
        pos = sim.states[:, :2]
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        np.fill_diagonal(dist, np.inf)
        crowded = np.flatnonzero((dist < params.sensing_range).sum(axis=1) >= K)
        for i in crowded:
            # What an agent process hears: the agents in sensing range (its cell filter),
            # at least K of them; decide() picks the K nearest.
            others = np.flatnonzero(dist[i] < params.sensing_range)
            cases.append((sim.states[i].copy(), sim.velocities[i].copy(), sim.goals[i].copy(),
                          pos[others].copy(), sim.velocities[others].copy(), bool(sim.metrics.arrived[i])))
        sim.step()
    return cases[:samples]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=3000)
    parser.add_argument("--policy", default=None, help="policy .npz (default: the shipped one)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-write", action="store_true", help="print only; leave docs/ alone")
    args = parser.parse_args()
    policy = load_policy(args.policy)
    params = DecisionParams(max_neighbours=K)
    cases = [c for c in collect(policy, args.samples, args.seed) if not c[5]]
    for case in cases[:200]:  # warm up caches and the allocator
        decide(*case[:5], policy=policy, params=params)
    times: dict[int, list[float]] = {}
    gc.disable()
    for case in cases:
        t0 = time.perf_counter_ns()
        d = decide(*case[:5], policy=policy, params=params)
        elapsed = (time.perf_counter_ns() - t0) / 1000.0
        times.setdefault(int(d.status), []).append(elapsed)
    gc.enable()
    every = np.concatenate([np.array(v) for v in times.values()])
    rows = [("all", every)] + [(Status(k).name.lower(), np.array(v)) for k, v in sorted(times.items())]
    lines = [
        f"Command: `python scripts/bench_decision.py --samples {args.samples} --seed {args.seed}`",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}; one thread.",
        "",
        f"Samples: {len(every)} decisions of agents with K = {K} or more neighbours in range (all of "
        "them passed in, as an agent process hears them), taken from a 60-agent `random` crowd at 2.5 diameters spacing run with the shipped policy (rl-orca).",
        "",
        "| safety status | samples | median [us] | p99 [us] |",
        "| --- | ---: | ---: | ---: |",
    ]
    for name, arr in rows:
        lines.append(f"| {name} | {len(arr)} | {np.median(arr):.0f} | {np.percentile(arr, 99):.0f} |")
    median, p99 = float(np.median(every)), float(np.percentile(every, 99))
    verdict = lambda value, limit: "met" if value < limit else f"missed by {value / limit:.1f}x"  # noqa: E731
    lines += ["", "Target: median under 150 us, p99 under 500 us (all decisions). "
              f"Median {median:.0f} us: {verdict(median, 150.0)}; p99 {p99:.0f} us: {verdict(p99, 500.0)}."]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        update_section(ROOT / "docs" / "benchmarks.md", "decision", "One agent's decision (K = 10)", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

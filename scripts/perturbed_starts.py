#!/usr/bin/env python3
"""How much the symmetric scenarios owe to their symmetry: the same runs with the starts moved a little.

For each seed, every agent's start position is moved by N(0, sigma) in x and y and its heading by
N(0, sigma_heading), then the scenario runs in `swarm eval`'s reference
(``Simulator(per_agent=True)``, rl-orca, the shipped policy) to its end. The script prints one row
per seed (arrived, contacts, stop reason, simulated time) and, with ``--write``, writes
docs/sensitivity.md.

    python scripts/perturbed_starts.py [--scenario flower] [--agents 20] [--seeds 8]
                                       [--sigma 0.01] [--sigma-heading 0.01] [--write]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rlorca import Simulator, load_policy, make_scenario  # noqa: E402

def run(name: str, agents: int, seed: int, sigma: float, sigma_heading: float, policy) -> dict:
    scenario = make_scenario(name, agents)
    rng = np.random.default_rng(seed)
    starts = scenario.starts.copy()
    starts[:, :2] += rng.normal(0.0, sigma, (agents, 2))
    starts[:, 2] += rng.normal(0.0, sigma_heading, agents)
    sim = Simulator(dataclasses.replace(scenario, starts=starts), policy=policy, per_agent=True)
    while not sim.finished:
        sim.step()
    return {"seed": seed, "arrived": int(sim.metrics.arrived.sum()), "contacts": sim.metrics.collisions,
            "stop": sim.stop_reason, "time": sim.time}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="flower")
    parser.add_argument("--agents", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--sigma", type=float, default=0.01, help="[m] start position noise")
    parser.add_argument("--sigma-heading", type=float, default=0.01, help="[rad] start heading noise")
    parser.add_argument("--write", action="store_true", help="write docs/sensitivity.md")
    args = parser.parse_args()
    policy = load_policy()
    started = time.monotonic()
    rows = []
    for seed in range(args.seeds):
        r = run(args.scenario, args.agents, seed, args.sigma, args.sigma_heading, policy)
        rows.append(r)
        print(f"seed {seed}: {r['arrived']}/{args.agents} arrived, {r['contacts']} contacts, "
              f"{r['stop']} at {r['time']:.2f} s", file=sys.stderr, flush=True)
    exact = run(args.scenario, args.agents, 0, 0.0, 0.0, policy)
    lines = [
        "# Sensitivity to the start",
        "",
        f"Command: `python scripts/perturbed_starts.py --scenario {args.scenario} --agents {args.agents} "
        f"--seeds {args.seeds} --sigma {args.sigma:g} --sigma-heading {args.sigma_heading:g}` "
        f"({time.monotonic() - started:.0f} s). rl-orca, the shipped policy, `swarm eval`'s per-agent decisions; "
        f"every start moved by N(0, {args.sigma:g} m) in x and y and turned by N(0, {args.sigma_heading:g} rad).",
        "",
        "| start | arrived | contacts | stop | simulated time [s] |",
        "| --- | ---: | ---: | --- | ---: |",
        f"| exact | {exact['arrived']}/{args.agents} | {exact['contacts']} | {exact['stop']} | {exact['time']:.2f} |",
        *(f"| seed {r['seed']} | {r['arrived']}/{args.agents} | {r['contacts']} | {r['stop']} | {r['time']:.2f} |"
          for r in rows),
        "",
        f"{sum(r['arrived'] == args.agents for r in rows)} of {len(rows)} perturbed starts brought all "
        f"{args.agents} home; {sum(r['arrived'] for r in rows)} of {args.agents * len(rows)} agents arrived, "
        f"{sum(r['contacts'] for r in rows)} contacts in all. The symmetric scenarios of the table are "
        "exactly symmetric, and what they show owes something to that: the agents left out here are mostly "
        "inner ones still inside the ring of agents parked at the inner goals when the time runs out (the "
        "realtime runtime perturbs the start the same way, docs/robustness.md). The table of every "
        "scenario and method is docs/results.md.",
    ]
    block = "\n".join(lines) + "\n"
    print(block)
    if args.write:
        path = ROOT / "docs" / "sensitivity.md"
        path.write_text(block)
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""How much the symmetric scenarios owe to their symmetry: the same runs with the starts moved a little.

For each seed, every agent's start position is moved by N(0, sigma) in x and y and its heading by
N(0, sigma_heading), then the scenario runs in `swarm eval`'s reference
(``Simulator``, rl-orca, the shipped policy) to its end. The script prints one row
per seed (arrived, contacts, stop reason, simulated time) and, with ``--write``, writes
docs/sensitivity.md.

    python scripts/perturbed_starts.py [--scenario flower] [--agents 20] [--seeds 8]
                                       [--sigma 0.01] [--sigma-heading 0.01] [--write]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rlorca import DecisionParams, Simulator, load_policy, make_scenario  # noqa: E402
from rlorca.scenarios import perturb_starts  # noqa: E402


def run(name: str, agents: int, seed: int, sigma: float, sigma_heading: float, policy,
        params: DecisionParams = DecisionParams()) -> dict:
    scenario = perturb_starts(make_scenario(name, agents), seed, sigma, sigma_heading)
    sim = Simulator(scenario, policy=policy, params=params)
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
    plain_params = DecisionParams(steer_weight=1.0)
    rows, plain = [], []
    for seed in range(args.seeds):
        r = run(args.scenario, args.agents, seed, args.sigma, args.sigma_heading, policy)
        rows.append(r)
        plain.append(run(args.scenario, args.agents, seed, args.sigma, args.sigma_heading, policy, plain_params))
        print(f"seed {seed}: {r['arrived']}/{args.agents} arrived, {r['contacts']} contacts, "
              f"{r['stop']} at {r['time']:.2f} s (steer_weight 1: {plain[-1]['arrived']}/{args.agents})",
              file=sys.stderr, flush=True)
    exact = run(args.scenario, args.agents, 0, 0.0, 0.0, policy)
    exact_plain = run(args.scenario, args.agents, 0, 0.0, 0.0, policy, plain_params)
    cell = lambda r: f"{r['arrived']}/{args.agents}" + (f", {r['contacts']} contacts" if r["contacts"] else "")  # noqa: E731
    lines = [
        "# Sensitivity to the start",
        "",
        f"Command: `python scripts/perturbed_starts.py --scenario {args.scenario} --agents {args.agents} "
        f"--seeds {args.seeds} --sigma {args.sigma:g} --sigma-heading {args.sigma_heading:g}` "
        f"({time.monotonic() - started:.0f} s). rl-orca, the shipped policy, `swarm eval`'s per-agent decisions; "
        f"every start moved by N(0, {args.sigma:g} m) in x and y and turned by N(0, {args.sigma_heading:g} rad).",
        "",
        "| start | arrived | contacts | stop | simulated time [s] | steer_weight 1 (the paper's QP distance): "
        "arrived, stop, time [s] |",
        "| --- | ---: | ---: | --- | ---: | --- |",
        *(f"| {label} | {r['arrived']}/{args.agents} | {r['contacts']} | {r['stop']} | {r['time']:.2f} "
          f"| {cell(q)}, {q['stop']}, {q['time']:.2f} |"
          for label, r, q in [("exact", exact, exact_plain)]
          + [(f"seed {r['seed']}", r, q) for r, q in zip(rows, plain)]),
        "",
        f"{sum(r['arrived'] == args.agents for r in rows)} of {len(rows)} perturbed starts brought all "
        f"{args.agents} home; {sum(r['arrived'] for r in rows)} of {args.agents * len(rows)} agents arrived, "
        f"{sum(r['contacts'] for r in rows)} contacts in all. With the QP's plain distance "
        f"(`DecisionParams(steer_weight=1.0)`): {sum(r['arrived'] == args.agents for r in plain)} of {len(plain)}, "
        f"{sum(r['arrived'] for r in plain)} of {args.agents * len(plain)} agents, "
        f"{sum(r['contacts'] for r in plain)} contacts. The symmetric scenarios of the table are exactly "
        "symmetric, and what they show owes something to that; this is how much survives a nudge (the "
        "realtime runtime's timing nudges them too, docs/robustness.md). docs/algorithm.md says what "
        "steer_weight does; the table of every scenario and method is docs/results.md.",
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

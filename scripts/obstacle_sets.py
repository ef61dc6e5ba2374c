"""The obstacle scenarios' tuning and held-out sets (docs/obstacles.md), `rl-orca` only.

    python scripts/obstacle_sets.py --set tuning [--dynamics mix] [--params FILE.json]
    python scripts/obstacle_sets.py --set held-out

Each run is what `swarm eval` runs (the `execute` of scripts/eval_table.py, in this process,
one run at a time, into a temporary directory); a line per run, then per scenario size: agents
home of agents run, contacts between agents, contacts with obstacles. The tuning set is the
defaults at seeds 0-3 (what the obstacle rules were developed on); the held-out set, sizes and
seeds not looked at while developing (seeds 10-13). The two map files of the held-out set
(scenarios/pillars.toml, scenarios/l-corridor.toml) are not in it: run them with `swarm eval
--scenario FILE`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

SETS = {
    "tuning": ((("blocks", 100), ("corridor", 12), ("doorway", 12), ("crossing", 16)), (0, 1, 2, 3)),
    "held-out": ((("doorway", 8), ("doorway", 16), ("doorway", 20), ("crossing", 12), ("crossing", 20),
                  ("corridor", 8), ("corridor", 16), ("blocks", 40), ("blocks", 60)), (10, 11, 12, 13)),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=sorted(SETS), default="tuning", help="which set (default: tuning)")
    parser.add_argument("--dynamics", default="bicycle", choices=("bicycle", "unicycle", "double-integrator", "mix"),
                        help="the fleet (default: bicycle)")
    parser.add_argument("--params", type=Path, metavar="FILE.json",
                        help="JSON object overriding rlorca.decision.DecisionParams fields")
    args = parser.parse_args(argv)

    from eval_table import RunSpec, _read_summary, execute

    from rlorca.decision import DecisionParams
    from rlorca.recovery import RecoveryParams

    decision = asdict(DecisionParams())
    if args.params is not None:
        try:
            override = json.loads(args.params.read_text())
        except (OSError, ValueError) as exc:
            parser.error(f"--params {args.params}: {exc}")
        if not isinstance(override, dict) or set(override) - set(decision):
            parser.error(f"--params {args.params}: expected an object of DecisionParams fields")
        decision.update(override)
    params = {"decision": decision, "recovery": asdict(RecoveryParams())}
    cases, seeds = SETS[args.set]
    totals = {}
    for name, agents in cases:
        for seed in seeds:
            spec = RunSpec(name, name, agents, None, seed, "rl-orca", None, args.dynamics)
            with tempfile.TemporaryDirectory() as tmp:
                execute(spec, f"{tmp}/run", None, params)
                summary = _read_summary(f"{tmp}/run")
            home, contacts = int(summary["arrived"]), int(summary["collisions"])
            walls = int(summary.get("obstacle_collisions", 0))
            print(f"{name} {agents} seed {seed}: {home}/{agents} home, {contacts} contacts, {walls} obstacle",
                  flush=True)
            total = totals.setdefault(f"{name} {agents}", [0, 0, 0, 0])
            for i, v in enumerate((home, agents, contacts, walls)):
                total[i] += v
    for key, (home, agents, contacts, walls) in totals.items():
        print(f"{key}: {home}/{agents} home, {contacts} contacts, {walls} obstacle")
    home, agents, contacts, walls = (sum(t[i] for t in totals.values()) for i in range(4))
    print(f"{args.set}, {args.dynamics}: {home}/{agents} home, {contacts} contacts, {walls} obstacle")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

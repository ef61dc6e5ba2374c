#!/usr/bin/env python3
"""Write the model card of a trained policy (beside it: rlorca/policies/MODEL_CARD.md for the
shipped bicycle policy, MODEL_CARD-<model>.md for another robot model's).

Everything on the card comes from the policy file's own metadata (the command that trained
it, seed, iterations, wall time, machine, validation) or is measured here: two-agent success
on fresh episodes the training never saw, and one run of the paper's scenarios with
``rl-orca``, all with the robot model the policy was trained for (its ``dynamics`` metadata;
the bicycle where it records none). Rerun it whenever a shipped policy changes:

    python scripts/model_card.py [--policy rlorca/policies/default.npz] [--fresh 400]
    python scripts/model_card.py --policy rlorca/policies/unicycle.npz
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rlorca import Simulator, load_policy, make_scenario  # noqa: E402
from rlorca.dynamics import make_model  # noqa: E402
from rlorca.policy import default_policy_path  # noqa: E402

RESULTS_PAGES = {"bicycle": "results.md", "unicycle": "results-unicycle.md",
                 "double-integrator": "results-double-integrator.md"}
FRESH_SEED = 424242  # fresh two-agent episodes: neither the training nor the validation stream


def two_agent_check(policy, count: int, dynamics: str) -> dict:
    from rlorca.training.episodes import EpisodeParams, sample_episodes
    from rlorca.training.problem import ProblemParams
    from rlorca.training.rollout import evaluate

    episodes = sample_episodes(np.random.default_rng(FRESH_SEED), count, EpisodeParams())
    outcome = evaluate(policy, episodes, ProblemParams(dynamics=dynamics))
    return {"episodes": count, "success": float(outcome.success[0].mean()),
            "collisions": float(outcome.collided[0].mean())}


def scenario_check() -> list[tuple[str, int, float | None]]:
    return [("swap", 3, None), ("swap", 4, None), ("swap", 8, None), ("circle", 42, None),
            ("flower", 20, None), ("flower", 24, None), ("circle", 42, 2.5)]


def validations(meta: dict) -> str:
    """How many validations the training ran (one every ``validate_every`` iterations and after
    the last one), from the policy's metadata."""
    every = ((meta.get("config") or {}).get("validate_every"))
    iterations = meta.get("iterations")
    if not every or not iterations:
        return "several"
    return str(-(-int(iterations) // int(every)))


def display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=str(default_policy_path()))
    parser.add_argument("--fresh", type=int, default=400, help="fresh two-agent episodes to test on")
    parser.add_argument("--out", help="the card (default: beside the policy, MODEL_CARD.md for "
                                          "the bicycle's, MODEL_CARD-<model>.md for another model's)")
    args = parser.parse_args()
    path = Path(args.policy)
    policy = load_policy(path)
    meta = policy.metadata
    dynamics = meta.get("dynamics") or "bicycle"
    out = Path(args.out) if args.out else path.parent / ("MODEL_CARD.md" if dynamics == "bicycle"
                                                         else f"MODEL_CARD-{dynamics}.md")
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    fresh = two_agent_check(policy, args.fresh, dynamics)
    robot = make_model(dynamics)
    rows = []
    for name, n, spacing in scenario_check():
        sim = Simulator(make_scenario(name, n, spacing=spacing), policy=policy, bike=robot)
        while not sim.finished:
            sim.step()
        s = sim.summary()
        label = f"{name} {n}" + (f", spacing {spacing}" if spacing else "")
        rows.append(f"| {label} | {s['arrived']}/{n} | {s['collisions']} | {s['min_clearance']:.3f} | {s['stop_reason']} |")
    val = meta.get("validation") or {}
    machine = meta.get("machine") or {}
    lines = [
        f"# Model card: the shipped rlorca policy for the {dynamics}",
        "",
        f"File: `{display(path)}` (sha256 `{sha}`); robot model `{dynamics}` "
        f"({'recorded in its metadata' if meta.get('dynamics') else 'the file records none: it drives any model'}).",
        "",
        "The paper's 8-16-16-2 tanh MLP (450 parameters), trained with Evolution Strategies on the",
        "two-agent problem of `docs/training.md`; agents run it in numpy. Input scaling stored in",
        f"the file: `obs_scale` = {np.round(policy.obs_scale, 3).tolist()}, `goal_clip` = {policy.goal_clip} m.",
        "",
        "## How it was made",
        "",
        f"* command: `{meta.get('command')}` (its `--out` file then copied here)",
        f"* seed {meta.get('seed')}, {meta.get('iterations')} iterations, "
        f"wall time {meta.get('wall_time')} s on {machine.get('cpus')} cores "
        f"({machine.get('processor')}, torch {machine.get('torch')}, {machine.get('torch_threads')} thread)",
        f"* trained {meta.get('trained')}",
        "",
        "Training is deterministic: rerunning the command on this machine writes the same",
        "parameters (tests/test_training_cli.py runs a short one of every model twice).",
        "",
        "## Two-agent results",
        "",
        f"* validation (200 held-out episodes, best of the run, iteration {val.get('iteration')}): "
        f"success {100 * val.get('success_rate', float('nan')):.1f} %, collisions "
        f"{100 * val.get('collision_rate', float('nan')):.1f} %",
        f"* fresh episodes ({fresh['episodes']}, seed {FRESH_SEED}, never seen in training or selection): "
        f"success {100 * fresh['success']:.2f} %, collisions {100 * fresh['collisions']:.2f} %",
        "",
        f"The validation figure flatters: it is the best of {validations(meta)} validations, the fresh one is not.",
        "",
        "## The paper's scenarios (rl-orca, in-process simulator, default parameters)",
        "",
        "| scenario | arrived | contacts | min clearance [m] | stop |",
        "| --- | ---: | ---: | ---: | --- |",
        *rows,
        "",
        f"All scenarios and methods, with the random crowds: `docs/{RESULTS_PAGES.get(dynamics, 'results-models.md')}`.",
        "",
        f"Written by `python scripts/model_card.py --policy {display(path)} --fresh {args.fresh}`.",
    ]
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The results table: every scenario of the contract and the paper, with every method.

Scenarios (``--scenarios`` picks some): swap with 3, 4 and 8 agents (paper Fig. 3), circle
42 (Fig. 4), flower 20 (Fig. 5), flower 24 (Fig. 6's 24 agents), random 20 on seeds 0-9, and
a dense circle, 42 agents at 2.5 diameters of start spacing, and a small circle of 12
(beyond the paper, where rl-orca is known to jam). With ``--scenarios obstacles``, the four
scenarios with static obstacles instead (corridor, doorway, crossing, blocks: a table of
their own, docs/obstacles-results.md). Methods (``--methods``):
``rl-orca``, ``rl``, ``orca`` (run by :func:`swarm.evaluation.run_eval`, as ``swarm eval``
runs them) and ``rvo2``, RVO2 itself on holonomic discs (``scripts/rvo2_reference.py``).

Every run writes a swarm run directory (summary.json, trajectory.mcap; ``swarm plot`` draws
any of them) under ``--runs-dir``, or a temporary directory deleted at the end; the table
is built from those summary.json files alone (``scripts/results_table.py``). Runs go to
``--jobs`` worker processes started with ``spawn``.

    python scripts/eval_table.py [--policy FILE.npz] [--jobs 2] [--out docs/results.md]
        [--methods rl-orca rl orca rvo2] [--scenarios swap3 circle42 ...]
        [--runs-dir DIR] [--params FILE.json] [--max-time T]
        [--dynamics bicycle|unicycle|double-integrator|mix] [--radius R|LO:HI]

``--dynamics`` and ``--radius`` run every case with that fleet, as ``swarm eval`` does
(docs/results-models.md holds those tables); ``rvo2`` stays RVO2's holonomic discs, each
agent with the fleet's radius.

Exit status 0 when the table was written, 2 for bad options, 1 when a run failed.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = Path(__file__).resolve().parent
for _path in (str(ROOT), str(SCRIPTS)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

from parallel_runs import run_jobs  # noqa: E402
from results_table import Case, Report, render  # noqa: E402

METHODS = ("rl-orca", "rl", "orca", "rvo2")
EXTRA_METHODS = ("rvo2-perturbed",)  # on request only (--methods)
POLICY_METHODS = ("rl-orca", "rl")
ROBOTS = {"bicycle": "bicycles", "unicycle": "unicycles", "double-integrator": "double integrators",
          "mix": "mixed fleet"}
"""What the fleet of ``--dynamics`` is, in the page's overview (the orca row: whose tracking controller)."""
CASES = (
    Case("swap3", "swap 3", "swap, 3 agents", "swap", 3, note="Paper Fig. 3; the classic ORCA deadlock"),
    Case("swap4", "swap 4", "swap, 4 agents", "swap", 4, note="Paper Fig. 3"),
    Case("swap8", "swap 8", "swap, 8 agents", "swap", 8, note="Paper Fig. 3"),
    Case("circle42", "circle 42", "circle, 42 agents", "circle", 42,
         note="Paper Fig. 4; agents start moving at half speed towards their clockwise neighbour"),
    Case("flower20", "flower 20", "flower, 20 agents", "flower", 20, note="Paper Fig. 5"),
    Case("flower24", "flower 24", "flower, 24 agents", "flower", 24, note="The 24 agents of paper Fig. 6"),
    Case("random20", "random 20", "random, 20 agents", "random", 20, seeds=tuple(range(10)),
         note="The contract's random crowd"),
    Case("dense-circle42", "dense circle 42", "dense circle, 42 agents at 2.5 diameters", "circle", 42, spacing=2.5,
         note="The circle packed closer than the paper's"),
    Case("circle12", "circle 12", "small circle, 12 agents", "circle", 12,
         note="Beyond the paper: the circle at the default spacing with few agents, a known weak spot"),
)
OBSTACLE_CASES = (  # static obstacles (docs/obstacles.md): their own table, --scenarios obstacles
    Case("corridor", "corridor 12", "corridor, 12 agents", "corridor", 12,
         note="Two groups swap ends through a corridor 3 diameters wide"),
    Case("doorway", "doorway 12", "doorway, 12 agents", "doorway", 12, note="A crowd passes a gap 2 diameters wide"),
    Case("crossing", "crossing 16", "crossing, 16 agents", "crossing", 16, note="Four flows meet at a crossroads"),
    Case("blocks", "blocks 100", "blocks, 100 agents", "blocks", 100,
         note="RVO2's Blocks example scaled to the radius: four groups cross between four blocks"),
)
CASE_KEYS = tuple(c.key for c in CASES)
OBSTACLE_KEYS = tuple(c.key for c in OBSTACLE_CASES)


@dataclass(frozen=True)
class RunSpec:
    """One run of the table."""

    case: str  #: Case.key
    scenario: str
    agents: int
    spacing: float | None
    seed: int
    method: str
    max_time: float | None  #: [s] None for the scenario's own limit
    dynamics: str = "bicycle"  #: the fleet (``--dynamics``)
    radius: tuple[float, float] | None = None  #: [m] ``--radius`` (None: the models')

    @property
    def name(self) -> str:
        """The run directory's name and the run id."""
        return f"{self.case}-{self.method.replace('-', '')}-s{self.seed}"

    @property
    def cost(self) -> float:
        """Rough relative wall time, to start the long runs first."""
        per_agent = {"rl-orca": 3.0, "rl": 2.0, "orca": 2.0}.get(self.method, 1.0)
        return self.agents * per_agent


def page_title(cases: Sequence[Case], dynamics: str) -> str:
    """The page's heading: which scenarios (the obstacle ones have a page of their own) and,
    beyond bicycles, which fleet."""
    title = "Results with static obstacles" if cases and all(c.key in OBSTACLE_KEYS for c in cases) else "Results"
    return title + ("" if dynamics == "bicycle" else f", {ROBOTS.get(dynamics, dynamics)}")


def plan(cases: Sequence[Case], methods: Sequence[str], max_time: float | None, dynamics: str = "bicycle",
         radius: tuple[float, float] | None = None) -> list[RunSpec]:
    return [RunSpec(c.key, c.scenario, c.agents, c.spacing, seed, m, max_time, dynamics, radius)
            for c in cases for seed in c.seeds for m in methods]


def execute(spec: RunSpec, run_dir: str, policy_path: str | None,
            params: dict[str, Any]) -> str:
    """Run ``spec`` into the empty directory ``run_dir``; returns it. Runs in a worker.
    ``params``: ``decision`` and ``recovery``, each its dataclass as a plain dict."""
    from rlorca._config import from_mapping
    from rlorca.decision import DecisionParams
    from rlorca.recovery import RecoveryParams
    from rlorca.scenarios import make_scenario

    from swarm.options import fleet_models, fleet_scale

    scenario = make_scenario(spec.scenario, spec.agents, spec.spacing, spec.seed, spec.max_time,
                             fleet_scale(spec.dynamics, spec.radius))
    models = fleet_models(len(scenario.starts), spec.dynamics, spec.radius, spec.seed)
    decision = from_mapping(DecisionParams, params["decision"])
    recovery = from_mapping(RecoveryParams, params["recovery"])
    Path(run_dir).mkdir(parents=True, exist_ok=False)
    if spec.method.startswith("rvo2"):
        from rvo2_reference import run_rvo2

        run_rvo2(scenario, Path(run_dir), run_id=spec.name, method=spec.method, params=decision,
                 radii=[m.radius for m in models], turn_radii=[m.min_turn_radius for m in models])
    else:
        from swarm.evaluation import eval_run, run_eval
        from swarm.options import resolve_policy

        policy = resolve_policy(spec.method, None if policy_path is None else Path(policy_path),
                                [m.name for m in models])
        run_eval(eval_run(spec.name, Path(run_dir), scenario, spec.method, policy,
                          decision=decision, recovery=recovery, models=models))
    return run_dir


def _read_summary(run_dir: str) -> dict[str, Any]:
    from swarm.rundir import read_summary

    summary = read_summary(Path(run_dir))
    if summary is None:
        raise RuntimeError(f"{run_dir} holds no summary.json")
    return summary


def run_all(specs: Sequence[RunSpec], runs_root: Path, policy_path: str | None,
            params: dict[str, Any], jobs: int, log=print) -> dict[RunSpec, dict[str, Any]]:
    """Every run of ``specs``, ``jobs`` at a time (in this process when ``jobs`` is 1);
    returns each run's summary.json. ``log`` gets one line per finished run."""
    from results_table import outcome

    order = sorted(specs, key=lambda s: -s.cost)
    summaries: dict[RunSpec, dict[str, Any]] = {}

    def done(spec: RunSpec, run_dir: str) -> None:
        summary = summaries[spec] = _read_summary(run_dir)
        log(f"[{len(summaries)}/{len(specs)}] {spec.name}: "
            f"{outcome(summary).replace('**', '')} ({summary['wall_time']:.1f} s)")

    run_jobs(execute, [(spec, (spec, str(runs_root / spec.name), policy_path, params)) for spec in order],
             jobs, done)
    return summaries


# -- the page's header ---------------------------------------------------------------------
def model_card(metadata: dict[str, Any]) -> str:
    """One line about where a policy came from, from its metadata (`swarm train` writes
    command, seed, iterations, wall_time, validation, trained)."""
    if not metadata:
        return "the file carries no metadata"
    if isinstance(metadata.get("model_card"), str):
        return metadata["model_card"]
    parts = []
    if metadata.get("trained"):
        parts.append(f"trained {metadata['trained']}")
    if metadata.get("command"):
        parts.append(f"by `{metadata['command']}`")
    if metadata.get("seed") is not None:
        parts.append(f"seed {metadata['seed']}")
    if metadata.get("iterations") is not None:
        parts.append(f"{metadata['iterations']} iterations")
    if metadata.get("wall_time") is not None:
        parts.append(f"{float(metadata['wall_time']) / 60:.0f} min of training")
    val = metadata.get("validation")
    if isinstance(val, dict) and "success_rate" in val:
        parts.append(f"two-agent validation: {val['success_rate']:.1%} success, "
                     f"{val.get('collision_rate', float('nan')):.1%} collisions")
    return ", ".join(parts) if parts else "metadata keys: " + ", ".join(sorted(metadata))


def policy_lines(choice: Any) -> list[str]:
    """The header lines about the policy (a :class:`swarm.options.PolicyChoice`)."""
    from rlorca.policy import default_policy_path

    from rlorca.dynamics import MODELS

    if choice is None:
        return ["policy: none (only methods without a policy ran)"]
    shipped = {default_policy_path(name).resolve() for name in MODELS}
    lines = []
    for name, c in [(None, choice), *choice.by_model.items()]:
        what = "policy" if name is None else f"policy of the {name} agents"
        lines += [f"{what}: `{_display_path(c.path)}`"
                  + ("" if c.path in shipped else " (**not** a shipped rlorca/policies/ policy)"),
                  f"{what} sha256: `{c.sha256}`",
                  f"{what} model card: {model_card(c.policy.metadata)}"]
    return lines


def _display_path(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def machine() -> str:
    import numpy as np

    from rvo2_reference import pyrvo_version

    cpu = platform.processor() or platform.machine()
    return (f"{platform.node()} ({platform.platform()}, {os.cpu_count()} CPUs, {cpu}); "
            f"Python {platform.python_version()}, numpy {np.__version__}, "
            f"pyrvo {pyrvo_version() or 'not installed'}")


# -- command line --------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="eval_table.py", description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, metavar="FILE.npz",
                        help="policy for rl-orca and rl (default: the shipped one)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N",
                        help="worker processes (default 2; 1 runs everything in this process)")
    parser.add_argument("--methods", nargs="+", choices=METHODS + EXTRA_METHODS,
                        default=list(METHODS), metavar="M",
                        help=f"some of {', '.join(METHODS + EXTRA_METHODS)} "
                             f"(default: {' '.join(METHODS)})")
    parser.add_argument("--scenarios", nargs="+", choices=CASE_KEYS + OBSTACLE_KEYS + ("obstacles",),
                        default=list(CASE_KEYS),
                        metavar="S", help=f"some of {', '.join(CASE_KEYS)} (default: all of those), or of the "
                                          f"scenarios with static obstacles, {', '.join(OBSTACLE_KEYS)} "
                                          "('obstacles': all four)")
    parser.add_argument("--seeds", type=int, nargs="+", metavar="S",
                        help="seeds of the random scenario (default 0 to 9)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results.md",
                        metavar="FILE.md", help="where to write the page (default docs/results.md)")
    parser.add_argument("--runs-dir", type=Path, metavar="DIR",
                        help="keep every run directory here (DIR/<scenario>-<method>-s<seed>); "
                             "default: a temporary directory, deleted at the end")
    parser.add_argument("--params", type=Path, metavar="FILE.json",
                        help="JSON object overriding rlorca.decision.DecisionParams fields "
                             "for every method (as `swarm eval --params`)")
    parser.add_argument("--dynamics", default="bicycle", metavar="NAME",
                        help="the fleet: bicycle (default), unicycle, double-integrator or mix")
    parser.add_argument("--radius", metavar="R|LO:HI", help="the agents' radii (default: the models')")
    parser.add_argument("--max-time", type=float, metavar="T",
                        help="cut every run at T simulated seconds (quick looks; default: "
                             "each scenario's own limit)")
    return parser


def _fail(message: str) -> int:
    print(f"eval_table.py: error: {message}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # the workers inherit it: one core each
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

    from rvo2_reference import available as rvo2_available
    from swarm.errors import CommandError
    from swarm.options import resolve_policy
    from swarm.runsetup import load_params

    if args.jobs < 1:
        return _fail(f"--jobs must be 1 or more, got {args.jobs}")
    if args.max_time is not None and not args.max_time > 0:
        return _fail(f"--max-time must be a positive number of seconds, got {args.max_time}")
    if any(m.startswith("rvo2") for m in args.methods) and not rvo2_available():
        return _fail("method rvo2 needs pyrvo (RVO2's Python wrapper): "
                     "pip install --no-deps pyrvo, or leave rvo2 out of --methods")
    if args.runs_dir is not None and args.runs_dir.exists() and any(args.runs_dir.iterdir()):
        return _fail(f"--runs-dir {args.runs_dir} is not empty; pass a new or empty directory")
    if not args.out.parent.is_dir():
        return _fail(f"--out {args.out}: directory {args.out.parent} does not exist")
    try:
        params, recovery = load_params(args.params)
        from swarm.options import fleet_options

        dynamics, radius = fleet_options(args)
        methods = [m for m in METHODS + EXTRA_METHODS if m in args.methods]
        needs_policy = [m for m in methods if m in POLICY_METHODS]
        from rlorca.dynamics import MODELS

        choice = resolve_policy(needs_policy[0], args.policy,
                                list(MODELS) if dynamics == "mix" else dynamics) if needs_policy else None
    except CommandError as exc:
        print(f"eval_table.py: error: {exc}", file=sys.stderr)
        return exc.exit_status
    wanted = set(args.scenarios) | (set(OBSTACLE_KEYS) if "obstacles" in args.scenarios else set())
    cases = [c for c in CASES + OBSTACLE_CASES if c.key in wanted]
    if args.seeds is not None:
        cases = [Case(**{**asdict(c), "seeds": tuple(args.seeds)}) if len(c.seeds) > 1 else c
                 for c in cases]
    specs = plan(cases, methods, args.max_time, dynamics, radius)
    policy_path = None if choice is None or args.policy is None else str(choice.path)  # None: each model's shipped
    params_dict = asdict(params)  # the decision parameters, as the report lists them
    run_params = {"decision": params_dict, "recovery": asdict(recovery)}

    start = time.monotonic()
    print(f"eval_table.py: {len(specs)} runs, {args.jobs} at a time", file=sys.stderr)
    log = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    try:
        if args.runs_dir is not None:
            args.runs_dir.mkdir(parents=True, exist_ok=True)
            summaries = run_all(specs, args.runs_dir, policy_path, run_params, args.jobs, log)
        else:
            with tempfile.TemporaryDirectory(prefix="eval-table-") as tmp:
                summaries = run_all(specs, Path(tmp), policy_path, run_params, args.jobs, log)
    except KeyboardInterrupt:
        print("eval_table.py: interrupted; nothing written", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a run that crashed: say which, write nothing
        print(f"eval_table.py: a run failed, nothing written: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return 1
    wall = time.monotonic() - start

    results: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for case in cases:
        results[case.key] = {m: [summaries[s] for s in specs if s.case == case.key
                                 and s.method == m] for m in methods}
    extra = []
    if args.runs_dir is not None:
        extra.append(f"run directories: `{_display_path(args.runs_dir.resolve())}` "
                     "(`swarm plot DIR` draws any of them)")
    if (args.out.parent / "figures.md").exists():
        extra.append("figures: [figures.md](figures.md) (`scripts/make_figures.py`)")
    report = Report(
        command="python scripts/eval_table.py" + (" " + shlex.join(argv) if argv else ""),
        generated=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        machine=machine(), wall_time=wall, jobs=args.jobs, policy_lines=policy_lines(choice),
        params=params_dict, max_time=args.max_time, extra_lines=extra, robots=ROBOTS.get(dynamics, dynamics),
        title=page_title(cases, dynamics))
    args.out.write_text(render(report, cases, methods, results))
    print(f"wrote {args.out} ({len(specs)} runs in {wall:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

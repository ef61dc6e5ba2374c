#!/usr/bin/env python3
"""The density sweep: rl-orca and RVO2 on whole scenario families, not single members.

Circles of 4 to 64 agents at 2, 2.5, 3 and 4 diameters of start spacing, flowers of 12 to
60 at 2.5, 3 and 4, random crowds of 20, 40 and 80 at 2.5, 3 and 4 on 10 seeds each
(``--set report``, what docs/density.md shows), each with rl-orca as ``swarm eval`` runs it
(:class:`rlorca.simulator.Simulator`, the same decisions, so any run can be redone by
the ``swarm eval`` command its row names) and with RVO2 itself (``scripts/rvo2_reference.py``,
holonomic discs) on the same geometry. Per run: agents home, contacts, the smallest
clearance, how the run stopped.

The sets are fixed up front, so that what is tuned on is not what is reported:

* ``tuning``: circles of 6, 10, 20 and 36 agents, flowers of 14, 22 and 40, random crowds
  of 30 and 60 on seeds 100-104, at the same spacings as the report: sizes and seeds the
  report never uses. Mechanisms and their numbers are chosen on these runs only.
* ``report``: the sizes and seeds above (random seeds 0-9), held out from tuning.
* ``ablation``: the tuning set without its largest crowds (flowers of 40, random crowds of
  60), a third of its cost: what the ablation of docs/density.md runs, one variant at a time.
* ``quick``: a few runs of the tuning set (seconds), to try a change.

Finished runs are kept in ``--cache`` (one JSON file a run) and reused only when the same
code made them: the key hashes the run's description with the rlorca sources, the built
kernel, the policy file, scripts/rvo2_reference.py, the function here that makes a run, and
the numpy, pyrvo and Python versions. ``--variant`` runs rl-orca with named parameter changes
(:data:`VARIANTS`, the ablation of docs/density.md); ``--path batch`` decides with the
numpy reference :func:`rlorca.decision.decide_batch` instead of the compiled decision that
``swarm eval`` runs (the two agree to 1e-9 per decision, tests/test_kernel.py). ``--plot-worst K`` redoes the K
worst rl-orca runs through ``swarm eval`` (a run directory with trajectory.mcap) and draws
each with ``swarm plot``'s drawing.

    nice -n 10 python scripts/density_sweep.py --set tuning --jobs 2
    python scripts/density_sweep.py --set report --jobs 2 --out docs/density.md --plot-worst 4

Exit status 0 when every run finished (whatever happened in it), 2 for bad options, 1 when
a run failed.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import inspect
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Sequence

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = Path(__file__).resolve().parent
for _path in (str(ROOT), str(SCRIPTS)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

from parallel_runs import run_jobs  # noqa: E402

METHODS = ("rl-orca", "rvo2")
TITLES = {"circle": "Circles", "flower": "Flowers", "random": "Random crowds"}
CIRCLE_SPACINGS = (2.0, 2.5, 3.0, 4.0)  # [diameters]
CROWD_SPACINGS = (2.5, 3.0, 4.0)  # [diameters] flowers and random crowds


@dataclass(frozen=True)
class Family:
    """The members of one scenario family in one set: sizes x spacings x seeds."""

    scenario: str
    sizes: tuple[int, ...]
    spacings: tuple[float, ...]
    seeds: tuple[int, ...] = (0,)


SETS: dict[str, tuple[Family, ...]] = {
    "report": (
        Family("circle", (4, 8, 12, 16, 24, 32, 42, 64), CIRCLE_SPACINGS),
        Family("flower", (12, 16, 20, 24, 30, 36, 44, 52, 60), CROWD_SPACINGS),
        Family("random", (20, 40, 80), CROWD_SPACINGS, tuple(range(10))),
    ),
    "tuning": (
        Family("circle", (6, 10, 20, 36), CIRCLE_SPACINGS),
        Family("flower", (14, 22, 40), CROWD_SPACINGS),
        Family("random", (30, 60), CROWD_SPACINGS, tuple(range(100, 105))),
    ),
    "ablation": (
        Family("circle", (6, 10, 20, 36), CIRCLE_SPACINGS),
        Family("flower", (14, 22), CROWD_SPACINGS),
        Family("random", (30,), CROWD_SPACINGS, tuple(range(100, 105))),
    ),
    "fresh": (
        Family("circle", (14, 28, 48), CIRCLE_SPACINGS),
        Family("flower", (18, 28), CROWD_SPACINGS),
        Family("random", (30, 50), CROWD_SPACINGS, tuple(range(200, 205))),
    ),
    "quick": (
        Family("circle", (10,), (2.0, 3.0)),
        Family("flower", (22,), (3.0,)),
        Family("random", (30,), (3.0,), (100, 101)),
    ),
}

VARIANTS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "defaults": ({}, {}),
    "no-nudge": ({"nudge": 0.0}, {}),
    "no-worse-than-braking": ({"no_worse_than_braking": True}, {}),
    "no-stopping-guard": ({"stopping_guard": False}, {}),
    "stopping-guard-brake": ({"stopping_blend": False}, {}),
    "stopping-guard-straight": ({"stopping_keep_turning": False}, {}),
    "no-detour": ({}, {"detour": False}),
    "detour-standing": ({}, {"detour_round": "standing"}),
    "detour-priority": ({}, {"detour_round": "priority"}),
    "no-orbit-watch": ({}, {"escape": False}),
    "no-back-off": ({}, {"enabled": False}),
    "no-knot-detour": ({}, {"knot_detour": False}),
    "steer-weight-everywhere": ({"steer_weight_range": 0.0}, {}),
    "fast-arrival": ({"approach_decel": 0.0, "park_decel": 2.0}, {}),
    "nudge-0.05": ({"nudge": 0.05}, {}),
    "nudge-0.2": ({"nudge": 0.2}, {}),
    "nudge-0.3": ({"nudge": 0.3}, {}),
}
"""rl-orca variants by name: (DecisionParams changes, RecoveryParams changes)."""


@dataclass(frozen=True)
class Run:
    """One run of the sweep."""

    method: str  #: "rl-orca" or "rvo2"
    scenario: str
    agents: int
    spacing: float  #: [diameters]
    seed: int
    variant: str = "defaults"  #: a key of VARIANTS (rl-orca only)
    path: str = "eval"  #: "eval": the compiled decision, as swarm eval; "batch": the numpy reference (rl-orca only)

    @property
    def name(self) -> str:
        tag = "" if self.method == "rvo2" or self.variant == "defaults" else f"-{self.variant}"
        tag += "-batch" if self.path == "batch" else ""
        return f"{self.method}{tag}-{self.scenario}{self.agents}-sp{self.spacing:g}-s{self.seed}"

    @property
    def eval_command(self) -> str:
        """The command that redoes this run (rl-orca runs with the default parameters)."""
        return (f"swarm eval --scenario {self.scenario} --agents {self.agents} --spacing {self.spacing:g} "
                f"--seed {self.seed} --headless")

    @property
    def cost(self) -> float:
        """Rough relative wall time, to start the long runs first."""
        return self.agents * self.agents ** 0.5 * (3.0 if self.method == "rl-orca" else 1.0)


def plan(set_name: str, methods: Sequence[str], variant: str = "defaults", path: str = "eval") -> list[Run]:
    return [Run(m, f.scenario, n, sp, seed, *((variant, path) if m == "rl-orca" else ("defaults", "eval")))
            for f in SETS[set_name] for n in f.sizes for sp in f.spacings for seed in f.seeds for m in methods]


# -- reuse only what the same code made ------------------------------------------------------
def _digest_files(paths: Iterable[Path], h: "hashlib._Hash") -> None:
    for path in sorted(paths):
        h.update(str(path.relative_to(ROOT)).encode())
        h.update(path.read_bytes())


def code_fingerprint(policy_path: Path) -> str:
    """sha256 of everything that decides a run's outcome: rlorca's sources and built
    kernel, the policy file, scripts/rvo2_reference.py, :func:`execute` (how a run is
    made), numpy's, pyrvo's and Python's versions."""
    import numpy as np

    h = hashlib.sha256()
    pkg = ROOT / "rlorca"
    _digest_files([p for p in pkg.rglob("*") if p.is_file() and p.suffix in (".py", ".c", ".so")
                   and "__pycache__" not in p.parts], h)
    _digest_files([SCRIPTS / "rvo2_reference.py"], h)
    h.update(inspect.getsource(execute).encode())  # how a run is made (the page's layout does not count)
    h.update(Path(policy_path).read_bytes())
    from rvo2_reference import pyrvo_version

    h.update(f"numpy {np.__version__} pyrvo {pyrvo_version()} python {platform.python_version()}".encode())
    return h.hexdigest()


def cache_key(run: Run, fingerprint: str) -> str:
    body = json.dumps({"run": asdict(run), "overrides": VARIANTS[run.variant], "code": fingerprint},
                      sort_keys=True)
    return hashlib.sha256(body.encode()).hexdigest()[:24]


# -- one run ---------------------------------------------------------------------------------
def execute(run: Run, policy_path: str) -> dict[str, Any]:
    """Run ``run`` to its end in this process; returns its result row. Runs in a worker."""
    from rlorca.decision import DecisionParams
    from rlorca.recovery import RecoveryParams
    from rlorca.scenarios import make_scenario

    began = time.monotonic()
    scenario = make_scenario(run.scenario, run.agents, run.spacing, run.seed)
    if run.method == "rvo2":
        from rvo2_reference import Rvo2Run

        sim: Any = Rvo2Run(scenario)
    else:
        from rlorca.policy import load_policy
        from rlorca.simulator import Simulator

        decision, recovery = VARIANTS[run.variant]
        sim = Simulator(scenario, policy=load_policy(policy_path), params=replace(DecisionParams(), **decision),
                        recovery=replace(RecoveryParams(), **recovery))
    from rlorca.decision import reference_decision

    with reference_decision() if run.path == "batch" else contextlib.nullcontext():
        while not sim.finished:
            sim.step()
    s = sim.summary()
    return {"run": asdict(run), "arrived": s["arrived"], "agents": run.agents, "collisions": s["collisions"],
            "min_clearance": s["min_clearance"], "stop_reason": s["stop_reason"], "sim_time": s["sim_time"],
            "max_time": scenario.max_time, "wall_time": round(time.monotonic() - began, 2)}


def run_all(runs: Sequence[Run], policy_path: Path, cache: Path | None, jobs: int,
            log=print) -> dict[Run, dict[str, Any]]:
    """Every run's result, from ``cache`` where the same code made it, else run ``jobs``
    at a time (in this process when 1) and stored there."""
    fingerprint = code_fingerprint(policy_path)
    results: dict[Run, dict[str, Any]] = {}
    todo = []
    for run in runs:
        path = None if cache is None else cache / f"{cache_key(run, fingerprint)}.json"
        if path is not None and path.is_file():
            results[run] = json.loads(path.read_text())
        else:
            todo.append(run)
    if results:
        log(f"{len(results)} of {len(runs)} runs reused from {cache} (same code)")
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)

    def done(run: Run, row: dict[str, Any]) -> None:
        results[run] = row
        if cache is not None:
            target = cache / f"{cache_key(run, fingerprint)}.json"
            tmp = target.with_suffix(".tmp")
            tmp.write_text(json.dumps(row))
            os.replace(tmp, target)
        log(f"[{len(results)}/{len(runs)}] {run.name}: {row['arrived']}/{row['agents']} home, "
            f"{row['collisions']} contacts, {row['stop_reason']} ({row['wall_time']:.1f} s)")

    order = sorted(todo, key=lambda r: -r.cost)
    run_jobs(execute, [(run, (run, str(policy_path))) for run in order], jobs, done)
    return results


# -- the page --------------------------------------------------------------------------------
def clean(row: dict[str, Any]) -> bool:
    return row["collisions"] == 0 and row["arrived"] == row["agents"]


def cell(rows: Sequence[dict[str, Any]]) -> str:
    """One table cell over a member's seeds: agents home (of all), contacts if any."""
    home, total = sum(r["arrived"] for r in rows), sum(r["agents"] for r in rows)
    contacts = sum(r["collisions"] for r in rows)
    text = f"{home}/{total}" if home == total else f"**{home}/{total}**"
    return text + (f", **{contacts} contacts**" if contacts else "")


def totals(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    clearances = [r["min_clearance"] for r in rows if r["min_clearance"] is not None]
    return {"runs": len(rows), "clean": sum(clean(r) for r in rows),
            "home": sum(r["arrived"] for r in rows), "agents": sum(r["agents"] for r in rows),
            "contacts": sum(r["collisions"] for r in rows),
            "runs_with_contact": sum(r["collisions"] > 0 for r in rows),
            "min_clearance": min(clearances) if clearances else None}


def floor_misses(results: dict[Run, dict[str, Any]], variant: str) -> list[Run]:
    """rl-orca runs short of everyone home where RVO2 got everyone home: the issue's floor."""
    misses = []
    for run, row in results.items():
        if run.method != "rl-orca" or run.variant != variant:
            continue
        twin = results.get(replace(run, method="rvo2", variant="defaults", path="eval"))
        if twin is not None and twin["arrived"] == twin["agents"] and row["arrived"] < row["agents"]:
            misses.append(run)
    return misses


def worst(results: dict[Run, dict[str, Any]], variant: str, k: int) -> list[Run]:
    """The ``k`` worst rl-orca runs: most contacts, then the largest share of agents short."""
    rows = [(run, row) for run, row in results.items() if run.method == "rl-orca" and run.variant == variant
            and not clean(row)]
    rows.sort(key=lambda rr: (-rr[1]["collisions"], rr[1]["arrived"] / rr[1]["agents"], rr[0].name))
    return [run for run, _ in rows[:k]]


def summary_line(label: str, t: dict[str, Any]) -> str:
    clearance = "n/a" if t["min_clearance"] is None else f"{t['min_clearance']:.4f} m"
    return (f"| {label} | {t['clean']}/{t['runs']} | {t['home']}/{t['agents']} | {t['contacts']} in "
            f"{t['runs_with_contact']} runs | {clearance} |")


def render(results: dict[Run, dict[str, Any]], set_name: str, variant: str, header: Sequence[str],
           figures: Sequence[tuple[Run, str]] = ()) -> str:
    lines = list(header)
    methods = [("rl-orca", variant), ("rvo2", "defaults")]

    def select(method, var, fam=None):
        return [row for run, row in results.items() if run.method == method and run.variant == var
                and (fam is None or run.scenario == fam)]

    lines += ["", "## Totals", "", "| method | runs clean (no contact, all home) | agents home | contacts "
              "| min clearance |", "| --- | --- | --- | --- | --- |"]
    for method, var in methods:
        for fam in SETS[set_name]:
            rows = select(method, var, fam.scenario)
            if rows:
                lines.append(summary_line(f"{method}, {fam.scenario}", totals(rows)))
        rows = select(method, var)
        if rows:
            lines.append(summary_line(f"**{method}, all**", totals(rows)))
    misses = floor_misses(results, variant)
    lines += ["", f"The floor (wherever RVO2 brings everyone home, rl-orca does too): missed in {len(misses)} "
              "runs" + (": " + ", ".join(f"`{r.name}`" for r in sorted(misses, key=lambda r: r.name))
                        if misses else "") + "."]
    for fam in SETS[set_name]:
        seeds = "" if len(fam.seeds) == 1 else f", seeds {fam.seeds[0]}-{fam.seeds[-1]} summed per cell"
        lines += ["", f"## {TITLES[fam.scenario]}", "",
                  f"Agents home and contacts, rl-orca · RVO2, by size (rows) and spacing in diameters "
                  f"(columns){seeds}.", "",
                  "| agents | " + " | ".join(f"{sp:g}" for sp in fam.spacings) + " |",
                  "| --- | " + " | ".join("---" for _ in fam.spacings) + " |"]
        for n in fam.sizes:
            cells = []
            for sp in fam.spacings:
                pair = []
                for method, var in methods:
                    rows = [results[r] for r in results if r.method == method and r.variant == var
                            and r.scenario == fam.scenario and r.agents == n and r.spacing == sp]
                    pair.append(cell(rows) if rows else "–")
                cells.append(" · ".join(pair))
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
    if figures:
        lines += ["", "## The worst runs", ""]
        for run, png in figures:
            row = results[run]
            lines += [f"`{run.eval_command}`: {row['arrived']}/{row['agents']} home, {row['collisions']} contacts, "
                      f"{row['stop_reason']} at {row['sim_time']:.1f} s.", "", f"![{run.name}]({png})", ""]
    lines += ["", "<details><summary>Every run</summary>", "",
              "| run | home | contacts | min clearance [m] | stop | sim time [s] | wall [s] |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for run in sorted(results, key=lambda r: (r.scenario, r.agents, r.spacing, r.seed, r.method)):
        row = results[run]
        mc = "–" if row["min_clearance"] is None else f"{row['min_clearance']:.4f}"
        lines.append(f"| {run.name} | {row['arrived']}/{row['agents']} | {row['collisions']} | {mc} | "
                     f"{row['stop_reason']} | {row['sim_time']:.2f} | {row['wall_time']:.1f} |")
    lines += ["", "</details>"]
    return "\n".join(lines) + "\n"


def plot_runs(runs: Sequence[Run], policy_path: Path, out_dir: Path, page_dir: Path = ROOT / "docs"
              ) -> list[tuple[Run, str]]:
    """Redo ``runs`` through ``swarm eval`` (default parameters) and draw each with ``swarm
    plot`` into ``out_dir``; returns (run, png path relative to ``page_dir``, where the page
    that shows them lives)."""
    from rlorca.scenarios import make_scenario
    from swarm.evaluation import eval_run, run_eval
    from swarm.options import resolve_policy
    from swarm.rundir import read_summary
    from swarm.runlog import LOG_FILE, read_run_log
    from swarm.trajectory_plot import draw_trajectories

    out_dir.mkdir(parents=True, exist_ok=True)
    drawn = []
    for run in runs:
        scenario = make_scenario(run.scenario, run.agents, run.spacing, run.seed)
        with tempfile.TemporaryDirectory() as tmp:
            run_dir = Path(tmp) / run.name
            run_eval(eval_run(run.name, run_dir, scenario, run.method, resolve_policy(run.method, policy_path)))
            png = out_dir / f"{run.name}.png"
            draw_trajectories(read_run_log(run_dir / LOG_FILE), png, read_summary(run_dir))
        drawn.append((run, os.path.relpath(png, page_dir)))
    return drawn


def git_describe() -> str:
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "rlorca", "scripts"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown commit"
    return head + (" with uncommitted changes" if dirty else "")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=tuple(SETS), default="quick", dest="set_name",
                        help="which runs: tuning, report (held out), fresh (held out too: sizes and seeds "
                             "neither of those names), ablation or quick (default)")
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--variant", choices=tuple(VARIANTS), default="defaults",
                        help="rl-orca with these parameter changes (default: the shipped parameters)")
    parser.add_argument("--path", choices=("eval", "batch"), default="eval",
                        help="rl-orca with the compiled decision as swarm eval runs it (default), or the numpy reference")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--policy", type=Path, default=None, help="policy .npz (default the shipped one)")
    parser.add_argument("--cache", type=Path, default=ROOT / "runs" / "density-cache",
                        help="where finished runs are kept for reuse (default runs/density-cache)")
    parser.add_argument("--no-cache", action="store_true", help="run everything, keep nothing")
    parser.add_argument("--out", type=Path, default=None, help="write the page here (markdown)")
    parser.add_argument("--json", type=Path, default=None, help="write every run's row here")
    parser.add_argument("--plot-worst", type=int, default=0, metavar="K",
                        help="redo the K worst rl-orca runs through swarm eval and draw them")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures" / "density")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    if args.plot_worst < 0:
        parser.error(f"--plot-worst must be >= 0, got {args.plot_worst}")
    from rlorca.policy import default_policy_path

    policy_path = (args.policy or default_policy_path()).resolve()
    if not policy_path.is_file():
        parser.error(f"--policy {policy_path}: no such file")
    if "rvo2" in args.methods:
        from rvo2_reference import available

        if not available():
            parser.error("--methods rvo2 needs pyrvo (RVO2's Python wrapper): pip install pyrvo")
    runs = plan(args.set_name, args.methods, args.variant, args.path)
    began = time.monotonic()
    results = run_all(runs, policy_path, None if args.no_cache else args.cache, args.jobs,
                      log=lambda m: print(m, flush=True))
    wall = time.monotonic() - began
    page_dir = (args.out.parent if args.out else ROOT / "docs").resolve()
    figures = plot_runs(worst(results, args.variant, args.plot_worst), policy_path, args.figures, page_dir) \
        if args.plot_worst else []
    command = "python scripts/density_sweep.py " + " ".join(argv if argv is not None else sys.argv[1:])
    header = [f"`{command}` at {git_describe()}, {len(runs)} runs ({wall:.0f} s of wall time here, runs reused "
              f"from the cache included), set `{args.set_name}`, rl-orca variant `{args.variant}`."]
    page = render(results, args.set_name, args.variant, header, figures)
    if args.out:
        args.out.write_text(page)
    if args.json:
        args.json.write_text(json.dumps([results[r] for r in runs], indent=1) + "\n")
    print(page[: page.find("<details>")])
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The paper's trajectory figures, redrawn: `swarm eval` with rl-orca, then `swarm plot`.

Fig. 3 (swap with 3, 4 and 8 agents), Fig. 4 (circle, 42 agents) and Fig. 5 (flower, 20
agents); for the last two also the middle of the process, as in the paper's middle panels:
the same run cut at half its length (runs are deterministic, so it is the first half of
the full run). Each PNG is re-encoded with a 256-colour palette to stay small. Writes
docs/figures/*.png and docs/figures.md (captions read from each run's summary.json).

    python scripts/make_figures.py [--policy FILE.npz] [--out-dir docs/figures]
        [--runs-dir DIR]

Exit status 0 when every figure was written, 1 when a command failed (its stderr is shown).
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = Path(__file__).resolve().parent
for _path in (str(ROOT), str(SCRIPTS)):
    if _path not in sys.path:
        sys.path.insert(0, _path)

from results_table import number, outcome  # noqa: E402

PALETTE_COLOURS = 256  # colours kept when re-encoding a PNG


@dataclass(frozen=True)
class Figure:
    name: str  #: file stem in the output directory
    scenario: str
    agents: int
    group: str  #: the paper figure it redraws
    middle: bool = False  #: also draw the run cut at half its length


FIGURES = (
    Figure("swap3", "swap", 3, "Fig. 3"),
    Figure("swap4", "swap", 4, "Fig. 3"),
    Figure("swap8", "swap", 8, "Fig. 3"),
    Figure("circle42", "circle", 42, "Fig. 4", middle=True),
    Figure("flower20", "flower", 20, "Fig. 5", middle=True),
)
GROUPS = {
    "Fig. 3": "Swap with three, four and eight agents: each goal is the antipodal start; "
              "the three-agent case is the classic ORCA deadlock.",
    "Fig. 4": "42 agents on a circle, starting at half speed towards their clockwise "
              "neighbour; goals antipodal. Middle of the process, then complete.",
    "Fig. 5": "20 agents on two concentric circles, each goal on the other circle through "
              "the centre. Middle of the process, then complete.",
}


def swarm(*args: str | os.PathLike) -> list[str]:
    return [sys.executable, "-m", "swarm", *map(str, args)]


def run(command: list[str]) -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    env.setdefault("OMP_NUM_THREADS", "1")
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"`{shlex.join(command)}` exited {result.returncode}:\n{result.stderr}")


def shrink_png(path: Path, colours: int = PALETTE_COLOURS) -> None:
    """Re-encode ``path`` with a palette of ``colours`` (no dithering), in place."""
    from PIL import Image

    with Image.open(path) as image:
        quantized = image.convert("RGB").quantize(
            colors=colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    quantized.save(path, optimize=True)


def draw(fig: Figure, policy: Path | None, runs: Path, out_dir: Path,
         max_time: float | None = None, suffix: str = "") -> dict[str, Any]:
    """``swarm eval`` then ``swarm plot`` for ``fig``; returns the run's summary with the
    commands and the PNG's path under ``"figure"``."""
    from swarm.rundir import read_summary

    run_dir = runs / f"{fig.name}{suffix}"
    eval_args = ["eval", "--scenario", fig.scenario, "--agents", str(fig.agents),
                 "--method", "rl-orca", "--headless", "--out", str(run_dir)]
    if policy is not None:
        eval_args += ["--policy", str(policy)]
    if max_time is not None:
        eval_args += ["--max-time", f"{max_time:g}"]
    png = out_dir / f"{fig.name}{suffix}.png"
    run(swarm(*eval_args))
    run(swarm("plot", run_dir, "-o", png))
    shrink_png(png)
    summary = read_summary(run_dir)
    summary["figure"] = png
    summary["middle"] = bool(suffix)
    shown = [a for a in eval_args if a != "--headless"]
    del shown[shown.index("--out"):shown.index("--out") + 2]  # it may be a temporary directory
    summary["eval_command"] = "swarm " + shlex.join(shown)
    return summary


def caption(summary: dict[str, Any]) -> str:
    if summary["middle"]:
        contacts = summary["collisions"]
        so_far = (f"the same run cut at {summary['sim_time']:g} s: {summary['arrived']}/"
                  f"{summary['agents']} arrived so far, "
                  + ("no contact" if not contacts else f"**{contacts} contacts**"))
    else:
        so_far = f"{summary['scenario']} {summary['agents']}, {summary['sim_time']:g} s: {outcome(summary)}"
    return (f"{so_far}, min clearance "
            f"{number(summary['min_clearance'], 'min_clearance')} m "
            f"({Path(summary['figure']).stat().st_size // 1024} KB)")


def page(command: str, drawn: Sequence[dict[str, Any]], out_dir: Path, page_dir: Path,
         wall: float) -> str:
    first = drawn[0]
    policy = first.get("policy")
    out = ["# Figures", "",
           "Generated by `scripts/make_figures.py`; do not edit by hand: rerun the command. "
           "Each image is `swarm plot` of a `swarm eval --method rl-orca` run; the caption's "
           "numbers are that run's summary.json. Numbers for every method and scenario: "
           "[results.md](results.md).", "",
           f"- command: `{command}`",
           f"- policy: `{_shown(Path(policy)) if policy else None}`, sha256 "
           f"`{first.get('policy_sha256')}`",
           f"- generated: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}, "
           f"{wall:.0f} s", ""]
    for group, text in GROUPS.items():
        members = [s for s in drawn if s["group"] == group]
        if not members:
            continue
        out += [f"## Paper {group}", "", text, "", "<p>"]
        width = max(24, 96 // len(members))
        for s in members:
            rel = os.path.relpath(s["figure"], page_dir)
            out.append(f'<img src="{rel}" width="{width}%" alt="{s["scenario"]} '
                       f'{s["agents"]} agents">')
        out += ["</p>", ""]
        for s in members:
            out.append(f"- **{Path(s['figure']).name}**: {caption(s)}. `{s['eval_command']}`")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="make_figures.py", description=__doc__.splitlines()[0])
    parser.add_argument("--policy", type=Path, metavar="FILE.npz",
                        help="policy for rl-orca (default: the shipped one)")
    parser.add_argument("--out-dir", type=Path, default=ROOT / "docs" / "figures", metavar="DIR",
                        help="where the PNGs go (default docs/figures); the page goes beside "
                             "it as figures.md")
    parser.add_argument("--runs-dir", type=Path, metavar="DIR",
                        help="keep the run directories here (default: a temporary directory)")
    parser.add_argument("--only", nargs="+", choices=[f.name for f in FIGURES], metavar="NAME",
                        help="draw only these (default: all)")
    args = parser.parse_args(argv)
    if args.runs_dir is not None and args.runs_dir.exists() and any(args.runs_dir.iterdir()):
        print(f"make_figures.py: error: --runs-dir {args.runs_dir} is not empty", file=sys.stderr)
        return 2
    args.out_dir.mkdir(parents=True, exist_ok=True)
    figures = [f for f in FIGURES if args.only is None or f.name in args.only]
    start = time.monotonic()
    drawn: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="figures-") as tmp:
        runs = args.runs_dir or Path(tmp)
        runs.mkdir(parents=True, exist_ok=True)
        try:
            for fig in figures:
                full = draw(fig, args.policy, runs, args.out_dir)
                if fig.middle:
                    half = round(full["sim_time"] / 2.0, 1)
                    mid = draw(fig, args.policy, runs, args.out_dir, max_time=half,
                               suffix="-middle")
                    drawn.append({**mid, "group": fig.group})
                drawn.append({**full, "group": fig.group})
                print(f"drew {fig.name}: {outcome(full).replace('**', '')}", file=sys.stderr)
        except RuntimeError as exc:
            print(f"make_figures.py: {exc}", file=sys.stderr)
            return 1
    page_path = args.out_dir.parent / "figures.md"
    command = "python scripts/make_figures.py" + (" " + shlex.join(argv) if argv else "")
    page_path.write_text(page(command, drawn, args.out_dir, page_path.parent,
                              time.monotonic() - start))
    print(f"wrote {page_path} and {len(drawn)} PNGs in {args.out_dir}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

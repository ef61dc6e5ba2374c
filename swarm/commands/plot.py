"""``swarm plot RUN_DIR [-o FILE.png]``: draw the trajectories of a run, like the paper's
figures. Reads trajectory.mcap (a truncated one too: a killed run is drawn up to where its
log ends) and summary.json when the run wrote one. Default output RUN_DIR/trajectories.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from swarm.errors import RunError, UsageError

DEFAULT_OUTPUT = "trajectories.png"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plot", help="draw the trajectories of a run, like the paper's figures",
        description="Draw the trajectories of a run from its trajectory.mcap.",
    )
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                        help="a run directory written by `swarm eval` (or the .mcap itself)")
    parser.add_argument("-o", "--output", type=Path, metavar="FILE.png",
                        help=f"where to write the image (default RUN_DIR/{DEFAULT_OUTPUT})")


def run(args: argparse.Namespace) -> int:
    from swarm.rundir import read_summary
    from swarm.runlog import LOG_FILE, read_run_log
    from swarm.trajectory_plot import draw_trajectories

    target: Path = args.run_dir
    if not target.exists():
        raise UsageError(f"{target} does not exist; pass a run directory such as runs/<run-id>")
    log_path = target if target.is_file() else target / LOG_FILE
    run_dir = log_path.parent
    if not log_path.is_file():
        raise UsageError(f"{run_dir} holds no {LOG_FILE}; pass a directory written by "
                         "`swarm eval`")
    out: Path = args.output or run_dir / DEFAULT_OUTPUT
    if out.suffix.lower() != ".png":
        raise UsageError(f"-o {out}: only PNG is written; give a name ending in .png")
    if not out.parent.is_dir():
        raise UsageError(f"-o {out}: directory {out.parent} does not exist; create it first")
    try:
        log = read_run_log(log_path)
    except (OSError, ValueError) as exc:
        raise RunError(f"cannot read {log_path}: {exc}") from None
    if len(log.ticks) == 0:
        raise RunError(f"{log_path} holds no tick yet (the run stopped before its first "
                       "flush); nothing to draw")
    try:
        summary = read_summary(run_dir)
    except ValueError:  # a damaged summary.json: the log alone still draws
        summary = None
    try:
        draw_trajectories(log, out, summary)
    except OSError as exc:
        raise RunError(f"cannot write {out}: {exc}") from None
    note = "" if log.complete else " (the log was truncated: drawn up to where it ends)"
    print(f"wrote {out}{note}")
    return 0

"""``swarm explain RUN_DIR --agent I --at T [-o FILE.png]``: why agent I did what it did at
simulated time T [s] (the action applied from T to T + dt): the neighbours it used, the ORCA
half-planes it faced in action space, the preferred and the chosen action, the QP's slack and its recovery state, from the
log's ``/decisions`` (``--diagnostics summary`` gives the figures, ``full`` everything and
the drawing; docs/diagnostics.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from swarm.errors import RunError, UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "explain", help="why an agent did what it did at a moment of a run",
        description="Print (and with -o draw) one agent's decision from a run's trajectory.mcap.",
    )
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run directory")
    parser.add_argument("--agent", type=int, required=True, metavar="I", help="the agent's id")
    parser.add_argument("--at", type=float, required=True, metavar="T",
                        help="simulated time [s]: the decision applied from then on, for one tick (the nearest)")
    parser.add_argument("-o", "--output", type=Path, metavar="FILE.png",
                        help="also draw the decision there (needs --diagnostics full)")


def run(args: argparse.Namespace) -> int:
    import math

    from swarm.explain import draw_decision, explain_text, find_decision, setting_of
    from swarm.runlog import LOG_FILE, read_run_log

    run_dir: Path = args.run_dir
    if not (run_dir / LOG_FILE).is_file():
        raise UsageError(f"{run_dir} holds no {LOG_FILE}; pass a run directory such as runs/<run-id>")
    if args.output is not None:
        if args.output.suffix.lower() != ".png":
            raise UsageError(f"-o {args.output}: only PNG is written; give a name ending in .png")
        if not args.output.parent.is_dir():
            raise UsageError(f"-o {args.output}: directory {args.output.parent} does not exist")
    try:
        log = read_run_log(run_dir)
    except (OSError, ValueError) as exc:
        raise RunError(f"cannot read {run_dir / LOG_FILE}: {exc}") from None
    if not 0 <= args.agent < log.agents:
        raise UsageError(f"--agent {args.agent}: the run has agents 0 to {log.agents - 1}")
    dt = float(log.scenario["dt"])
    end = float(log.times[-1]) if len(log.times) else 0.0
    if not (math.isfinite(args.at) and 0.0 <= args.at <= end):
        raise UsageError(f"--at {args.at}: the run's log covers 0 to {end:.2f} s")
    try:
        moment = find_decision(run_dir, args.agent, args.at, dt)
    except ValueError as exc:
        raise RunError(f"{run_dir}: {exc}; rerun it with --diagnostics full "
                       f"(swarm eval --setup {run_dir / 'setup.json'} --diagnostics full)") from None
    setting = None
    if moment.detail is not None:
        try:
            setting = setting_of(run_dir)
        except Exception as exc:  # noqa: BLE001 - no setup.json, or a policy gone: print what the log says
            print(f"swarm explain: note: cannot load the run's setup ({exc}); not recomputing")
    print(explain_text(moment, setting))
    if args.output is not None:
        if moment.detail is None or setting is None:
            raise RunError(f"the drawing needs the run's --diagnostics full records and its setup.json; "
                           f"this log has {moment.level}")
        try:
            draw_decision(moment, setting, args.output)
        except OSError as exc:
            raise RunError(f"cannot write {args.output}: {exc}") from None
        print(f"wrote {args.output}")
    return 0

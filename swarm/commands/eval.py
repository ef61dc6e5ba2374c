"""``swarm eval``: a scenario in one process, no network; the reference implementation.

Writes the run directory (summary.json, trajectory.mcap). On a terminal it shows a small
live view; with ``--headless`` it prints one JSON object per line on stdout instead: a
``"type": "metrics"`` line per simulated second and a final ``"type": "summary"`` line
holding summary.json. Ctrl-C (or SIGTERM) ends the run at the next tick; what exists is
written, ``stop_reason`` is ``"interrupted"`` and the exit status 130 (143).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from swarm.errors import RunError
from swarm.options import add_run_options

CLOCK_HELP = ("accepted for symmetry with `swarm launch` and ignored: eval always steps "
              "in lockstep, and summary.json records clock: lockstep")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval", help="run a scenario in one process, no network (the reference)",
        description="Run a scenario in one process, no network, to its end, and write "
                    "the run directory (summary.json, trajectory.mcap).",
    )
    add_run_options(parser, clock_help=CLOCK_HELP)


class HeadlessLines:
    """Prints a JSON metrics line on ``stream`` each time a whole simulated second passes."""

    def __init__(self, stream: Any, every: float = 1.0) -> None:
        self.stream = stream
        self.every = every  # [s] simulated
        self._next = every

    def __call__(self, snapshot: dict[str, Any]) -> None:
        if snapshot["stop_reason"] is not None or snapshot["sim_time"] < self._next - 1e-9:
            return
        while self._next <= snapshot["sim_time"] + 1e-9:
            self._next += self.every
        print(json.dumps({"type": "metrics", **snapshot}), file=self.stream, flush=True)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from swarm.evaluation import EVAL_CLOCK, start_run
    from swarm.options import setup_from_args
    from swarm.signals import StopRequest
    from swarm.status_view import result_line

    setup, policy = setup_from_args(args, clock=EVAL_CLOCK, networked=False)
    setup = start_run(setup, policy, args.out)
    run_dir = setup.run_dir
    if args.clock == "realtime":
        print("swarm eval: note: --clock is ignored; eval always steps in lockstep",
              file=sys.stderr)
    if setup.setup.method == "orca" and args.policy is not None:
        print("swarm eval: note: --policy is ignored by --method orca", file=sys.stderr)

    console = Console()
    try:
        with StopRequest() as stop:
            summary = _run(args, setup, console, stop)
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):
            raise
        raise RunError(f"the run failed writing {run_dir}: {exc}") from None
    if not args.headless:
        console.print(result_line(summary), highlight=False, soft_wrap=True)
        console.print(f"run directory: {run_dir}", highlight=False, soft_wrap=True)
    if stop.requested:
        print(f"swarm eval: interrupted; wrote what exists to {run_dir}", file=sys.stderr)
    return stop.exit_status


def _run(args: argparse.Namespace, setup: Any, console: Any, stop: Any) -> dict[str, Any]:
    """Run with the output ``args`` ask for: JSON lines, the live view, or nothing."""
    from swarm.evaluation import run_eval
    from swarm.status_view import LiveStatus

    if args.headless:
        summary = run_eval(setup, on_tick=HeadlessLines(sys.stdout), stop=stop)
        print(json.dumps({"type": "summary", **summary}), flush=True)
    elif console.is_terminal:
        with LiveStatus(console) as view:
            summary = run_eval(setup, stop=stop, on_tick=lambda snap: view.update(
                snap, force=snap["stop_reason"] is not None))
    else:
        summary = run_eval(setup, stop=stop)
    return summary

"""``swarm train``: train the two-agent policy with Evolution Strategies.

Parse the options, build a :class:`rlorca.training.trainer.TrainConfig` (or resume one from
a checkpoint), run the iterations with a progress bar (or one JSON object per iteration
with ``--headless``), write the best validated policy as the ``.npz`` agents load. Ctrl-C
saves a checkpoint and the best policy so far. See ``docs/training.md``.

Exit status: 0 when training ran to its end, 2 for bad options, 1 when it could not run
(unreadable checkpoint, unwritable output), 130 after ctrl-C (checkpoint and policy saved).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
from pathlib import Path
from typing import Any, Callable

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
DEFAULT_OUT = "policy.npz"

# option name -> (TrainConfig field, or "problem.<field>") for the options a checkpoint fixes
CONFIG_OPTIONS = {
    "population": "pairs",
    "episodes": "episodes",
    "seed": "seed",
    "sigma": "sigma",
    "lr": "lr",
    "lr_final": "lr_final",
    "sigma_final": "sigma_final",
    "weight_decay": "weight_decay",
    "validation_episodes": "validation_episodes",
    "validate_every": "validate_every",
    "episode_time": "problem.episode_time",
    "dynamics": "problem.dynamics",
}
DYNAMICS = ("bicycle", "unicycle", "double-integrator")  # rlorca.dynamics.MODELS (a test says so)


def _integer(minimum: int, words: str) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``, described as ``words`` in the error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {words}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected a {words}, got {text!r}")
        return value

    return parse


_positive_int = _integer(1, "positive integer")
_seed = _integer(0, "non-negative integer")


def _number(minimum: float, strict: bool) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        ok = value == value and value != float("inf") and (value > minimum if strict else value >= minimum)
        if not ok:
            raise argparse.ArgumentTypeError(f"expected a number {'>' if strict else '>='} {minimum}, got {text!r}")
        return value

    return parse


def register(subparsers) -> argparse.ArgumentParser:
    """Add ``train`` and its options to the ``swarm`` subcommands."""
    from rlorca.training.trainer import TrainConfig

    d = TrainConfig()
    p = subparsers.add_parser(
        "train",
        help="train the two-agent policy with Evolution Strategies",
        description="Train the two-agent collision-avoidance policy (paper Sec. IV-A) with "
        "Evolution Strategies and write it as the .npz that agents load. "
        "See docs/training.md.",
    )
    p.add_argument("--iterations", type=_positive_int, default=None, metavar="N",
                   help=f"ES iterations (default {d.iterations}; with --resume, the new total)")
    p.add_argument("--population", type=_positive_int, default=None, metavar="PAIRS",
                   help=f"antithetic noise pairs per iteration (default {d.pairs})")
    p.add_argument("--episodes", type=_positive_int, default=None, metavar="E",
                   help=f"two-agent episodes per iteration (default {d.episodes})")
    p.add_argument("--seed", type=_seed, default=None, help=f"seeds everything random (default {d.seed})")
    p.add_argument("--sigma", type=_number(0.0, True), default=None,
                   help=f"parameter noise standard deviation (default {d.sigma})")
    p.add_argument("--lr", type=_number(0.0, True), default=None, help=f"Adam step size (default {d.lr})")
    p.add_argument("--lr-final", type=_number(0.0, True), default=None, metavar="FRACTION",
                   help=f"step size at the last iteration as a fraction of --lr, linear in between (default {d.lr_final})")
    p.add_argument("--sigma-final", type=_number(0.0, True), default=None, metavar="FRACTION",
                   help=f"sigma at the last iteration as a fraction of --sigma (default {d.sigma_final})")
    p.add_argument("--weight-decay", type=_number(0.0, False), default=None,
                   help=f"L2 coefficient (default {d.weight_decay})")
    p.add_argument("--dynamics", choices=DYNAMICS, default=None, metavar="NAME",
                   help="the robot model both agents are: bicycle (default), unicycle or double-integrator; "
                        "the policy file records it, and a run of another model refuses it")
    p.add_argument("--episode-time", type=_number(0.0, True), default=None, metavar="SECONDS",
                   help=f"length of an episode [s] (default {d.problem.episode_time})")
    p.add_argument("--validation-episodes", type=_positive_int, default=None, metavar="N",
                   help=f"size of the held-out validation set (default {d.validation_episodes})")
    p.add_argument("--validate-every", type=_positive_int, default=None, metavar="N",
                   help=f"iterations between validations (default {d.validate_every})")
    p.add_argument("--out", type=Path, default=Path(DEFAULT_OUT), metavar="FILE.npz",
                   help=f"where to write the policy (default {DEFAULT_OUT})")
    p.add_argument("--checkpoint-dir", type=Path, default=None, metavar="DIR",
                   help="where checkpoints go (default: FILE.ckpt/ beside --out)")
    p.add_argument("--resume", type=Path, default=None, metavar="CHECKPOINT",
                   help="continue the run saved in this checkpoint file (or directory)")
    p.add_argument("--threads", type=_positive_int, default=1, help="torch threads (default 1)")
    p.add_argument("--headless", action="store_true",
                   help="no progress bar: one JSON object per iteration on stdout")
    return p


class _Usage(Exception):
    """Bad options: exit status 2."""


def _fail_usage(message: str) -> int:
    print(f"swarm train: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _config_value(config, dotted: str):
    obj = config
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def build_config(args: argparse.Namespace):
    """The :class:`TrainConfig` of fresh-start options (defaults where not given)."""
    from rlorca.training.problem import ProblemParams
    from rlorca.training.trainer import TrainConfig

    base = TrainConfig()
    values: dict[str, Any] = {}
    problem: dict[str, Any] = {}
    for option, dotted in CONFIG_OPTIONS.items():
        given = getattr(args, option)
        if given is None:
            continue
        if dotted.startswith("problem."):
            problem[dotted.split(".", 1)[1]] = given
        else:
            values[dotted] = given
    if args.iterations is not None:
        values["iterations"] = args.iterations
    try:
        if problem:
            values["problem"] = dataclasses.replace(ProblemParams(), **problem)
        return dataclasses.replace(base, **values)
    except ValueError as exc:
        raise _Usage(f"bad option value: {exc}") from None


def _checkpoint_file(path: Path) -> Path:
    from rlorca.training.trainer import CHECKPOINT_NAME

    return path / CHECKPOINT_NAME if path.is_dir() else path


def command_line(config, out: Path) -> str:
    """The ``swarm train`` command that reproduces ``config``."""
    parts = ["swarm", "train", "--iterations", str(config.iterations)]
    for option, dotted in CONFIG_OPTIONS.items():
        parts += ["--" + option.replace("_", "-"), str(_config_value(config, dotted))]
    parts += ["--out", str(out)]
    return shlex.join(parts)


class _Display:
    """The progress bar (rich, on stderr) or the JSON lines (stdout) of ``--headless``."""

    def __init__(self, headless: bool, total: int, done: int, stream=None) -> None:
        self.headless = headless
        self.stream = stream or sys.stdout
        self.progress = None
        if not headless:
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)

            self.progress = Progress(
                TextColumn("[bold]train[/] iteration"),
                MofNCompleteColumn(),
                BarColumn(),
                TextColumn("reward {task.fields[reward]}"),
                TextColumn("validation {task.fields[validation]}"),
                TimeElapsedColumn(),
                TextColumn("left"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
            )
            self.task = self.progress.add_task("train", total=total, completed=done, reward="-", validation="-")

    def __enter__(self) -> "_Display":
        if self.progress is not None:
            self.progress.start()
        return self

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.stop()

    def emit(self, record: dict[str, Any]) -> None:
        if self.headless:
            print(json.dumps(record), file=self.stream, flush=True)

    def iteration(self, report, last_validation) -> None:
        self.emit({"event": "iteration", **report.to_dict()})
        if self.progress is not None:
            validation = "-" if last_validation is None else f"{100 * last_validation.success_rate:.1f}%"
            self.progress.update(self.task, completed=report.iteration, reward=f"{report.reward:.1f}",
                                 validation=validation)

    def message(self, text: str) -> None:
        if self.progress is not None:
            self.progress.console.print(text)


def _save_results(trainer, args, checkpoint: Path, command: str) -> tuple[Path, Path]:
    if trainer.best is None:
        trainer.validate()
    trainer.checkpoint(checkpoint)
    policy = trainer.policy(trainer.metadata(command))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    policy.save(args.out)
    return args.out, checkpoint


def run(args: argparse.Namespace) -> int:
    """Train as ``args`` say; the exit status (see the module docstring)."""
    try:
        return _run(args)
    except _Usage as exc:
        return _fail_usage(str(exc))


def _run(args: argparse.Namespace) -> int:
    from rlorca.training.trainer import CHECKPOINT_NAME, Trainer

    if args.out.suffix != ".npz":
        raise _Usage(f"--out must name a .npz file, got {str(args.out)!r}")
    if args.out.exists() and args.out.is_dir():
        raise _Usage(f"--out {str(args.out)!r} is a directory; name a .npz file")
    checkpoint_dir = args.checkpoint_dir or args.out.with_name(args.out.stem + ".ckpt")

    import torch

    torch.set_num_threads(args.threads)
    if args.resume is not None:
        source = _checkpoint_file(args.resume)
        if not source.exists():
            raise _Usage(f"--resume: no checkpoint at {str(source)!r}")
        try:
            trainer = Trainer.resume(source, iterations=args.iterations)
        except ValueError as exc:
            print(f"swarm train: error: {exc}", file=sys.stderr)
            return EXIT_FAILED
        for option, dotted in CONFIG_OPTIONS.items():
            given = getattr(args, option)
            saved = _config_value(trainer.config, dotted)
            if given is not None and given != saved:
                flag = "--" + option.replace("_", "-")
                raise _Usage(
                    f"{flag} {given} differs from the checkpoint's {saved}; a resumed run keeps "
                    f"its settings, so drop {flag} (only --iterations may change)"
                )
        if trainer.done:
            raise _Usage(
                f"the checkpoint has done {trainer.iteration} of {trainer.config.iterations} "
                "iterations; pass a larger --iterations to continue"
            )
    else:
        trainer = Trainer(build_config(args))
    checkpoint = checkpoint_dir / CHECKPOINT_NAME
    command = command_line(trainer.config, args.out)
    try:
        checkpoint_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"swarm train: error: cannot create --checkpoint-dir {str(checkpoint_dir)!r}: {exc}", file=sys.stderr)
        return EXIT_FAILED

    from swarm.signals import StopRequest

    display = _Display(args.headless, trainer.config.iterations, trainer.iteration)
    # The first Ctrl-C (or SIGTERM) is a request, looked at between iterations. It used to
    # be a KeyboardInterrupt raised wherever the signal landed, and now and then that one
    # was lost (the training went on for minutes; seen 1 in 30 here, with the main thread
    # deep in torch and the garbage collector). A second Ctrl-C still raises
    # KeyboardInterrupt mid-iteration, which Trainer.step undoes.
    interrupted = False
    try:
        with StopRequest() as stop, display:
            while not trainer.done and not stop.requested:
                report = trainer.step()
                display.iteration(report, trainer.last_validation)
                if report.validation is not None:
                    trainer.checkpoint(checkpoint)
            interrupted = stop.requested
    except KeyboardInterrupt:
        interrupted = True
    if interrupted:
        out, ckpt = _save_results(trainer, args, checkpoint, command)
        display.emit({"event": "interrupted", "iteration": trainer.iteration, "out": str(out),
                      "checkpoint": str(ckpt), "validation": trainer.best.to_dict()})
        print(f"swarm train: interrupted after {trainer.iteration} iterations; checkpoint {ckpt}, "
              f"best policy so far {out}; continue with --resume {ckpt}", file=sys.stderr)
        return EXIT_INTERRUPTED
    try:
        out, ckpt = _save_results(trainer, args, checkpoint, command)
    except OSError as exc:
        print(f"swarm train: error: cannot write results: {exc}", file=sys.stderr)
        return EXIT_FAILED
    best = trainer.best
    display.emit({"event": "done", "iteration": trainer.iteration, "out": str(out), "checkpoint": str(ckpt),
                  "wall_time": round(trainer.elapsed, 3), "validation": best.to_dict()})
    if not args.headless:
        time_text = "-" if best.mean_time is None else f"{best.mean_time:.2f} s"
        print(
            f"wrote {out}: validation success {100 * best.success_rate:.1f}%, collisions "
            f"{100 * best.collision_rate:.1f}%, mean time {time_text} (iteration {best.iteration}); "
            f"{trainer.iteration} iterations in {trainer.elapsed:.0f} s",
            file=sys.stderr,
        )
    return EXIT_OK

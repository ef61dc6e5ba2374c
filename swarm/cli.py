"""The ``swarm`` command line: one subcommand per module in :mod:`swarm.commands`.

Each subcommand module exposes ``register(subparsers)`` (adds its parser) and
``run(args) -> int`` (the exit status). Modules are imported to register their options, so
they import nothing heavy at module level: numpy, rlorca, torch and matplotlib are imported
inside ``run``. A subcommand whose module does not exist is simply not offered.

Exit status (the contract): 0 the run went to its end, 1 it could not run, 2 bad arguments,
130 interrupted with Ctrl-C (143 on SIGTERM) after writing what exists.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
from types import ModuleType

from swarm import __version__
from swarm.errors import CommandError

COMMANDS = ("launch", "eval", "watch", "router", "world", "agent", "deploy", "train", "plot", "explain")
"""Subcommands in the order ``swarm --help`` lists them; module ``swarm.commands.<name>``."""

EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention


def _command_module(name: str) -> ModuleType | Exception | None:
    """The module of subcommand ``name``; None when it does not exist, the exception when
    it exists but cannot be imported (a missing optional dependency)."""
    module_name = f"swarm.commands.{name}"
    if importlib.util.find_spec(module_name) is None:
        return None
    try:
        return importlib.import_module(module_name)
    except ImportError as exc:
        return exc


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Run, record and plot rlorca collision-avoidance scenarios.",
    )
    parser.add_argument("--version", action="version", version=f"swarm {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = _command_module(name)
        if module is None:
            continue
        if isinstance(module, Exception):
            _register_unavailable(subparsers, name, module)
        else:
            module.register(subparsers)
    return parser


def _register_unavailable(subparsers, name: str, exc: Exception) -> None:
    """A subcommand whose module needs something not installed: it says so when run."""
    sub = subparsers.add_parser(name, help=f"(unavailable: {exc})", add_help=False)
    sub.set_defaults(_unavailable=f"{exc}; install the missing package (for training: "
                                  "pip install 'swarm-rlorca[train]')")


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), run the subcommand, return its exit status.

    Without ``argv`` this is the process's entry point (the ``swarm`` script, ``python -m
    swarm``) and does not return: Ctrl-C at any moment, while the modules load too, ends
    it with status 130 and one line, never a traceback; and once the command is done, the
    process ends at once with its status (:func:`_exit_now`)."""
    if argv is not None:
        return _main(argv)
    try:
        status = _main(None)
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        status = EXIT_INTERRUPTED
    _exit_now(status)


def _exit_now(status: int) -> None:
    """Flush stdout and stderr and end the process with ``status``, skipping the
    interpreter's shutdown: every command has closed its files, sessions and children by
    now, and what is left (finalizers, torch's threads: seconds on a loaded machine) is
    where a Ctrl-C would print a traceback or kill the process with -SIGINT instead of
    the status the command returned."""
    import signal

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)  # a Ctrl-C now changes nothing
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed pipe: nothing more can be said there
            pass
    os._exit(status)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    prefix = f"swarm {args.command}: error:"
    if getattr(args, "_unavailable", None):
        print(f"{prefix} this command is unavailable: {args._unavailable}", file=sys.stderr)
        return 1
    if unknown:
        parser.parse_args(argv)  # argparse's own message and exit status 2
    module = importlib.import_module(f"swarm.commands.{args.command}")
    try:
        return int(module.run(args))
    except CommandError as exc:
        print(f"{prefix} {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # Whoever read stdout went away (`swarm eval --headless | head`): stop quietly.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(f"swarm {args.command}: stdout was closed; stopped", file=sys.stderr)
        return 1

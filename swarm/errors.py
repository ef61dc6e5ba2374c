"""The two kinds of error a command reports to its user, each with its exit status.

Raise them with a message that says what to do; :func:`swarm.cli.main` prints the message
as one line on stderr (no traceback) and exits with :attr:`exit_status`.
"""

from __future__ import annotations


class CommandError(Exception):
    """Base: an error the user can act on."""

    exit_status = 1


class UsageError(CommandError):
    """The arguments are wrong (exit status 2, as argparse's own errors)."""

    exit_status = 2


class RunError(CommandError):
    """The arguments are fine but the run could not happen (exit status 1)."""

    exit_status = 1

"""One module per ``swarm`` subcommand, each with ``register(subparsers)`` and
``run(args) -> int``; see :mod:`swarm.cli`."""

"""``python -m swarm``: the same as the ``swarm`` command."""

from swarm.cli import main

if __name__ == "__main__":
    raise SystemExit(main())

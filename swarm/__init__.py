"""swarm: runs rlorca scenarios and records them.

This package holds everything that touches files, terminals and (later) the network; the
algorithm itself lives in :mod:`rlorca`, which does no I/O. Entry point: :func:`swarm.cli.main`
(the ``swarm`` command). Nothing happens at import.
"""

__version__ = "0.1.0"

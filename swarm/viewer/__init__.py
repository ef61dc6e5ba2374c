"""Foxglove: the run's 3D scene, events and numbers, in the log and live.

``scene.py`` builds the messages (pure, no ``foxglove`` import: every ``trajectory.mcap``
holds them); ``live.py`` serves a running run to Foxglove over its WebSocket protocol with
the optional ``foxglove-sdk`` package (``pip install 'swarm-rlorca[viewer]'``), imported
only by ``swarm watch --foxglove`` and ``swarm launch --foxglove``. docs/foxglove.md says
how to open either in Foxglove.
"""

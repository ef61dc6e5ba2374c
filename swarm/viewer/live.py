"""``--foxglove [HOST:]PORT``: a running run, served to Foxglove over its WebSocket protocol.

:class:`FoxgloveViewer` takes what a :class:`swarm.runtime.observer.RunFeed` (with
``ticks``) delivers, the same feed the dashboard reads, and logs it on three channels of a
``foxglove-sdk`` WebSocket server (docs/foxglove.md):

* ``/scene`` (``foxglove.SceneUpdate``): one per tick of the world, built by
  :class:`swarm.viewer.scene.SceneBuilder` as the log's ``/scene`` is;
* ``/metrics`` (``swarm.Metrics``): the dashboard's numbers, each time the world sends them;
* ``/log`` (``foxglove.Log``): one per event, and one when the run ends.

Log time is simulated time, as in ``trajectory.mcap``, so a live run and its file plot
alike. The module imports ``foxglove`` only inside :class:`FoxgloveViewer`: parsing the
option and importing this module stay light, and a run without ``--foxglove`` never loads
the SDK. The viewer only subscribes (through the feed) and serves; the run does not know it
is there.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any, TextIO

DEFAULT_HOST = "127.0.0.1"
FOXGLOVE_HELP = ("also serve the run live to Foxglove over its WebSocket protocol on "
                 f"[HOST:]PORT (HOST default {DEFAULT_HOST}; 0.0.0.0 for every interface; "
                 "PORT 0: a free one); needs pip install 'swarm-rlorca[viewer]' (docs/foxglove.md)")
INSTALL_HINT = "pip install 'swarm-rlorca[viewer]' (the foxglove-sdk package)"
CLOSE_GRACE = 0.3  # [s] of wall time between the last message and stopping the server
PENDING_TICKS = 1200  # ticks kept while the run's goals are not known yet (60 s simulated)


@dataclass(frozen=True)
class Address:
    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"


def foxglove_address(text: str) -> Address:
    """``[HOST:]PORT`` as an :class:`Address` (an argparse type: a bad one exits 2)."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535 or (sep and not host):
        raise argparse.ArgumentTypeError(
            f"expected [HOST:]PORT with PORT 0 to 65535 (e.g. 8765 or 0.0.0.0:8765), got {text!r}")
    return Address(host, number)


def add_foxglove_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--foxglove", type=foxglove_address, metavar="[HOST:]PORT", help=FOXGLOVE_HELP)


class FoxgloveViewer:
    """A Foxglove WebSocket server showing one run; :meth:`show` each feed update, then
    :meth:`close` (or use it as a context manager). ``who`` names the command in messages.

    Raises :class:`swarm.errors.RunError` when the SDK is missing or the address cannot be
    served."""

    def __init__(self, address: Address, who: str, stream: TextIO | None = None) -> None:
        from swarm.errors import RunError
        from swarm.viewer import scene

        try:
            import foxglove
        except ImportError:
            raise RunError(f"--foxglove needs the Foxglove SDK: {INSTALL_HINT}") from None
        self.stream = stream if stream is not None else sys.stderr
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=f"swarm ({who})", host=address.host,
                                                port=address.port, context=self.context)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise RunError(f"--foxglove {address}: cannot serve there ({exc}); pick another "
                           "port, or 0 for a free one") from None
        self.address = Address(address.host, self.server.port)

        def channel(topic: str, schema: dict[str, Any]) -> Any:
            return foxglove.Channel(topic, message_encoding="json", context=self.context,
                                    schema=foxglove.Schema(name=schema["title"], encoding="jsonschema",
                                                           data=scene.schema_bytes(schema)))

        self._scene = channel(scene.SCENE_TOPIC, scene.SCENE_SCHEMA)
        self._metrics = channel(scene.METRICS_TOPIC, scene.METRICS_SCHEMA)
        self._log = channel(scene.LOG_TOPIC, scene.LOG_SCHEMA)
        self._builder: Any = None  # scene.SceneBuilder, once a snapshot told the goals
        self._fleet_known = False  # the builder has each agent's model and radius
        self._pending: list[Any] = []  # ticks that came before it
        self._time = 0.0  # [s] simulated, the latest seen
        self.scenes = 0  # scene messages sent
        print(f"{who}: Foxglove: open a Foxglove WebSocket connection to "
              f"ws://{self.address} (docs/foxglove.md)", file=self.stream, flush=True)

    def show(self, update: Any) -> None:
        """Log what a :class:`swarm.runtime.observer.Update` holds."""
        from swarm.viewer.scene import log_message, metrics_message

        if update.snapshot is not None:
            fleet_known = "robots" in update.snapshot
            if self._builder is None or (fleet_known and not self._fleet_known):
                # (again once the world's configuration told each agent's model and radius)
                trails = None if self._builder is None else self._builder.trails
                self._builder = _builder_of_snapshot(update.snapshot, trails)
                self._fleet_known = fleet_known
            self._metrics.log(metrics_message(update.snapshot),
                              log_time=_ns(update.snapshot.get("sim_time", self._time)))
        ticks = self._pending + list(update.ticks)
        if self._builder is None:
            self._pending = ticks[-PENDING_TICKS:]
            ticks = []
        else:
            self._pending = []
        for tick in ticks:
            if len(tick.states) != self._builder.agents:
                continue  # not this run's shape: a message of another world
            self._time = tick.time
            self._scene.log(self._builder.update(tick.tick, tick.time, tick.states, tick.flags,
                                                 tick.safety), log_time=_ns(tick.time))
            self.scenes += 1
        for event in update.events:
            time = float(event.get("time", self._time))
            self._log.log(log_message(event, time), log_time=_ns(time))

    def end(self, summary: dict[str, Any]) -> None:
        """Say how the run ended, as a log line."""
        from swarm.status_view import result_line
        from swarm.viewer.scene import LOG_LEVELS

        time = float(summary.get("sim_time", self._time))
        sec, nsec = divmod(_ns(time), 1_000_000_000)
        try:
            text = f"run ended: {result_line(summary)}"
        except (KeyError, TypeError, ValueError):
            text = f"run ended: {summary.get('stop_reason')}"
        self._log.log({"timestamp": {"sec": sec, "nsec": nsec}, "level": LOG_LEVELS["info"],
                       "message": text, "name": "swarm.summary", "file": "", "line": 0},
                      log_time=_ns(time))

    def close(self) -> None:
        import time

        time.sleep(CLOSE_GRACE)  # the last messages are still on their way to the clients
        self.server.stop()

    def __enter__(self) -> FoxgloveViewer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_viewer(address: Address | None, who: str) -> FoxgloveViewer | None:
    """The viewer ``--foxglove`` asks for, or None without it."""
    return None if address is None else FoxgloveViewer(address, who)


def closing(viewer: FoxgloveViewer | None) -> Any:
    """``viewer`` as a context manager that closes it (nothing to do without one)."""
    import contextlib

    return contextlib.nullcontext() if viewer is None else viewer


def _builder_of_snapshot(snapshot: dict[str, Any], trails: Any = None) -> Any:
    """The scene of the run a metrics snapshot describes: goals from it, each agent's model
    and radius from its ``robots`` (the world's configuration, which the feed adds) or the
    one ``radius``, the obstacles the feed added; ``trails`` to keep."""
    import numpy as np

    from swarm.viewer.scene import SceneBuilder

    table = snapshot["agent_table"]
    goals = np.column_stack([table["goal_x"], table["goal_y"]])
    radii, models = snapshot.get("radius", 0.25), "bicycle"
    robots = snapshot.get("robots")
    if isinstance(robots, list) and len(robots) == len(goals):
        try:
            models, radii = [str(m) for m, _ in robots], [float(r) for _, r in robots]
        except (TypeError, ValueError):
            radii, models = snapshot.get("radius", 0.25), "bicycle"
    return SceneBuilder(goals, radii, models, snapshot.get("obstacles") or (), trails)


def _ns(time: float) -> int:
    return max(int(round(float(time) * 1e9)), 0)

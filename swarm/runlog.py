"""The run log ``trajectory.mcap``: every tick's states, actions and events.

The writer takes plain per-tick arrays, so the in-process simulator (``swarm eval``) and the
networked world write the same log. Channels (JSON messages, each with a JSON Schema, so
Foxglove and the ``mcap`` tools can show them; see docs/run-directory.md):

* ``/scenario``: one message at log time 0: starts, goals, radius and the run's parameters;
* ``/states``: one message per tick, arrays over the agents: x, y, heading, speed, vx, vy;
* ``/actions``: one message per tick: steer, accel (applied), combined_steer,
  combined_accel (before the safety layer), status (:class:`rlorca.safety.Status` codes);
* ``/events``: one message per event (contact, contact_end, arrival, stuck, unstuck,
  obstacle_contact, obstacle_contact_end);

and, for Foxglove (:mod:`swarm.viewer.scene`, the same messages the live viewer sends):

* ``/scene``: one ``foxglove.SceneUpdate`` per tick: every agent's footprint, heading,
  goal and trail, coloured by its condition (:mod:`swarm.conditions`);
* ``/log``: one ``foxglove.Log`` per event;
* ``/metrics``: the dashboard's numbers (``swarm.Metrics``), when the caller writes them;

and ``/decisions``: why every agent did what it did, one message per tick at the run's
``--diagnostics`` level (:mod:`swarm.diagnostics`; none with ``off``).

Log time is simulated time in nanoseconds (tick * dt). The file stays readable when the
writer dies before :meth:`RunLogWriter.close`: the chunk in progress is closed and the file
flushed every ``flush_interval`` seconds of log time, so a killed run loses at most that
much; :func:`read_run_log` reads a finished file through its index and a truncated one
record by record, up to the last whole chunk.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Iterator, Mapping

import numpy as np

from swarm.diagnostics import DECISIONS_SCHEMA, TOPIC_DECISIONS
from swarm.viewer.scene import (
    LOG_SCHEMA, LOG_TOPIC, METRICS_SCHEMA, METRICS_TOPIC, SAFETY_NAMES, SCENE_SCHEMA, SCENE_TOPIC,
    log_message, metrics_message, scene_of_scenario,
)

LOG_FILE = "trajectory.mcap"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
TOPIC_SCENARIO, TOPIC_STATES, TOPIC_ACTIONS, TOPIC_EVENTS = (
    "/scenario", "/states", "/actions", "/events")
TOPIC_SCENE, TOPIC_LOG, TOPIC_METRICS = SCENE_TOPIC, LOG_TOPIC, METRICS_TOPIC
EVENT_KINDS = ("contact", "contact_end", "arrival", "stuck", "unstuck", "obstacle_contact",
               "obstacle_contact_end", "agent_joined", "agent_died", "agent_braking", "fault")
"""The first seven come from :class:`rlorca.metrics.RunMetrics`; the rest from the networked
world (:mod:`swarm.runtime.world`): an agent process appeared or vanished, a vehicle brakes
because its agent's actions stopped arriving, a fault was injected."""
STATUS_NAMES = SAFETY_NAMES
"""Names of the safety status codes (:class:`rlorca.safety.Status`), by code."""

_SIM_TIME = {"type": "number", "description": "[s] simulated time"}
_TICK = {"type": "integer", "minimum": 0, "description": "tick index (1 for the first step)"}


def _per_agent(description: str, item_type: str = "number") -> dict[str, Any]:
    return {"type": "array", "items": {"type": [item_type, "null"]},
            "description": f"{description}, one per agent (null if not finite)"}


def _schema(title: str, description: str, properties: dict[str, Any],
            optional: tuple[str, ...] = ()) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": [name for name in properties if name not in optional],
    }


SCHEMAS: dict[str, dict[str, Any]] = {
    TOPIC_SCENARIO: _schema("swarm.Scenario", "The run's setup, written once at time 0.", {
        "run_id": {"type": "string"},
        "scenario": {"type": "string"},
        "method": {"type": "string"},
        "agents": {"type": "integer"},
        "seed": {"type": "integer"},
        "dt": {"type": "number", "description": "[s] simulated time per tick"},
        "radius": {"type": "number", "description": "[m] the largest agent disc radius"},
        "radii": {"type": "array", "items": {"type": "number"}, "description": "[m] each agent's disc radius"},
        "dynamics": {"type": "array", "items": {"type": "string"},
                     "description": "each agent's robot model: bicycle, unicycle or double-integrator"},
        "max_time": {"type": "number", "description": "[s] simulated time limit"},
        "starts": {"type": "array", "items": {"type": "array", "items": {"type": "number"}},
                   "description": "[x m, y m, heading rad, speed m/s] per agent"},
        "goals": {"type": "array", "items": {"type": "array", "items": {"type": "number"}},
                  "description": "[x m, y m] per agent"},
        "obstacles": {"type": "array",
                      "items": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
                      "description": "static polygons, each its [x m, y m] vertices counter-clockwise"},
        "params": {"type": "object", "description": "everything else the run was set up with"},
    }, optional=("obstacles", "radii", "dynamics")),
    TOPIC_STATES: _schema("swarm.States", "Every agent's state after a tick.", {
        "tick": _TICK, "time": _SIM_TIME,
        "x": _per_agent("[m]"), "y": _per_agent("[m]"),
        "heading": _per_agent("[rad]"), "speed": _per_agent("[m/s]"),
        "vx": _per_agent("[m/s] mean velocity over the tick"),
        "vy": _per_agent("[m/s] mean velocity over the tick"),
    }),
    TOPIC_ACTIONS: _schema("swarm.Actions", "Every agent's action during a tick.", {
        "tick": _TICK, "time": _SIM_TIME,
        "steer": _per_agent("[rad] applied steering"),
        "accel": _per_agent("[m/s^2] applied acceleration"),
        "combined_steer": _per_agent("[rad] steering before the safety layer"),
        "combined_accel": _per_agent("[m/s^2] acceleration before the safety layer"),
        "status": _per_agent("safety status code: " + ", ".join(
            f"{i} {name}" for i, name in enumerate(STATUS_NAMES)), "integer"),
        "backing": _per_agent("1 while the agent backs off (rlorca.recovery), else 0", "integer"),
    }),
    TOPIC_EVENTS: _schema("swarm.Event", "Something that happened at a tick.", {
        "tick": _TICK, "time": _SIM_TIME,
        "kind": {"type": "string", "enum": list(EVENT_KINDS)},
        "agents": {"type": "array", "items": {"type": "integer"},
                   "description": "the agent, or the pair in contact"},
        "value": {"type": ["number", "null"],
                  "description": "contact: clearance [m]; arrival: time [s]; stuck/unstuck: "
                                 "distance to goal [m]"},
        "detail": {"type": ["string", "null"], "description": "runtime events: what happened"},
        "obstacle": {"type": "integer", "description": "obstacle contacts: the polygon's index"},
    }, optional=("detail", "obstacle")),
}
SCHEMAS.update({TOPIC_SCENE: SCENE_SCHEMA, TOPIC_LOG: LOG_SCHEMA, TOPIC_METRICS: METRICS_SCHEMA,
                TOPIC_DECISIONS: DECISIONS_SCHEMA})
SCENARIO_REQUIRED = tuple(SCHEMAS[TOPIC_SCENARIO]["required"])


@dataclass(frozen=True)
class FlushPolicy:
    """How often the writer makes the file readable up to the present."""

    flush_interval: float = 1.0
    """[s] of log (simulated) time between flushes: a killed run loses at most this much."""
    chunk_size: int = 256 * 1024
    """[bytes] a chunk this large is closed whatever the time."""

    def __post_init__(self) -> None:
        if not self.flush_interval > 0:
            raise ValueError(f"FlushPolicy.flush_interval must be positive, got {self.flush_interval!r}")
        if not self.chunk_size > 0:
            raise ValueError(f"FlushPolicy.chunk_size must be positive, got {self.chunk_size!r}")


def _ns(time: float) -> int:
    """[ns] log time for ``time`` [s]."""
    return int(round(time * 1e9))


def _numbers(values: np.ndarray) -> list[float | None]:
    """A JSON-safe list: non-finite numbers become null."""
    return [v if math.isfinite(v) else None for v in np.asarray(values, dtype=float).tolist()]


def _dumps(message: Mapping[str, Any]) -> bytes:
    return json.dumps(message, allow_nan=False, separators=(",", ":")).encode()


class RunLogWriter:
    """Writes ``trajectory.mcap``; use as a context manager or call :meth:`close`.

    ``scenario`` is the ``/scenario`` message: a plain dict with at least the keys of
    :data:`SCENARIO_REQUIRED` (``starts (N, 4)``, ``goals (N, 2)``, ``radius`` [m], ...).
    """

    def __init__(self, path: str | Path, scenario: Mapping[str, Any],
                 flush: FlushPolicy = FlushPolicy()) -> None:
        from mcap.writer import CompressionType, Writer

        missing = [key for key in SCENARIO_REQUIRED if key not in scenario]
        if missing:
            raise ValueError(f"the scenario message lacks {missing}")
        self.path = Path(path)
        self.flush_policy = flush
        self._file: BinaryIO = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=flush.chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="swarm")
        self._channels: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            schema_id = self._writer.register_schema(
                name=schema["title"], encoding=SCHEMA_ENCODING, data=_dumps(schema))
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id)
        self.scene = scene_of_scenario(scenario)
        self._add(TOPIC_SCENARIO, 0.0, dict(scenario), 0)
        self._flush()
        self._last_flush = 0.0
        self.ticks = 0
        self.closed = False

    def _add(self, topic: str, time: float, message: Mapping[str, Any] | bytes, sequence: int) -> None:
        ns = _ns(time)
        data = message if isinstance(message, bytes) else _dumps(message)
        self._writer.add_message(self._channels[topic], log_time=ns, publish_time=ns,
                                 data=data, sequence=sequence)

    def _flush(self) -> None:
        """Close the chunk in progress and push everything to the operating system."""
        if hasattr(self._writer, "flush"):  # mcap >= 1.2
            self._writer.flush()
        self._file.flush()

    def write_tick(
        self,
        tick: int,
        time: float,
        states: np.ndarray,
        velocities: np.ndarray,
        actions: np.ndarray,
        combined: np.ndarray,
        status: np.ndarray,
        events: Iterable[Any] = (),
        backing: np.ndarray | None = None,
        flags: np.ndarray | None = None,
    ) -> None:
        """Log tick ``tick`` ending at ``time`` [s]: ``states (N, 4)`` after it,
        ``velocities (N, 2)`` [m/s], ``actions, combined (N, 2)`` [rad, m/s^2],
        ``status (N,)`` codes, its events (dicts, or objects with ``to_dict()``), which
        agents were backing off, ``backing (N,)`` (none when omitted), and every agent's
        condition after it, ``flags (N,)`` (:func:`swarm.conditions.agent_flags`; when
        omitted the scene shows everyone driving)."""

        states = np.asarray(states, dtype=float)
        velocities = np.asarray(velocities, dtype=float)
        actions = np.asarray(actions, dtype=float)
        combined = np.asarray(combined, dtype=float)
        self._add(TOPIC_STATES, time, {
            "tick": int(tick), "time": float(time),
            "x": _numbers(states[:, 0]), "y": _numbers(states[:, 1]),
            "heading": _numbers(states[:, 2]), "speed": _numbers(states[:, 3]),
            "vx": _numbers(velocities[:, 0]), "vy": _numbers(velocities[:, 1]),
        }, tick)
        self._add(TOPIC_ACTIONS, time, {
            "tick": int(tick), "time": float(time),
            "steer": _numbers(actions[:, 0]), "accel": _numbers(actions[:, 1]),
            "combined_steer": _numbers(combined[:, 0]),
            "combined_accel": _numbers(combined[:, 1]),
            "status": [int(s) for s in np.asarray(status).tolist()],
            "backing": ([0] * len(actions) if backing is None
                        else [int(bool(b)) for b in np.asarray(backing).tolist()]),
        }, tick)
        self._add(TOPIC_SCENE, time, self.scene.update(tick, time, states, flags, status), tick)
        for event in events:
            record = event.to_dict() if hasattr(event, "to_dict") else dict(event)
            record["tick"], record["time"] = int(tick), float(time)
            self._add(TOPIC_EVENTS, time, record, tick)
            self._add(TOPIC_LOG, time, log_message(record, time), tick)
        self.ticks += 1
        if time - self._last_flush >= self.flush_policy.flush_interval - 1e-9:
            self._flush()
            self._last_flush = time

    def write_metrics(self, tick: int, time: float, snapshot: Mapping[str, Any]) -> None:
        """Log the dashboard's numbers of ``snapshot`` (:func:`swarm.viewer.scene.metrics_message`)
        at ``time`` [s], after tick ``tick``."""
        self._add(TOPIC_METRICS, time, metrics_message(snapshot), tick)

    def write_decisions(self, message: Mapping[str, Any]) -> None:
        """Log a ``/decisions`` message (:func:`swarm.diagnostics.decisions_message`)."""
        self._add(TOPIC_DECISIONS, message["time"], message, message["tick"])

    def close(self) -> None:
        """Write the index and the footer; the file is then complete."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._file.flush()
        finally:
            self._file.close()

    def __enter__(self) -> "RunLogWriter":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


# -- reading -------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunLog:
    """A run log as arrays; T ticks, N agents. ``complete`` is False for a truncated file."""

    scenario: dict[str, Any]
    ticks: np.ndarray  #: (T,) tick indices
    times: np.ndarray  #: (T,) [s]
    states: np.ndarray  #: (T, N, 4) [m, m, rad, m/s] after each tick
    velocities: np.ndarray  #: (T, N, 2) [m/s]
    actions: np.ndarray  #: (T, N, 2) applied [rad, m/s^2]
    combined: np.ndarray  #: (T, N, 2) before the safety layer [rad, m/s^2]
    status: np.ndarray  #: (T, N) safety status codes
    events: list[dict[str, Any]] = field(default_factory=list)
    backing: np.ndarray | None = None  #: (T, N) bool, agents backing off (None in older logs)
    complete: bool = True

    @property
    def starts(self) -> np.ndarray:
        """(N, 4) initial states."""
        return np.asarray(self.scenario["starts"], dtype=float)

    @property
    def goals(self) -> np.ndarray:
        """(N, 2) [m]."""
        return np.asarray(self.scenario["goals"], dtype=float)

    @property
    def radius(self) -> float:
        """[m] the largest agent disc radius (every agent's, in a fleet of one radius)."""
        return float(self.scenario["radius"])

    @property
    def radii(self) -> np.ndarray:
        """(N,) [m] each agent's disc radius (older logs: ``radius`` for all)."""
        radii = self.scenario.get("radii")
        return np.full(self.agents, self.radius) if radii is None else np.asarray(radii, dtype=float)

    @property
    def dynamics(self) -> list[str]:
        """Each agent's robot model (older logs: all bicycles)."""
        return list(self.scenario.get("dynamics") or ["bicycle"] * self.agents)

    @property
    def obstacles(self) -> list[np.ndarray]:
        """The static polygons, each ``(V, 2)`` [m] counter-clockwise (none in older logs)."""
        return [np.asarray(p, dtype=float) for p in self.scenario.get("obstacles", [])]

    @property
    def agents(self) -> int:
        return len(self.starts)


def _indexed_messages(f: BinaryIO) -> list[tuple[str, bytes]]:
    from mcap.reader import make_reader

    reader = make_reader(f)
    return [(channel.topic, message.data)
            for _, channel, message in reader.iter_messages(log_time_order=False)]


def _streamed_messages(f: BinaryIO) -> Iterator[tuple[str, bytes]]:
    """Every message of the whole chunks written so far, in file order."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics: dict[int, str] = {}
    records = StreamReader(f).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception:  # noqa: BLE001 - the file ends mid-record: what came before stands
            return
        if isinstance(record, Channel):
            topics[record.id] = record.topic
        elif isinstance(record, Message) and record.channel_id in topics:
            yield topics[record.channel_id], record.data


def read_run_log(path: str | Path) -> RunLog:
    """Read ``trajectory.mcap`` (or the run directory holding it) into arrays.

    A complete file is read through its index (``mcap.reader.make_reader``); a file whose
    writer died before finishing it is read record by record up to its last whole chunk
    (``complete`` is then False). Ticks are kept up to the last one whose states and
    actions were both written. Raises ValueError when the file holds no run log.
    """
    path = Path(path)
    if path.is_dir():
        path = path / LOG_FILE
    with open(path, "rb") as f:
        try:
            raw, complete = _indexed_messages(f), True
        except Exception:  # noqa: BLE001 - a truncated file trips the indexed reader anywhere
            f.seek(0)
            raw, complete = list(_streamed_messages(f)), False
    scenario = None
    states: dict[int, dict] = {}
    actions: dict[int, dict] = {}
    events: list[dict[str, Any]] = []
    for topic, data in raw:
        message = json.loads(data)
        if topic == TOPIC_SCENARIO:
            scenario = message
        elif topic == TOPIC_STATES:
            states[message["tick"]] = message
        elif topic == TOPIC_ACTIONS:
            actions[message["tick"]] = message
        elif topic == TOPIC_EVENTS:
            events.append(message)
    if scenario is None:
        raise ValueError(f"{path} holds no {TOPIC_SCENARIO} message: not a swarm run log, "
                         "or cut off before its first flush")
    n = len(scenario["starts"])
    ticks = []
    for tick in sorted(states):
        if tick not in actions:
            break
        ticks.append(tick)
    last = ticks[-1] if ticks else 0
    events = sorted((e for e in events if e["tick"] <= last), key=lambda e: e["tick"])

    def column(messages: dict[int, dict], *keys: str) -> np.ndarray:
        if not ticks:
            return np.zeros((0, n, len(keys)))
        return np.array([[messages[t][k] for k in keys] for t in ticks], dtype=float
                        ).transpose(0, 2, 1)

    return RunLog(
        scenario=scenario,
        ticks=np.array(ticks, dtype=int),
        times=np.array([states[t]["time"] for t in ticks], dtype=float),
        states=column(states, "x", "y", "heading", "speed"),
        velocities=column(states, "vx", "vy"),
        actions=column(actions, "steer", "accel"),
        combined=column(actions, "combined_steer", "combined_accel"),
        status=(np.array([actions[t]["status"] for t in ticks], dtype=int) if ticks
                else np.zeros((0, n), dtype=int)),
        events=events,
        complete=complete,
        backing=(np.array([actions[t].get("backing", [0] * n) for t in ticks], dtype=bool) if ticks
                 else np.zeros((0, n), dtype=bool)),
    )

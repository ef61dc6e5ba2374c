"""A run as Foxglove sees it: the 3D scene, the events as log lines, the numbers to plot.

Pure functions and small state, no I/O and no ``foxglove`` import: the log writer
(:mod:`swarm.runlog`, a ``/scene`` channel in every ``trajectory.mcap``) and the live
viewer (:mod:`swarm.viewer.live`) build the very same messages here. Every message is JSON
in Foxglove's JSON encoding of its schemas (times as ``{sec, nsec}``, enums as integers,
colours as ``r, g, b, a`` in [0, 1]), published with the JSON Schema of this module under
Foxglove's schema name, so Foxglove's 3D and Log panels draw them with no setup.

The scene of a tick (:class:`SceneBuilder`): one entity ``agent-<i>`` per agent, in frame
``world`` (metres, z up), holding

* its footprint: a flat disc of the agent's radius, coloured by its condition
  (:data:`COLOURS`, :func:`swarm.conditions.condition_of`);
* its heading: an arrow from the centre, one and a half radii long;
* its goal: a translucent disc of the same radius in the same colour;
* its trail: the positions of the last :attr:`Trails.length` sampled ticks (one every
  :attr:`Trails.every`), as a line;
* its id as a label, and as metadata its condition, speed, safety status and robot model;

and an entity ``obstacles`` when the run has any (each polygon as a closed line).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from rlorca.safety import Status

from swarm.conditions import CONDITIONS, condition_of

FRAME = "world"
SCENE_TOPIC, LOG_TOPIC, METRICS_TOPIC = "/scene", "/log", "/metrics"
SCENE_SCHEMA_NAME, LOG_SCHEMA_NAME, METRICS_SCHEMA_NAME = (
    "foxglove.SceneUpdate", "foxglove.Log", "swarm.Metrics")

COLOURS: dict[str, tuple[float, float, float]] = {
    "in contact": (0.90, 0.10, 0.10),  # red
    "dead": (0.40, 0.40, 0.40),  # grey
    "braking": (1.00, 0.55, 0.00),  # orange
    "backing off": (0.60, 0.30, 0.85),  # purple
    "stuck": (0.85, 0.75, 0.10),  # yellow
    "arrived": (0.15, 0.65, 0.30),  # green
    "waiting": (0.70, 0.70, 0.70),  # light grey
    "driving": (0.20, 0.45, 0.90),  # blue
}
"""[r, g, b] of each condition of :data:`swarm.conditions.CONDITIONS`."""
assert set(COLOURS) == set(CONDITIONS)

FOOTPRINT_HEIGHT = 0.10  # [m] thickness of the footprint disc
GOAL_HEIGHT = 0.02  # [m]
ARROW_LENGTH = 1.5  # [radii] the heading arrow
TRAIL_THICKNESS = 0.04  # [m]
SAFETY_NAMES = tuple(s.name.lower() for s in sorted(Status))
"""Names of the safety status codes (:class:`rlorca.safety.Status`), as in swarm.runlog."""

# -- JSON Schemas: Foxglove's JSON encoding of its message types, and swarm's metrics --------
_NUMBER = {"type": "number"}
_TIME = {"type": "object", "description": "[s] sec and [ns] nsec",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
         "required": ["sec", "nsec"]}
_VECTOR3 = {"type": "object", "properties": {k: _NUMBER for k in "xyz"}, "required": list("xyz")}
_QUATERNION = {"type": "object", "properties": {k: _NUMBER for k in "xyzw"},
               "required": list("xyzw")}
_POSE = {"type": "object", "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
         "required": ["position", "orientation"]}
_COLOR = {"type": "object", "properties": {k: {"type": "number", "minimum": 0, "maximum": 1}
                                           for k in "rgba"}, "required": list("rgba")}


def _object(properties: dict[str, Any], title: str | None = None) -> dict[str, Any]:
    out = {"type": "object", "properties": properties, "required": list(properties)}
    if title is not None:
        out = {"title": title, **out}
    return out


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


_ARROW = _object({"pose": _POSE, "shaft_length": _NUMBER, "shaft_diameter": _NUMBER,
                  "head_length": _NUMBER, "head_diameter": _NUMBER, "color": _COLOR})
_SIZED = _object({"pose": _POSE, "size": _VECTOR3, "color": _COLOR})  # cube, sphere
_CYLINDER = _object({"pose": _POSE, "size": _VECTOR3, "bottom_scale": _NUMBER,
                     "top_scale": _NUMBER, "color": _COLOR})
_LINE = _object({"type": {"type": "integer", "enum": [0, 1, 2],
                          "description": "0 line strip, 1 line loop, 2 line list"},
                 "pose": _POSE, "thickness": _NUMBER, "scale_invariant": {"type": "boolean"},
                 "points": _array(_VECTOR3), "color": _COLOR, "colors": _array(_COLOR),
                 "indices": _array({"type": "integer", "minimum": 0})})
_TRIANGLES = _object({"pose": _POSE, "points": _array(_VECTOR3), "color": _COLOR,
                      "colors": _array(_COLOR), "indices": _array({"type": "integer", "minimum": 0})})
_TEXT = _object({"pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _NUMBER,
                 "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}})
_MODEL = _object({"pose": _POSE, "scale": _VECTOR3, "color": _COLOR,
                  "override_color": {"type": "boolean"}, "url": {"type": "string"},
                  "media_type": {"type": "string"},
                  "data": {"type": "string", "contentEncoding": "base64"}})
_ENTITY = _object({
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": _TIME, "frame_locked": {"type": "boolean"},
    "metadata": _array(_object({"key": {"type": "string"}, "value": {"type": "string"}})),
    "arrows": _array(_ARROW), "cubes": _array(_SIZED), "spheres": _array(_SIZED),
    "cylinders": _array(_CYLINDER), "lines": _array(_LINE), "triangles": _array(_TRIANGLES),
    "texts": _array(_TEXT), "models": _array(_MODEL),
})
SCENE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    **_object({
        "deletions": _array(_object({"timestamp": _TIME,
                                     "type": {"type": "integer", "enum": [0, 1],
                                              "description": "0 matching id, 1 all"},
                                     "id": {"type": "string"}})),
        "entities": _array(_ENTITY),
    }, SCENE_SCHEMA_NAME),
    "description": "An update to the entities displayed in a 3D scene (Foxglove's "
                   "SceneUpdate, JSON encoding); swarm sends every agent every tick",
}
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LOG_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    **_object({"timestamp": _TIME,
               "level": {"type": "integer", "enum": [0, *LOG_LEVELS.values()],
                         "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
               "message": {"type": "string"}, "name": {"type": "string"},
               "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}},
              LOG_SCHEMA_NAME),
    "description": "A log message (Foxglove's Log, JSON encoding): one per run event",
}
_COUNT = {"type": ["integer", "null"], "minimum": 0}
METRICS_FIELDS: dict[str, dict[str, Any]] = {
    "tick": {"type": "integer", "minimum": 0}, "time": {"type": "number", "description": "[s] simulated"},
    "arrived": _COUNT, "collisions": _COUNT, "in_contact": _COUNT, "stuck": _COUNT,
    "min_clearance": {"type": ["number", "null"], "description": "[m] smallest so far"},
    "live": _COUNT, "braking": _COUNT, "dead": _COUNT,
    "deadline_misses": _COUNT, "invalid_messages": _COUNT, "drops_injected": _COUNT,
    "latency_p50_ms": {"type": ["number", "null"], "description": "[ms] recent window"},
    "latency_p99_ms": {"type": ["number", "null"], "description": "[ms] recent window"},
    "real_time_factor": {"type": ["number", "null"], "description": "simulated / wall time"},
}
METRICS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    **_object(METRICS_FIELDS, METRICS_SCHEMA_NAME),
    "description": "The dashboard's numbers, to plot (null: not measured in this run, "
                   "e.g. the network figures of swarm eval)",
}


def schema_bytes(schema: Mapping[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()


def _time_json(time: float) -> str:
    ns = max(int(round(time * 1e9)), 0)
    return '{"sec":%d,"nsec":%d}' % divmod(ns, 1_000_000_000)


def _colour_json(rgb: Sequence[float], alpha: float) -> str:
    return '{"r":%.3g,"g":%.3g,"b":%.3g,"a":%.3g}' % (*rgb, alpha)


_IDENTITY = '{"position":{"x":0,"y":0,"z":0},"orientation":{"x":0,"y":0,"z":0,"w":1}}'
_BODY = {name: _colour_json(rgb, 0.85) for name, rgb in COLOURS.items()}
_GOAL = {name: _colour_json(rgb, 0.25) for name, rgb in COLOURS.items()}
_DARK = _colour_json((0.1, 0.1, 0.1), 1.0)
_WHITE = _colour_json((1.0, 1.0, 1.0), 1.0)
_TRAIL = {name: _colour_json(rgb, 0.6) for name, rgb in COLOURS.items()}

# One agent's entity. The parts fixed for the run (@NAME@: its id, radius, goal, model) are
# filled once per agent (SceneBuilder._templates); the rest with % every tick, from a tuple:
# time, condition, speed, safety, x, y, qz, qw, body colour, x, y, goal colour, trail points,
# trail colour, x, y. This is the hot path of the world's log, so no dicts and no json.dumps.
_AGENT = (
    '{"timestamp":%s,"frame_id":"' + FRAME + '","id":"agent-@ID@",'
    '"lifetime":{"sec":0,"nsec":0},"frame_locked":false,'
    '"metadata":[{"key":"condition","value":"%s"},{"key":"speed","value":"%.2f m/s"},'
    '{"key":"safety","value":"%s"},{"key":"model","value":"@MODEL@"}],'
    '"arrows":[{"pose":{"position":{"x":%.3f,"y":%.3f,"z":@ARROW_Z@},'
    '"orientation":{"x":0,"y":0,"z":%.5f,"w":%.5f}},@ARROW@,"color":' + _DARK + '}],'
    '"cubes":[],"spheres":[],'
    '"cylinders":[{"pose":{"position":{"x":%.3f,"y":%.3f,"z":@BODY_Z@},'
    '"orientation":{"x":0,"y":0,"z":0,"w":1}},"size":{"x":@D@,"y":@D@,"z":@BODY_H@},'
    '"bottom_scale":1,"top_scale":1,"color":%s},'
    '{"pose":{"position":{"x":@GX@,"y":@GY@,"z":@GOAL_Z@},'
    '"orientation":{"x":0,"y":0,"z":0,"w":1}},"size":{"x":@D@,"y":@D@,"z":@GOAL_H@},'
    '"bottom_scale":1,"top_scale":1,"color":%s}],'
    '"lines":[{"type":0,"pose":' + _IDENTITY + ',"thickness":@TRAIL_T@,"scale_invariant":false,'
    '"points":[%s],"color":%s,"colors":[],"indices":[]}],'
    '"triangles":[],'
    '"texts":[{"pose":{"position":{"x":%.3f,"y":%.3f,"z":@TEXT_Z@},'
    '"orientation":{"x":0,"y":0,"z":0,"w":1}},"billboard":true,"font_size":12,'
    '"scale_invariant":true,"color":' + _WHITE + ',"text":"@ID@"}],'
    '"models":[]}'
)


def _agent_template(i: int, radius: float, goal: Sequence[float], model: str) -> str:
    """:data:`_AGENT` with agent ``i``'s fixed parts filled in."""
    fixed = {
        "ID": str(i), "MODEL": _json_text(model), "D": "%.3f" % (2 * radius),
        "ARROW_Z": "%.3f" % (FOOTPRINT_HEIGHT + 0.01), "BODY_Z": "%.3f" % (FOOTPRINT_HEIGHT / 2),
        "BODY_H": "%.3f" % FOOTPRINT_HEIGHT, "GOAL_Z": "%.3f" % (GOAL_HEIGHT / 2),
        "GOAL_H": "%.3f" % GOAL_HEIGHT, "TEXT_Z": "%.3f" % (FOOTPRINT_HEIGHT + 0.3),
        "TRAIL_T": "%.3f" % TRAIL_THICKNESS, "GX": "%.3f" % goal[0], "GY": "%.3f" % goal[1],
        "ARROW": '"shaft_length":%.3f,"shaft_diameter":%.3f,"head_length":%.3f,"head_diameter":%.3f'
                 % (0.7 * ARROW_LENGTH * radius, 0.25 * radius, 0.3 * ARROW_LENGTH * radius,
                    0.5 * radius),
    }
    out = _AGENT
    for name, value in fixed.items():
        out = out.replace(f"@{name}@", value)
    return out


class Trails:
    """The recent positions of every agent: those of ticks that are multiples of ``every``,
    the last ``length`` of them. The ticks kept depend on the tick numbers only, so a viewer
    that joins late draws the same trail as the log once it has seen ``length`` samples."""

    def __init__(self, n: int, length: int = 12, every: int = 5) -> None:
        if length < 1 or every < 1:
            raise ValueError(f"Trails needs length and every of 1 or more, got {length}, {every}")
        self.length, self.every = length, every
        self._points = np.zeros((length, n, 2))
        self._count = 0  # samples taken
        self._last: int | None = None

    def add(self, tick: int, positions: np.ndarray) -> bool:
        """Take ``positions (N, 2)`` [m] of ``tick`` if it is a sampled tick; whether it was."""
        if tick % self.every or tick == self._last:
            return False
        self._last = tick
        self._points[self._count % self.length] = positions
        self._count += 1
        return True

    def points(self) -> np.ndarray:
        """``(K, N, 2)`` the kept positions, oldest first (K <= length)."""
        k = min(self._count, self.length)
        start = self._count - k
        order = [(start + j) % self.length for j in range(k)]
        return self._points[order]


class SceneBuilder:
    """The ``/scene`` message of each tick of one run.

    ``goals (N, 2)`` [m]; ``radii`` [m] one per agent (or one for all); ``models`` the robot
    model of each agent (or one for all; only shown as metadata for now: every model's
    footprint is its disc); ``obstacles`` closed polygons, each ``(V, 2)`` [m] (or a
    :class:`rlorca.obstacles.Polygon`).
    """

    def __init__(self, goals: np.ndarray, radii: float | Sequence[float] = 0.25,
                 models: str | Sequence[str] = "bicycle",
                 obstacles: Sequence[np.ndarray] = (), trails: Trails | None = None) -> None:
        self.goals = np.asarray(goals, dtype=float).reshape(-1, 2)
        n = len(self.goals)
        self.radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
        self.models = [models] * n if isinstance(models, str) else list(models)
        if len(self.models) != n:
            raise ValueError(f"SceneBuilder: {len(self.models)} models for {n} agents")
        self.obstacles = [np.asarray(getattr(p, "vertices", p), dtype=float).reshape(-1, 2)
                          for p in obstacles]  # arrays, or rlorca.obstacles.Polygon
        self.trails = Trails(n) if trails is None else trails
        self._obstacles_json = self._obstacle_entity_body() if self.obstacles else None
        self._trail_json = [""] * n  # each agent's kept trail points, each followed by a comma
        self._templates = [_agent_template(i, self.radii[i], self.goals[i], self.models[i])
                           for i in range(n)]

    @property
    def agents(self) -> int:
        return len(self.goals)

    def update(self, tick: int, time: float, states: np.ndarray, flags: np.ndarray | None = None,
               safety: np.ndarray | None = None) -> bytes:
        """The SceneUpdate (JSON bytes) of ``tick`` at ``time`` [s]: ``states (N, 4)``
        [x m, y m, heading rad, speed m/s] after it, ``flags (N,)``
        (:class:`swarm.conditions.Flag`; none: all driving), ``safety (N,)`` status codes."""
        states = np.asarray(states, dtype=float)
        n = self.agents
        flags = np.zeros(n, dtype=np.uint8) if flags is None else np.asarray(flags)
        safety = None if safety is None else np.asarray(safety)
        if self.trails.add(tick, states[:, :2]):
            self._trail_json = _trail_points(self.trails.points())
        stamp = _time_json(time)
        entities = []
        conditions = [_CONDITION_OF[f & 0xFF] for f in flags.tolist()]
        codes = [-1] * n if safety is None else safety.tolist()
        for i, (x, y, heading, speed) in enumerate(states.tolist()):
            if not (math.isfinite(x) and math.isfinite(y)):
                continue  # nothing to draw where a vehicle has no position
            heading = heading if math.isfinite(heading) else 0.0
            condition, code = conditions[i], codes[i]
            entities.append(self._templates[i] % (
                stamp, condition, speed if math.isfinite(speed) else 0.0,
                SAFETY_NAMES[code] if 0 <= code < len(SAFETY_NAMES) else "unknown",
                x, y, math.sin(heading / 2), math.cos(heading / 2),
                x, y, _BODY[condition], _GOAL[condition],
                self._trail_json[i] + _POINT % (x, y), _TRAIL[condition], x, y))
        if self._obstacles_json is not None:
            entities.append('{"timestamp":%s,%s' % (stamp, self._obstacles_json))
        return ('{"deletions":[],"entities":[' + ",".join(entities) + "]}").encode()

    def _obstacle_entity_body(self) -> str:
        """The obstacles' entity without its timestamp: one closed grey line per polygon."""
        colour = {"r": 0.25, "g": 0.25, "b": 0.25, "a": 1.0}
        identity = json.loads(_IDENTITY)
        lines = [{"type": 1, "pose": identity, "thickness": 0.06, "scale_invariant": False,
                  "points": [{"x": round(float(px), 4), "y": round(float(py), 4), "z": 0}
                             for px, py in polygon],
                  "color": colour, "colors": [], "indices": []} for polygon in self.obstacles]
        body = {"frame_id": FRAME, "id": "obstacles", "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [],
                "cylinders": [], "lines": lines, "triangles": [], "texts": [], "models": []}
        return json.dumps(body, separators=(",", ":"))[1:]


_CONDITION_OF = [condition_of(f) for f in range(256)]  # by flags byte, a table for speed
_POINT = '{"x":%.3f,"y":%.3f,"z":0}'


def _trail_points(points: np.ndarray) -> list[str]:
    """For each agent, the JSON points of its trail ``points (K, N, 2)``, each followed by
    a comma (the agent's present position closes the line); non-finite points left out."""
    out = []
    for i in range(points.shape[1]):
        out.append("".join(_POINT % (px, py) + "," for px, py in points[:, i].tolist()
                           if math.isfinite(px) and math.isfinite(py)))
    return out


def scene_of_scenario(scenario: Mapping[str, Any]) -> SceneBuilder:
    """The scene of a run from its ``/scenario`` message (swarm.runlog): ``goals``, and the
    radius (``radii``, one per agent, or ``radius``), robot model (``models``, or
    ``dynamics``: one for all or one per agent; default bicycle) and ``obstacles`` (each a
    list of vertices, or an object with ``vertices``) where it has them."""
    radii = scenario.get("radii", scenario.get("radius", 0.25))
    models = scenario.get("models", scenario.get("dynamics", "bicycle"))
    obstacles = [o["vertices"] if isinstance(o, Mapping) else o
                 for o in scenario.get("obstacles") or ()]
    return SceneBuilder(np.asarray(scenario["goals"], dtype=float), radii, models, obstacles)


def _json_text(text: str) -> str:
    """``text`` as the inside of a JSON string."""
    return json.dumps(str(text))[1:-1]


# -- events as log lines --------------------------------------------------------------------
_EVENT_LEVELS = {"contact": "warning", "contact_end": "info", "obstacle_contact": "warning",
                 "obstacle_contact_end": "info", "arrival": "info", "stuck": "warning",
                 "unstuck": "info", "agent_joined": "info", "agent_died": "error",
                 "agent_braking": "warning", "fault": "warning"}


def event_text(event: Mapping[str, Any]) -> str:
    """One line saying what a run event (docs/run-directory.md, ``/events``) was."""
    kind, agents, value = event.get("kind"), list(event.get("agents") or []), event.get("value")
    who = (f"agents {agents[0]} and {agents[1]}" if len(agents) == 2
           else f"agent {agents[0]}" if len(agents) == 1
           else f"agents {', '.join(map(str, agents))}" if agents else "the run")
    if kind == "contact":
        text = f"contact: {who} touch" + (f" (clearance {value:+.3f} m)" if value is not None else "")
    elif kind == "contact_end":
        text = f"contact ended: {who} apart"
    elif kind in ("obstacle_contact", "obstacle_contact_end"):
        what = f"obstacle {event['obstacle']}" if event.get("obstacle") is not None else "an obstacle"
        text = (f"obstacle contact: {who} touches {what}"
                + (f" (clearance {value:+.3f} m)" if value is not None else "")
                if kind == "obstacle_contact" else f"obstacle contact ended: {who} clear of {what}")
    elif kind == "arrival":
        text = f"{who} arrived" + (f" after {value:.2f} s" if value is not None else "")
    elif kind == "stuck":
        text = f"{who} stuck" + (f", {value:.2f} m from its goal" if value is not None else "")
    elif kind == "unstuck":
        text = f"{who} moving again"
    else:
        text = f"{str(kind).replace('_', ' ')}: {who}"
    detail = event.get("detail")
    return f"{text}: {detail}" if detail else text


def log_message(event: Mapping[str, Any], time: float) -> dict[str, Any]:
    """The foxglove.Log message of a run event at ``time`` [s]."""
    sec, nsec = divmod(max(int(round(time * 1e9)), 0), 1_000_000_000)
    return {"timestamp": {"sec": sec, "nsec": nsec},
            "level": LOG_LEVELS[_EVENT_LEVELS.get(str(event.get("kind")), "info")],
            "message": event_text(event), "name": f"swarm.{event.get('kind')}",
            "file": "", "line": 0}


# -- the numbers to plot --------------------------------------------------------------------
def metrics_message(snapshot: Mapping[str, Any]) -> dict[str, Any]:
    """The plottable numbers of a metrics snapshot (the dict the dashboard shows: the world's
    metrics message, or :func:`swarm.evaluation.live_snapshot`); null where it has none."""
    latency = snapshot.get("latency_ms") or {}
    out: dict[str, Any] = {"tick": int(snapshot.get("tick", 0)),
                           "time": float(snapshot.get("sim_time", 0.0))}
    for key in METRICS_FIELDS:
        if key not in out:
            out[key] = snapshot.get(key)
    out["latency_p50_ms"], out["latency_p99_ms"] = latency.get("p50"), latency.get("p99")
    return out

"""Scenario files: a scenario as TOML (``--scenario FILE.toml``), read and written.

The format is the contract's (../shared/CONTRACT.md, docs/run-directory.md "Scenario
files"): ``name``, optional ``max_time``, an optional ``[defaults]`` table (``dynamics``,
``radius``), any number of ``[[obstacles]]`` (``vertices``, counter-clockwise) and one
``[[agents]]`` per agent (``start`` = x, y, heading and optionally speed; ``goal``; optional
``dynamics`` and ``radius``). Units: metres, radians, seconds.

:func:`read_scenario_file` decodes it into typed structs (msgspec) and then checks the
geometry (:class:`rlorca.obstacles.Polygon`, :func:`rlorca.obstacle_scenarios.check_layout`).
Whatever is wrong raises :class:`swarm.errors.UsageError` (exit status 2) with one line
naming the file, the entry, counted from 0 the way the file lists them (``agents[3]`` is
the fourth ``[[agents]]``), and the problem. :func:`scenario_to_toml` writes a scenario
back out, as the files under ``scenarios/`` were written.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import msgspec

from rlorca.dynamics import MODELS
from swarm.errors import UsageError

DYNAMICS = tuple(MODELS)  # the robot models an agent may be
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


class Defaults(msgspec.Struct, forbid_unknown_fields=True):
    dynamics: str = "bicycle"
    radius: float | None = None


class ObstacleEntry(msgspec.Struct, forbid_unknown_fields=True):
    vertices: list[tuple[float, float]]


class AgentEntry(msgspec.Struct, forbid_unknown_fields=True):
    start: list[float]
    goal: tuple[float, float]
    dynamics: str | None = None
    radius: float | None = None


class ScenarioDocument(msgspec.Struct, forbid_unknown_fields=True):
    name: str
    agents: list[AgentEntry]
    max_time: float | None = None
    defaults: Defaults = msgspec.field(default_factory=Defaults)
    obstacles: list[ObstacleEntry] = msgspec.field(default_factory=list)


_KEYS = {"": ScenarioDocument, "defaults": Defaults, "obstacles": ObstacleEntry, "agents": AgentEntry}


@dataclass(frozen=True)
class FileScenario:
    """A scenario file as read and checked: the :class:`rlorca.scenarios.Scenario` (starts,
    goals, obstacles, time limit) and each agent's robot model and radius."""

    scenario: object  #: rlorca.scenarios.Scenario
    dynamics: tuple[str, ...]
    radii: tuple[float, ...]  #: [m]
    path: str


def read_scenario_file(path: Path | str, default_radius: float | None = None) -> FileScenario:
    """The scenario in the TOML file ``path``; :class:`UsageError` naming the file, the
    entry and the problem otherwise. ``default_radius`` [m]: an agent's radius where neither
    it nor ``[defaults]`` gives one (the robot model's default)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the scenario file ({exc.strerror or exc})") from None
    try:
        doc = msgspec.toml.decode(data, type=ScenarioDocument)
    except msgspec.ValidationError as exc:
        raise UsageError(f"{path}: {_explain(str(exc))}") from None
    except msgspec.DecodeError as exc:
        raise UsageError(f"{path}: not valid TOML: {exc}") from None
    try:
        return _build(doc, str(path), default_radius)
    except _EntryError as exc:
        raise UsageError(f"{path}: {exc.entry}{_ordinal(exc.entry)}: {exc.problem}") from None


class _EntryError(Exception):
    def __init__(self, entry: str, problem: str) -> None:
        super().__init__(f"{entry}: {problem}")
        self.entry, self.problem = entry, problem


def _explain(message: str) -> str:
    """msgspec's ``Problem - at `$.agents[0].goal``` as ``agents[0].goal: problem``, with the
    valid keys beside an unknown one."""
    found = re.match(r"^(.*) - at `\$\.?(.*)`$", message)
    problem, where = (found.group(1), found.group(2)) if found else (message, "")
    unknown = re.match(r"Object contains unknown field `(.*)`", problem)
    if unknown:
        table = _KEYS.get(re.sub(r"\[\d+\]", "", where), None)
        keys = ", ".join(table.__struct_fields__) if table else ""
        problem = f"unknown key {unknown.group(1)!r}" + (f" (valid keys: {keys})" if keys else "")
    missing = re.match(r"Object missing required field `(.*)`", problem)
    if missing:
        problem = f"missing required key {missing.group(1)!r}"
    problem = problem.replace("`float | null`", "a number").replace("`str | null`", "a string")
    problem = problem[:1].lower() + problem[1:]
    return f"{where}{_ordinal(where)}: {problem}" if where else problem


def _ordinal(entry: str) -> str:
    found = re.match(r"^(agents|obstacles)\[(\d+)\]", entry)
    if not found:
        return ""
    k = int(found.group(2)) + 1
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f" (the {k}{suffix} [[{found.group(1)}]])"


def _positive(entry: str, value: float | None) -> None:
    if value is not None and not (value > 0 and math.isfinite(value)):
        raise _EntryError(entry, f"must be a positive number of metres, got {value!r}")


def _model(entry: str, value: str) -> str:
    if value not in DYNAMICS:
        raise _EntryError(entry, f"unknown robot model {value!r}; choose one of {', '.join(DYNAMICS)}")
    return value


def _build(doc: ScenarioDocument, where: str, default_radius: float | None) -> FileScenario:
    import numpy as np

    from rlorca.dynamics.bicycle import BicycleParams
    from rlorca.obstacle_scenarios import LayoutError, check_layout
    from rlorca.obstacles import ObstacleMap, Polygon
    from rlorca.routes import route_length
    from rlorca.scenarios import Scenario

    if not _NAME.match(doc.name):
        raise _EntryError("name", f"{doc.name!r} must be letters, digits, '-' and '_' (it goes into the run id)")
    if doc.max_time is not None and not (doc.max_time > 0 and math.isfinite(doc.max_time)):
        raise _EntryError("max_time", f"must be a positive number of seconds, got {doc.max_time!r}")
    _model("defaults.dynamics", doc.defaults.dynamics)
    _positive("defaults.radius", doc.defaults.radius)
    if not doc.agents:
        raise _EntryError("agents", "a scenario needs at least one [[agents]] entry")
    polygons = []
    for k, entry in enumerate(doc.obstacles):
        try:
            polygons.append(Polygon(entry.vertices))
        except ValueError as exc:
            raise _EntryError(f"obstacles[{k}].vertices", str(exc)) from None
    starts, goals, radii, models = [], [], [], []
    fallback = BicycleParams().radius if default_radius is None else default_radius
    for i, agent in enumerate(doc.agents):
        if len(agent.start) not in (3, 4):
            raise _EntryError(f"agents[{i}].start", f"expected [x, y, heading] or [x, y, heading, speed], "
                                                   f"got {len(agent.start)} numbers")
        values = [*agent.start, *agent.goal]
        if not all(math.isfinite(v) for v in values):
            raise _EntryError(f"agents[{i}]", "start and goal must be finite numbers")
        _positive(f"agents[{i}].radius", agent.radius)
        models.append(_model(f"agents[{i}].dynamics", agent.dynamics or doc.defaults.dynamics))
        radii.append(float(agent.radius or doc.defaults.radius or fallback))
        starts.append([*agent.start, 0.0][:4])
        goals.append(list(agent.goal))
    starts_a, goals_a = np.array(starts, dtype=float), np.array(goals, dtype=float)
    try:
        routes = check_layout(starts_a, goals_a, np.array(radii), ObstacleMap(tuple(polygons)))
    except LayoutError as exc:
        raise _EntryError(exc.entry, exc.problem) from None
    max_time = doc.max_time
    if max_time is None:  # as the built-in scenarios: twice the longest route at 1 m/s, plus 20 s
        top_speed = BicycleParams().max_speed
        longest = max(route_length(s, r) for s, r in zip(starts_a, routes))
        max_time = float(math.ceil(2.0 * longest / top_speed + 20.0))
    scenario = Scenario(doc.name, starts_a, goals_a, float(max_time), math.nan, 0, tuple(polygons))
    return FileScenario(scenario, tuple(models), tuple(radii), where)


# -- writing ------------------------------------------------------------------------------------


def _number(x: float) -> str:
    x = float(x)
    return repr(int(x)) + ".0" if x.is_integer() and abs(x) < 1e15 else repr(x)


def _pair(p) -> str:
    return "[" + ", ".join(_number(v) for v in p) + "]"


def scenario_to_toml(scenario, dynamics: str = "bicycle", radius: float | None = None, comment: str = "") -> str:
    """The TOML text of ``scenario`` (an :class:`rlorca.scenarios.Scenario`), every agent
    with robot model ``dynamics`` and, if given, ``radius`` [m]; reads back to the same
    starts, goals, obstacles and time limit (floats in their shortest round-trip form)."""
    lines = [f"# {line}".rstrip() for line in comment.splitlines()] + [""] if comment else []
    lines += [f"name = {scenario.name!r}".replace("'", '"'), f"max_time = {_number(scenario.max_time)}", "",
              "[defaults]", f'dynamics = "{dynamics}"']
    if radius is not None:
        lines.append(f"radius = {_number(radius)}")
    for polygon in scenario.obstacles:
        lines += ["", "[[obstacles]]", "vertices = [" + ", ".join(_pair(v) for v in polygon.vertices) + "]"]
    for start, goal in zip(scenario.starts, scenario.goals):
        start = list(start) if start[3] != 0 else list(start[:3])
        lines += ["", "[[agents]]", f"start = {_pair(start)}", f"goal = {_pair(goal)}"]
    return "\n".join(lines) + "\n"

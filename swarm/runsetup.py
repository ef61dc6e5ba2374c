"""The run's setup: everything that decides what a run does, as one frozen typed value.

The command that starts a run (``swarm eval``, ``swarm launch``, or ``swarm world`` started
by hand) builds a :class:`RunSetup` once, from its options or from a ``--setup FILE``, and
writes it to ``<run dir>/setup.json`` (:func:`write_setup`). From there every part reads
it: the world (``swarm world --run-dir`` under ``swarm launch``), ``--resume``, and the
agents through the configuration message the world serves (docs/protocol.md). Nothing is
turned back into command-line flags on the way.

The schema is documented in docs/run-directory.md ("setup.json") and versioned
(:data:`SETUP_VERSION`). Reading a file (:func:`read_setup`) or a ``--params`` file
(:func:`load_params`) rejects unknown keys and wrong types with a message that names the
key, e.g. ``Expected `float`, got `str` - at `$.decision.steer_weight```.

Adding a parameter is one field in one dataclass: a field of
:class:`rlorca.decision.DecisionParams` or :class:`rlorca.recovery.RecoveryParams` is at
once settable with ``--params``, recorded in setup.json and summary.json, and served to
the agents. The scenario part is shaped for what comes next: per-agent fields go into
:class:`AgentSetup` (a robot model name and a radius), map fields into
:class:`ScenarioSetup` (static obstacles), each with a default, so that files written
before them still read.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rlorca.dynamics import MODELS
from rlorca.dynamics.bicycle import BicycleParams
from rlorca.dynamics.double_integrator import DoubleIntegratorParams
from rlorca.dynamics.unicycle import UnicycleParams
from rlorca.decision import DecisionParams
from rlorca.recovery import RecoveryParams

from swarm.errors import UsageError
from swarm.net.faults import LinkFaults
from swarm.runtime.schedule import Fault

SETUP_FILE = "setup.json"
SETUP_VERSION = 1
"""Raised when a field changes meaning or goes away; adding a field with a default keeps it."""

METHODS = ("rl-orca", "rl", "orca")
CLOCKS = ("lockstep", "realtime")


@dataclass(frozen=True)
class AgentSetup:
    """One agent of the scenario."""

    start: tuple[float, float, float, float]
    """[m, m, rad, m/s] x, y, heading and speed before the first tick."""
    goal: tuple[float, float]
    """[m] where it drives to."""
    dynamics: str = "bicycle"
    """Its robot model (:data:`rlorca.dynamics.MODELS`): ``bicycle``, ``unicycle`` or
    ``double-integrator``; the model's parameters are the scenario's (``robot``,
    ``unicycle``, ``double_integrator``)."""
    radius: float | None = None
    """[m] its disc; None: its model's radius in the scenario."""


@dataclass(frozen=True)
class ScenarioSetup:
    """Where the agents start and where they go, and the robot they are."""

    name: str
    """Shown in the run id and the dashboard: a built-in scenario's name (``swap``, ...)."""
    max_time: float
    """[s] simulated time before the run stops."""
    agents: tuple[AgentSetup, ...]
    robot: BicycleParams = BicycleParams()
    """The bicycle's parameters, for the agents that are bicycles (the name stays from when
    every agent was one)."""
    spacing: float | None = None
    """[agent diameters] a built-in scenario's spacing as built; None where none applies."""
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()
    """[m] the static map: closed polygons, each its vertices counter-clockwise
    (:class:`rlorca.obstacles.Polygon`); sent once, with the run's configuration."""
    unicycle: UnicycleParams = UnicycleParams()
    """The unicycle's parameters, for the agents that are unicycles."""
    double_integrator: DoubleIntegratorParams = DoubleIntegratorParams()
    """The double integrator's parameters, for the agents that are double integrators."""

    def __post_init__(self) -> None:
        if not self.agents:
            raise ValueError("a scenario needs at least one agent")
        for i, agent in enumerate(self.agents):
            if agent.dynamics not in MODELS:
                raise ValueError(f"agent {i}: unknown robot model {agent.dynamics!r}; choose one of "
                                 f"{', '.join(MODELS)}")
            if agent.radius is not None and not (agent.radius > 0 and math.isfinite(agent.radius)):
                raise ValueError(f"agent {i}: radius must be a positive number of metres, got {agent.radius!r}")
        if self.obstacles:
            from rlorca.obstacles import Polygon

            for k, vertices in enumerate(self.obstacles):
                try:
                    Polygon(vertices)
                except ValueError as exc:
                    raise ValueError(f"obstacles[{k}]: {exc}") from None
        if not (self.max_time > 0 and math.isfinite(self.max_time)):
            raise ValueError(f"max_time must be a positive number of seconds, got {self.max_time!r}")
        for i, agent in enumerate(self.agents):
            if not all(math.isfinite(v) for v in (*agent.start, *agent.goal)):
                raise ValueError(f"agent {i}: start and goal must be finite numbers")

    @classmethod
    def from_scenario(cls, scenario: Any, robot: BicycleParams = BicycleParams(),
                      models: Any = None) -> ScenarioSetup:
        """The setup of a built :class:`rlorca.scenarios.Scenario` (starts and goals as built);
        ``models``: one robot model per agent (its name and radius recorded per agent, each
        kind's other parameters from the first of its kind), None: every agent ``robot``."""
        if models is None:
            models, kinds = [robot] * len(scenario.starts), {"bicycle": robot}
        else:
            kinds = {m.name: dataclasses.replace(m, radius=MODELS[m.name]().radius) for m in reversed(list(models))}
        defaults = {"bicycle": robot, **kinds}
        agents = tuple(AgentSetup(tuple(float(v) for v in s), tuple(float(v) for v in g), m.name,
                                  None if m.radius == defaults[m.name].radius else float(m.radius))
                       for s, g, m in zip(scenario.starts, scenario.goals, models))
        spacing = None if math.isnan(scenario.spacing) else float(scenario.spacing)
        obstacles = tuple(tuple((float(x), float(y)) for x, y in p.vertices) for p in scenario.obstacles)
        return cls(scenario.name, float(scenario.max_time), agents, defaults["bicycle"], spacing, obstacles,
                   kinds.get("unicycle", UnicycleParams()), kinds.get("double-integrator", DoubleIntegratorParams()))

    def model_params(self, name: str) -> Any:
        """The parameters of the robot model ``name`` in this scenario."""
        return {"bicycle": self.robot, "unicycle": self.unicycle, "double-integrator": self.double_integrator}[name]

    def models(self) -> list[Any]:
        """Every agent's robot model, with its radius."""
        out = []
        for agent in self.agents:
            model = self.model_params(agent.dynamics)
            out.append(model if agent.radius is None or agent.radius == model.radius
                       else dataclasses.replace(model, radius=float(agent.radius)))
        return out

    def fleet(self) -> Any:
        """The agents' :class:`rlorca.dynamics.fleet.Fleet`."""
        from rlorca.dynamics.fleet import Fleet

        return Fleet(self.models())

    def build(self, seed: int) -> Any:
        """The :class:`rlorca.scenarios.Scenario` the simulator runs."""
        import numpy as np
        from rlorca.obstacles import Polygon
        from rlorca.scenarios import Scenario

        starts = np.array([a.start for a in self.agents], dtype=float)
        goals = np.array([a.goal for a in self.agents], dtype=float)
        spacing = math.nan if self.spacing is None else self.spacing
        obstacles = tuple(Polygon(vertices) for vertices in self.obstacles)
        return Scenario(self.name, starts, goals, self.max_time, spacing, int(seed), obstacles)


@dataclass(frozen=True)
class PolicyRef:
    """Which policy file a run uses; :func:`swarm.options.load_policy` loads and checks it."""

    path: str | None = None
    """Absolute path of the ``.npz``; None for ``orca``, which needs none."""
    sha256: str | None = None
    """Hex SHA-256 of the file's bytes: a run reproduced elsewhere refuses another file."""


@dataclass(frozen=True)
class Timing:
    """When the networked world steps and how long it waits for whom (``swarm eval``
    steps in lockstep and needs none of the rest)."""

    clock: str = "realtime"
    """"lockstep": step when every live agent has answered (or ``lockstep_deadline``
    passed); "realtime": step every ``period`` of wall time."""
    period: float = 0.05
    """[s] wall time per tick in realtime (20 Hz, the simulation's dt)."""
    lockstep_deadline: float = 2.0
    """[s] how long lockstep waits for the slowest live agent before it steps without it."""
    hold_ticks: int = 2
    """An action is meant for tick ``view tick + lead`` (``lead``: the ticks the agent
    predicted ahead for the round trip, 0 in lockstep). When no action of an agent is meant
    for the current tick (a deadline miss), the one meant for the latest tick before it is
    applied again if that tick is at most this many ticks ago; otherwise its vehicle brakes
    to a stop (straight wheels, full deceleration) until actions arrive again. An action
    meant for a later tick (it came early) waits for its tick."""
    join_timeout: float = 60.0
    """[s] how long the world waits for every agent to be alive before the first tick."""
    metrics_interval: float = 0.25
    """[s] wall time between metrics messages (4 Hz)."""
    max_rate: float | None = None
    """[Hz] lockstep only: step at most this often (None: as fast as the agents answer);
    lockstep stays exact, only slower, e.g. to watch it."""

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {self.clock!r}")
        for name in ("period", "lockstep_deadline", "join_timeout", "metrics_interval"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Timing.{name} must be positive, got {getattr(self, name)!r}")
        if self.max_rate is not None and not self.max_rate > 0:
            raise ValueError(f"Timing.max_rate must be positive, got {self.max_rate!r}")
        if self.hold_ticks < 0:
            raise ValueError(f"Timing.hold_ticks must be 0 or more, got {self.hold_ticks}")


@dataclass(frozen=True)
class FaultSetup:
    """The faults injected into a networked run (``eval`` has no network and ignores them)."""

    link: LinkFaults = LinkFaults()
    """On every message between world and agents from the start (``--latency``, ...)."""
    schedule: tuple[Fault, ...] = ()
    """What goes wrong when (``--faults FILE.toml``, :mod:`swarm.runtime.schedule`), by time."""


@dataclass(frozen=True)
class RunSetup:
    """Everything that decides what a run does; written to ``<run dir>/setup.json``."""

    run_id: str
    """This run's id (docs/run-directory.md); a run started from a copy gets its own."""
    started_at: str
    """ISO 8601 UTC, to the second; likewise the copy's own."""
    scenario: ScenarioSetup
    method: str = "rl-orca"
    """``rl-orca`` (the paper), ``rl`` (policy only) or ``orca`` (no policy)."""
    policy: PolicyRef = PolicyRef()
    model_policies: dict[str, PolicyRef] = field(default_factory=dict)
    """The policy the agents of a robot model decide with, for the models whose agents do not
    decide with ``policy``: a mixed fleet run without ``--policy`` decides each model's agents
    with the policy shipped for that model (docs/training.md, "Other robot models")."""
    decision: DecisionParams = DecisionParams()
    recovery: RecoveryParams = RecoveryParams()
    timing: Timing = Timing()
    faults: FaultSetup = FaultSetup()
    seed: int = 0
    """Seeds everything random that remains once the scenario is built: the fault draws."""
    diagnostics: str = "summary"
    """How much of every decision the log keeps: off, summary or full (swarm.diagnostics);
    it changes what is recorded, never what the run does."""
    version: int = SETUP_VERSION

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.version != SETUP_VERSION:
            raise ValueError(f"version {self.version} is not one this swarm reads (it reads "
                             f"{SETUP_VERSION})")
        if self.seed < 0:
            raise ValueError(f"seed must be 0 or more, got {self.seed}")
        if self.diagnostics not in ("off", "summary", "full"):
            raise ValueError(f"diagnostics must be off, summary or full, got {self.diagnostics!r}")
        if self.method != "orca" and self.policy.path is None:
            raise ValueError(f"method {self.method!r} needs a policy; give policy.path")
        for name, ref in self.model_policies.items():
            if name not in MODELS:
                raise ValueError(f"model_policies: unknown robot model {name!r}; choose one of {', '.join(MODELS)}")
            if self.method != "orca" and ref.path is None:
                raise ValueError(f"model_policies.{name} needs a policy; give its path")

    @property
    def agents(self) -> int:
        return len(self.scenario.agents)

    def scenario_value(self) -> Any:
        """The :class:`rlorca.scenarios.Scenario` the simulator runs."""
        return self.scenario.build(self.seed)

    def to_dict(self) -> dict[str, Any]:
        import msgspec

        return msgspec.to_builtins(self)


# -- reading and writing ------------------------------------------------------------------

def encode_setup(setup: RunSetup) -> bytes:
    """setup.json's bytes: JSON, floats to the last bit (shortest round-trip form), two-space
    indent with whatever fits on a line (an agent, a parameter object's short parts) on one."""
    return (_layout(setup.to_dict(), "") + "\n").encode()


def _layout(value: Any, indent: str, width: int = 110) -> str:
    flat = json.dumps(value, allow_nan=False)
    if len(indent) + len(flat) <= width or not isinstance(value, (dict, list, tuple)) or not value:
        return flat
    inner = indent + "  "
    if isinstance(value, dict):
        parts = [f"{inner}{json.dumps(k)}: {_layout(v, inner, width)}" for k, v in value.items()]
        return "{\n" + ",\n".join(parts) + "\n" + indent + "}"
    return "[\n" + ",\n".join(inner + _layout(v, inner, width) for v in value) + "\n" + indent + "]"


def decode_setup(data: bytes | str, where: str) -> RunSetup:
    """The :class:`RunSetup` in ``data``; :class:`UsageError` naming ``where`` and the key."""
    return _decode(data, RunSetup, where)


def write_setup(run_dir: Path, setup: RunSetup) -> Path:
    path = Path(run_dir) / SETUP_FILE
    path.write_bytes(encode_setup(setup))
    return path


def read_setup(path: Path) -> RunSetup:
    """The setup in the file ``path`` (a ``setup.json``, or a run directory holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / SETUP_FILE
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UsageError(f"{path}: cannot read it ({exc.strerror or exc}); pass a run's "
                         f"{SETUP_FILE}") from None
    return decode_setup(data, str(path))


def load_params(path: Path | None) -> tuple[DecisionParams, RecoveryParams]:
    """The parameters of ``--params FILE.json``: one JSON object whose keys are fields of
    :class:`DecisionParams` or of :class:`RecoveryParams` (their names do not overlap), the
    defaults for the rest. :class:`UsageError` naming the key otherwise."""
    if path is None:
        return DecisionParams(), RecoveryParams()
    where = f"--params {path}"
    try:
        text = Path(path).read_bytes()
    except OSError as exc:
        raise UsageError(f"{where}: cannot read it ({exc.strerror or exc}); pass a JSON file "
                         'such as {"safety_margin": 0.05}') from None
    try:
        values = json.loads(text)
    except ValueError as exc:
        raise UsageError(f"{where} is not valid JSON ({exc}); write an object such as "
                         '{"safety_margin": 0.05}') from None
    if not isinstance(values, dict):
        raise UsageError(f"{where} holds a JSON {type(values).__name__}, not an object; write "
                         'one such as {"safety_margin": 0.05}')
    decision_keys = {f.name for f in dataclasses.fields(DecisionParams)}
    recovery_keys = {f.name for f in dataclasses.fields(RecoveryParams)}
    unknown = sorted(set(values) - decision_keys - recovery_keys)
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {unknown}; valid keys are the fields of "
                         f"DecisionParams {sorted(decision_keys)} and of RecoveryParams "
                         f"{sorted(recovery_keys)} (docs/algorithm.md)")
    decision = _convert({k: v for k, v in values.items() if k in decision_keys}, DecisionParams, where)
    recovery = _convert({k: v for k, v in values.items() if k in recovery_keys}, RecoveryParams, where)
    return decision, recovery


def _decode(data: bytes | str, cls: type, where: str) -> Any:
    try:
        raw = json.loads(data)
    except ValueError as exc:
        raise UsageError(f"{where} is not valid JSON ({exc})") from None
    return _convert(raw, cls, where)


def _convert(raw: Any, cls: type, where: str) -> Any:
    """``raw`` (plain JSON values) as ``cls``: unknown keys and wrong types refused."""
    import msgspec

    problem = unknown_keys(raw, cls, "$")
    if problem:
        raise UsageError(f"{where}: {problem}")
    try:
        return _rebuilt(msgspec.convert(raw, cls))
    except msgspec.ValidationError as exc:
        raise UsageError(f"{where}: {exc}") from None


def _rebuilt(value: Any) -> Any:
    """``value`` with every dataclass in it made again through its constructor: msgspec
    leaves the fields a document did not give out of the instance's ``__dict__`` (the class
    default shows through), which its own encoder then leaves out."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return type(value)(**{f.name: _rebuilt(getattr(value, f.name)) for f in dataclasses.fields(value)})
    if isinstance(value, tuple):
        return tuple(_rebuilt(v) for v in value)
    return value


def unknown_keys(raw: Any, cls: Any, at: str) -> str | None:
    """The first key in ``raw`` that the dataclass type ``cls`` (nested dataclasses, tuples
    and optionals of them included) has no field for, as a message; None when all are known.
    msgspec checks the types but, for dataclasses, lets unknown keys through."""
    origin = typing.get_origin(cls)
    if dataclasses.is_dataclass(cls) and isinstance(raw, dict):
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        for key, value in raw.items():
            if key not in names:
                return (f"unknown key {key!r} at `{at}`; {cls.__name__} has "
                        f"{', '.join(names)}")
            problem = unknown_keys(value, hints[key], f"{at}.{key}")
            if problem:
                return problem
    elif origin is tuple and isinstance(raw, list):
        args = typing.get_args(cls)
        if len(args) == 2 and args[1] is Ellipsis:
            for i, value in enumerate(raw):
                problem = unknown_keys(value, args[0], f"{at}[{i}]")
                if problem:
                    return problem
    elif origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(cls):
            if dataclasses.is_dataclass(arg):
                return unknown_keys(raw, arg, at)
    return None


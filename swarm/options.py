"""The options the commands share (``eval``, ``launch``, ``world``, ``agent``), their
validation, and the one place they become a run's setup (:func:`setup_from_args`).

Registering the options imports nothing heavy, so the scenario and method names are spelled
out here; a test checks they equal :data:`rlorca.scenarios.SCENARIOS` and
:class:`rlorca.decision.Method`. Defaults are not repeated here: an option left out is None
and the field's default in :mod:`swarm.runsetup` (or the scenario's) applies. Turning parsed
arguments into a setup imports rlorca and raises :class:`swarm.errors.UsageError` (exit 2)
for bad values, :class:`swarm.errors.RunError` (exit 1) when the run cannot happen.
"""

from __future__ import annotations

import argparse
import hashlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm.errors import RunError, UsageError

if TYPE_CHECKING:
    from rlorca.policy import Policy
    from rlorca.scenarios import Scenario

    from swarm.runsetup import PolicyRef, RunSetup, ScenarioSetup

SCENARIO_NAMES = ("swap", "circle", "flower", "random",  # the contract's scenario names
                  "corridor", "doorway", "crossing", "blocks")  # with static obstacles (docs/obstacles.md)
METHOD_NAMES = ("rl-orca", "rl", "orca")  # the contract's methods; rlorca.decision.Method
CLOCK_NAMES = ("lockstep", "realtime")
DYNAMICS_NAMES = ("bicycle", "unicycle", "double-integrator", "mix")  # rlorca.dynamics.MODELS and mix

DIAGNOSTICS_LEVELS = ("off", "summary", "full")  # swarm.diagnostics.LEVELS (a test holds them equal)
SETUP_FLAGS = ("scenario", "agents", "spacing", "seed", "method", "max_time", "policy", "params", "dynamics",
               "radius")
"""The options a ``--setup FILE`` stands for (with the timing and fault options)."""
TIMING_FLAGS = ("clock", "lockstep_deadline", "hold_ticks", "join_timeout", "max_rate")
FAULT_FLAGS = ("latency", "jitter", "drop", "faults")


def add_run_options(parser: argparse.ArgumentParser, *, clock_help: str) -> None:
    """Add the scenario, method and output options of the contract to ``parser``."""
    parser.add_argument("--scenario", metavar="NAME|FILE.toml",
                        help=f"one of {', '.join(SCENARIO_NAMES)}, or a scenario file (docs/obstacles.md) "
                             "(or --setup FILE)")
    parser.add_argument("--setup", type=Path, metavar="FILE",
                        help="start from a run's setup.json instead of the scenario, method, "
                             "policy, parameter, timing and fault options: the same run again")
    parser.add_argument("--agents", type=int, metavar="N",
                        help="number of agents (default per scenario: swap 8, circle 42, "
                             "flower 20, random 20, corridor 12, doorway 12, crossing 16, blocks 100)")
    parser.add_argument("--spacing", type=float, metavar="S",
                        help="distance between neighbouring starts, in agent diameters "
                             "(default per scenario)")
    parser.add_argument("--seed", type=int, metavar="S",
                        help="seeds everything random (default 0)")
    parser.add_argument("--method", choices=METHOD_NAMES, metavar="M",
                        help="rl-orca (the paper, default), rl (policy only) or orca "
                             "(no policy)")
    parser.add_argument("--clock", choices=CLOCK_NAMES, metavar="CLOCK", help=clock_help)
    parser.add_argument("--dynamics", metavar="NAME",
                        help="the robot model: bicycle (default), unicycle (differential drive), "
                             "double-integrator, or mix (the three in turn by agent id)")
    parser.add_argument("--radius", metavar="R|LO:HI",
                        help="every agent's disc radius in metres, or radii drawn from the seed in "
                             "[LO, HI] (default: the model's, 0.25)")
    parser.add_argument("--max-time", type=float, metavar="T",
                        help="simulated seconds before the run stops (default per scenario)")
    parser.add_argument("--policy", type=Path, metavar="PATH",
                        help="policy .npz written by `swarm train` (default: the shipped one)")
    parser.add_argument("--params", type=Path, metavar="FILE.json",
                        help="JSON object setting fields of rlorca.decision.DecisionParams and "
                             'rlorca.recovery.RecoveryParams, e.g. {"safety_margin": 0.05, '
                             '"stall_time": 3} (default: none)')
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="run directory (default runs/<run-id>/)")
    parser.add_argument("--headless", action="store_true",
                        help="no live view: one JSON object of metrics per line on stdout")
    parser.add_argument("--force", action="store_true",
                        help="run even with more agents than this machine can take (the ceiling "
                             "from its memory and process limits: swarm.limits, docs/runtime.md)")
    parser.add_argument("--diagnostics", choices=DIAGNOSTICS_LEVELS, metavar="LEVEL",
                        help="how much of every decision trajectory.mcap keeps (/decisions): off, "
                             "summary (default: the QP's slack, neighbours used, binding constraints) "
                             "or full (everything `swarm explain` needs; docs/diagnostics.md)")


def add_fault_options(parser: argparse.ArgumentParser, with_schedule: bool = True) -> None:
    group = parser.add_argument_group("fault injection (every message between world and agents)")
    group.add_argument("--latency", type=float, metavar="MS",
                       help="one-way delay added to every message [ms] (default 0)")
    group.add_argument("--jitter", type=float, metavar="MS",
                       help="uniform spread of the delay, +/- [ms] (default 0)")
    group.add_argument("--drop", type=float, metavar="P",
                       help="probability that a message is dropped, 0 to 1 (default 0)")
    if not with_schedule:
        return
    group.add_argument("--faults", type=Path, metavar="FILE.toml",
                       help="a fault schedule: kill, pause or cut off agents, kill the world, change "
                            "latency and drop at given simulated times (see swarm/runtime/schedule.py)")


def add_timing_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("timing")
    group.add_argument("--lockstep-deadline", type=float, metavar="S",
                       help="lockstep: seconds to wait for the slowest live agent (default 2)")
    group.add_argument("--hold-ticks", type=int, metavar="K",
                       help="when no action of an agent is meant for the tick, its last one is applied "
                            "again for at most K ticks past the tick it was meant for; then its vehicle "
                            "brakes (default 2)")
    group.add_argument("--join-timeout", type=float, metavar="S",
                       help="seconds to wait for every agent to be alive (default 60)")
    group.add_argument("--max-rate", type=float, metavar="HZ",
                       help="lockstep: step at most this often (default: as fast as the agents "
                            "answer); the run stays exact")


def given_flags(args: argparse.Namespace, names: tuple[str, ...]) -> list[str]:
    """The flags among ``names`` (attribute names) that the command line set."""
    return ["--" + name.replace("_", "-") for name in names if getattr(args, name, None) is not None]


def link_faults_from_args(args: argparse.Namespace):
    """The :class:`swarm.net.faults.LinkFaults` of ``--latency``, ``--jitter``, ``--drop``."""
    from swarm.net.faults import LinkFaults

    values = {name: getattr(args, name) for name in ("latency", "jitter", "drop")
              if getattr(args, name, None) is not None}
    for name in ("latency", "jitter"):
        if name in values:
            values[name] /= 1e3  # [ms] -> [s]
    try:
        return LinkFaults(**values)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def timing_from_args(args: argparse.Namespace, clock: str | None = None):
    """The :class:`swarm.runsetup.Timing` of the timing options; ``clock`` when given."""
    from swarm.runsetup import Timing

    values = {name: getattr(args, name) for name in TIMING_FLAGS
              if getattr(args, name, None) is not None}
    if clock is not None:
        values["clock"] = clock
    try:
        return Timing(**values)
    except ValueError as exc:
        raise UsageError("--" + str(exc).replace("Timing.", "").replace("_", "-")) from None


def setup_from_args(args: argparse.Namespace, run_id: str | None = None, *, clock: str | None = None,
                    networked: bool = True) -> tuple["RunSetup", "PolicyChoice"]:
    """The run the options ask for, with its policy loaded: from ``--setup FILE`` (which
    stands for every option that sets the run up: passing one besides is refused) or from
    the scenario, method, policy, parameter, timing and fault options. ``run_id`` (default:
    made from the scenario, method, seed and the time) names the run; ``clock`` overrides
    the timing's (``eval`` steps in lockstep); ``networked`` False: timing and faults are
    not options of this command."""
    from dataclasses import replace
    from datetime import datetime, timezone

    from swarm.rundir import make_run_id
    from swarm.runsetup import FaultSetup, RunSetup, ScenarioSetup, Timing, load_params, read_setup

    now = datetime.now(timezone.utc)
    started_at = now.isoformat(timespec="seconds")
    if getattr(args, "setup", None) is not None:
        flags = SETUP_FLAGS + ((TIMING_FLAGS + FAULT_FLAGS) if networked else ())
        given = given_flags(args, tuple(f for f in flags if f != "clock" or networked))
        if given:
            raise UsageError(f"--setup {args.setup} sets the run up; drop {', '.join(given)}")
        setup = read_setup(args.setup)
        run_id = run_id or make_run_id(setup.scenario.name, setup.method, setup.seed, now)
        timing = setup.timing if clock is None else replace(setup.timing, clock=clock)
        setup = replace(setup, run_id=run_id, started_at=started_at, timing=timing,
                        diagnostics=getattr(args, "diagnostics", None) or setup.diagnostics)
        _check_agents(args, setup.agents)
        policy = load_policy(setup.method, setup.policy, setup.model_policies)
        check_policy_model(policy, [a.dynamics for a in setup.scenario.agents])
        return setup, policy
    if args.scenario is None:
        raise UsageError("pass --scenario NAME (or --setup FILE)")
    method = args.method or "rl-orca"
    seed = 0 if args.seed is None else args.seed
    scenario_setup = build_scenario_setup(args)
    _check_agents(args, len(scenario_setup.agents))  # a scenario file sets its own count
    models = sorted({a.dynamics for a in scenario_setup.agents})
    policy = resolve_policy(method, args.policy, models)
    check_policy_model(policy, [a.dynamics for a in scenario_setup.agents])
    decision, recovery = load_params(args.params)
    if networked:
        timing = timing_from_args(args, clock)
        faults = FaultSetup(link_faults_from_args(args), _schedule(args, len(scenario_setup.agents)))
    else:
        timing, faults = Timing(clock=clock or "lockstep"), FaultSetup()
    setup = RunSetup(
        run_id=run_id or make_run_id(scenario_setup.name, method, seed, now), started_at=started_at,
        scenario=scenario_setup, method=method,
        policy=policy.ref(), model_policies=policy.model_refs(),
        decision=decision, recovery=recovery, timing=timing, faults=faults, seed=seed,
        diagnostics=getattr(args, "diagnostics", None) or "summary")
    return setup, policy


def _schedule(args: argparse.Namespace, agents: int) -> tuple:
    if getattr(args, "faults", None) is None:
        return ()
    from swarm.runtime.schedule import load_schedule

    return tuple(load_schedule(args.faults, agents).faults)


def _check_agents(args: argparse.Namespace, agents: int | None) -> None:
    """The ceiling on --agents of the command (swarm.limits): UsageError above it, unless --force."""
    from swarm.limits import check_agents

    check_agents(getattr(args, "command", None), agents, getattr(args, "force", False))


def is_scenario_file(scenario: str) -> bool:
    """Whether ``--scenario`` names a file rather than a built-in scenario."""
    return scenario.endswith(".toml")


def build_scenario_setup(args: argparse.Namespace) -> "ScenarioSetup":
    """The scenario part of the setup: a built-in scenario (:func:`build_scenario`) or a
    scenario file (:mod:`swarm.scenario_file`)."""
    from swarm.runsetup import ScenarioSetup

    dynamics, radius = fleet_options(args)
    if not is_scenario_file(args.scenario):
        scenario = build_scenario(args, dynamics, radius)
        models = fleet_models(len(scenario.starts), dynamics, radius, scenario.seed)
        return ScenarioSetup.from_scenario(scenario, models=models)
    from dataclasses import replace

    from rlorca.dynamics import make_model

    from swarm.scenario_file import read_scenario_file

    given = given_flags(args, ("agents", "spacing", "dynamics", "radius"))
    if given:
        raise UsageError(f"{', '.join(given)} do not apply to a scenario file ({args.scenario} lists its "
                         "agents, with their dynamics and radius); drop them")
    read = read_scenario_file(Path(args.scenario))
    models = [make_model(name, radius=r) for name, r in zip(read.dynamics, read.radii)]
    scenario = read.scenario
    if args.max_time is not None:
        if not (args.max_time > 0 and math.isfinite(args.max_time)):
            raise UsageError(f"--max-time must be a positive number of simulated seconds, got {args.max_time}")
        scenario = replace(scenario, max_time=float(args.max_time))
    return ScenarioSetup.from_scenario(scenario, models=models)


def fleet_options(args: argparse.Namespace) -> tuple[str, tuple[float, float] | None]:
    """``--dynamics`` and ``--radius`` checked: the model's name (or ``mix``) and the radius
    range [m] (None: the models' own); :class:`UsageError` naming the flag otherwise."""
    from rlorca.dynamics.fleet import parse_dynamics, parse_radius

    dynamics = getattr(args, "dynamics", None) or "bicycle"
    try:
        parse_dynamics(dynamics)
    except ValueError as exc:
        raise UsageError(f"--dynamics: {exc}") from None
    text = getattr(args, "radius", None)
    if text is None:
        return dynamics, None
    try:
        return dynamics, parse_radius(text)
    except ValueError as exc:
        raise UsageError(f"--radius: {exc}") from None


def fleet_models(n: int, dynamics: str, radius: tuple[float, float] | None, seed: int) -> list:
    """The robot models of ``n`` agents (:func:`rlorca.dynamics.fleet.fleet_models`)."""
    from rlorca.dynamics.fleet import fleet_models as models

    return models(n, dynamics, radius, seed)


def fleet_scale(dynamics: str, radius: tuple[float, float] | None) -> Any:
    """What a built-in scenario is laid out by: the largest radius [m] (spacing is counted in
    its diameters) and the fastest top speed [m/s] (the time limit) of the fleet."""
    from types import SimpleNamespace

    from rlorca.dynamics import MODELS

    kinds = list(MODELS.values()) if dynamics == "mix" else [MODELS[dynamics]]
    robots = [cls() for cls in kinds]
    largest = max(r.radius for r in robots) if radius is None else radius[1]
    return SimpleNamespace(radius=float(largest), max_speed=max(r.max_speed for r in robots))


def build_scenario(args: argparse.Namespace, dynamics: str = "bicycle",
                   radius: tuple[float, float] | None = None) -> "Scenario":
    """The scenario the arguments ask for, laid out for the fleet of ``dynamics`` and
    ``radius`` (:func:`fleet_scale`); :class:`UsageError` naming the flag otherwise."""
    from rlorca.scenarios import MIN_AGENTS, make_scenario

    name = args.scenario
    if name not in SCENARIO_NAMES:
        raise UsageError(f"--scenario {name!r} is neither a scenario ({', '.join(SCENARIO_NAMES)}) nor a "
                         "scenario file (FILE.toml)")
    seed = 0 if args.seed is None else args.seed
    if args.agents is not None and args.agents < MIN_AGENTS[name]:
        raise UsageError(f"scenario {name!r} needs at least {MIN_AGENTS[name]} agents, got "
                         f"--agents {args.agents}; pass --agents {MIN_AGENTS[name]} or more")
    if args.spacing is not None and not (args.spacing > 0 and math.isfinite(args.spacing)):
        raise UsageError(f"--spacing must be a positive number of agent diameters, got "
                         f"{args.spacing}; try --spacing 4")
    if args.spacing is not None and args.spacing < 1.0 and name != "random":
        raise UsageError(f"--spacing {args.spacing} diameters would start {name!r} agents "
                         "overlapping; pass --spacing 1 or more")
    if args.max_time is not None and not (args.max_time > 0 and math.isfinite(args.max_time)):
        raise UsageError(f"--max-time must be a positive number of simulated seconds, got "
                         f"{args.max_time}; try --max-time 60")
    if seed < 0:
        raise UsageError(f"--seed must be 0 or more, got {seed}")
    _check_agents(args, args.agents)  # before a scenario of a million agents is built
    try:
        return make_scenario(name, args.agents, args.spacing, seed, args.max_time, fleet_scale(dynamics, radius))
    except ValueError as exc:
        raise UsageError(f"cannot build scenario {name!r}: {exc}") from None


@dataclass(frozen=True)
class PolicyChoice:
    """The policy a run uses, and where it came from (for summary.json); ``by_model``: the
    policies the agents of some robot models decide with instead (a mixed fleet, each model
    with the one shipped for it)."""

    policy: "Policy | None"
    path: Path | None  #: resolved file, None for ``orca``
    sha256: str | None  #: of the file's bytes
    by_model: dict[str, "PolicyChoice"] = field(default_factory=dict)

    def for_model(self, name: str) -> "PolicyChoice":
        """The policy the agents of the robot model ``name`` decide with."""
        return self.by_model.get(name, self)

    @property
    def decider(self) -> "Policy | dict[str, Policy] | None":
        """What the decision takes as its ``policy`` (rlorca.decision.policy_for): the one
        policy, or one per robot model name."""
        if not self.by_model:
            return self.policy
        from rlorca.dynamics import MODELS

        return {name: self.for_model(name).policy for name in MODELS}

    def ref(self) -> "PolicyRef":
        from swarm.runsetup import PolicyRef

        return PolicyRef(None if self.path is None else str(self.path), self.sha256)

    def model_refs(self) -> "dict[str, PolicyRef]":
        return {name: choice.ref() for name, choice in self.by_model.items()}

    def describe(self) -> dict[str, Any]:
        return {"policy": None if self.path is None else str(self.path),
                "policy_sha256": self.sha256,
                "model_policies": {name: {"policy": str(c.path), "policy_sha256": c.sha256}
                                   for name, c in self.by_model.items()}}


def shipped_policy_path(dynamics: str) -> Path:
    """The policy shipped for the robot model ``dynamics``, or the bicycle's where that
    model has none (a model added without training one)."""
    from rlorca.policy import default_policy_path

    path = default_policy_path(dynamics)
    return path if path.exists() else default_policy_path()


def read_policy(path: Path, what: str = "--policy") -> PolicyChoice:
    """The policy in the file ``path``: :class:`UsageError` naming ``what`` when it is not
    one."""
    from rlorca.policy import Policy

    if not path.is_file():
        raise UsageError(f"{what} {path}: {'not a file' if path.exists() else 'no such file'}; "
                         "pass the .npz that `swarm train` wrote")
    try:
        data = path.read_bytes()
        policy = Policy.load(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"{what}: {exc}") from None
    return PolicyChoice(policy, path.resolve(), hashlib.sha256(data).hexdigest())


def resolve_policy(method: str, path: Path | None, dynamics: "str | list[str] | tuple[str, ...]" = "bicycle"
                   ) -> PolicyChoice:
    """Load the policy ``method`` needs: ``path`` for every agent, or when ``path`` is None
    the one shipped for each robot model of ``dynamics`` (a model name, or the fleet's
    models: each model's agents then decide with their own; a model with none shipped takes
    the bicycle's).

    ``orca`` needs none (``path`` is then ignored). A missing or damaged ``path`` is a
    :class:`UsageError`; a missing shipped policy is a :class:`RunError`.
    """
    from rlorca.dynamics import MODELS

    if method == "orca":
        return PolicyChoice(None, None, None)
    if path is not None:
        return read_policy(path)
    wanted = {dynamics} if isinstance(dynamics, str) else set(dynamics)
    models = [name for name in MODELS if name in wanted] or ["bicycle"]
    choices = {}
    for name in models:
        shipped = shipped_policy_path(name)
        if not shipped.exists():
            raise RunError(
                f"method {method!r} needs a policy and none is shipped yet ({shipped} is missing); "
                "train one with `swarm train` and pass it with --policy PATH, "
                "or run --method orca, which needs none"
            )
        choices[name] = read_policy(shipped, "the shipped policy")
    base = choices[models[0]]
    return replace(base, by_model={name: c for name, c in choices.items() if c.sha256 != base.sha256})


def check_policy_model(choice: PolicyChoice, dynamics: list[str]) -> None:
    """A policy file that records the robot model it was trained for (``swarm train
    --dynamics``, its ``dynamics`` metadata) drives only agents of that model:
    :class:`UsageError` naming the file and both models otherwise. A file that records none
    (policies from before robot models) drives any."""
    if choice.policy is None:
        return
    for name in sorted(set(dynamics)):
        used = choice.for_model(name)
        made_for = used.policy.metadata.get("dynamics")
        if made_for is not None and made_for != name:
            raise UsageError(f"--policy {used.path}: the policy was trained for {made_for} robots, and this run "
                             f"has {name} agents; pass --dynamics {made_for}, or a policy trained "
                             f"for {name} (swarm train --dynamics {name}), or leave --policy out "
                             "(each model then decides with the policy shipped for it)")


def _load_ref(ref: "PolicyRef") -> PolicyChoice:
    """The policy file a setup names, checked against its sha256: a run reproduced from a
    setup.json refuses a different file at that path (:class:`RunError`). A path that does
    not exist here (a setup.json from another checkout or host) is a shipped policy of ours
    if the bytes are the same."""
    from rlorca.dynamics import MODELS
    from rlorca.policy import default_policy_path

    path = None if ref.path is None else Path(ref.path)
    if path is None:
        raise UsageError("the setup names no policy file; give policy.path")
    if not path.exists() and ref.sha256 is not None:
        for name in MODELS:
            shipped = default_policy_path(name)
            if shipped.is_file() and hashlib.sha256(shipped.read_bytes()).hexdigest() == ref.sha256:
                path = shipped
                break
    choice = read_policy(path)
    if ref.sha256 is not None and choice.sha256 != ref.sha256:
        raise RunError(f"the policy at {ref.path} is not the one the setup names (its sha256 "
                       f"differs: {choice.sha256[:12]}... against {ref.sha256[:12]}...)")
    return choice


def load_policy(method: str, ref: "PolicyRef", model_refs: "dict[str, PolicyRef] | None" = None) -> PolicyChoice:
    """The policies a setup names (``policy``, ``model_policies``), each checked against its
    sha256 (:func:`_load_ref`)."""
    if method == "orca":
        return PolicyChoice(None, None, None)
    return replace(_load_ref(ref), by_model={name: _load_ref(r) for name, r in (model_refs or {}).items()})

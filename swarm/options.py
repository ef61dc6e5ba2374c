"""The options ``swarm eval`` (and later ``swarm launch``) share, and their validation.

Registering the options imports nothing heavy, so the scenario and method names are spelled
out here; a test checks they equal :data:`rlorca.scenarios.SCENARIOS` and
:class:`rlorca.decision.Method`. Turning parsed arguments into a scenario and a policy
(:func:`build_scenario`, :func:`resolve_policy`) imports rlorca and raises
:class:`swarm.errors.UsageError` (exit 2) for bad values, :class:`swarm.errors.RunError`
(exit 1) when the run cannot happen.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm.errors import RunError, UsageError

if TYPE_CHECKING:
    from rlorca.decision import DecisionParams
    from rlorca.policy import Policy
    from rlorca.scenarios import Scenario

SCENARIO_NAMES = ("swap", "circle", "flower", "random")  # the contract's scenario names
METHOD_NAMES = ("rl-orca", "rl", "orca")  # the contract's methods; rlorca.decision.Method
CLOCK_NAMES = ("lockstep", "realtime")


def add_run_options(parser: argparse.ArgumentParser, *, clock_help: str,
                    scenario_required: bool = True) -> None:
    """Add the scenario, method and output options of the contract to ``parser``."""
    parser.add_argument("--scenario", required=scenario_required, choices=SCENARIO_NAMES, metavar="NAME",
                        help=f"one of {', '.join(SCENARIO_NAMES)}")
    parser.add_argument("--agents", type=int, metavar="N",
                        help="number of agents (default per scenario: swap 8, circle 42, "
                             "flower 20, random 20)")
    parser.add_argument("--spacing", type=float, metavar="S",
                        help="distance between neighbouring starts, in agent diameters "
                             "(default per scenario)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seeds everything random (default 0)")
    parser.add_argument("--method", choices=METHOD_NAMES, default="rl-orca", metavar="M",
                        help="rl-orca (the paper, default), rl (policy only) or orca "
                             "(no policy)")
    parser.add_argument("--clock", choices=CLOCK_NAMES, metavar="CLOCK", help=clock_help)
    parser.add_argument("--max-time", type=float, metavar="T",
                        help="simulated seconds before the run stops (default per scenario)")
    parser.add_argument("--policy", type=Path, metavar="PATH",
                        help="policy .npz written by `swarm train` (default: the shipped one)")
    parser.add_argument("--params", type=Path, metavar="FILE.json",
                        help="JSON object overriding rlorca.decision.DecisionParams fields, "
                             'e.g. {"safety_margin": 0.05} (default: none)')
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="run directory (default runs/<run-id>/)")
    parser.add_argument("--headless", action="store_true",
                        help="no live view: one JSON object of metrics per line on stdout")


def build_scenario(args: argparse.Namespace) -> "Scenario":
    """The scenario the arguments ask for; :class:`UsageError` naming the flag otherwise."""
    from rlorca.scenarios import MIN_AGENTS, make_scenario

    name = args.scenario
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
    if args.seed < 0:
        raise UsageError(f"--seed must be 0 or more, got {args.seed}")
    try:
        return make_scenario(name, args.agents, args.spacing, args.seed, args.max_time)
    except ValueError as exc:
        raise UsageError(f"cannot build scenario {name!r}: {exc}") from None


def load_decision_params(path: Path | None) -> "DecisionParams":
    """The :class:`rlorca.decision.DecisionParams` of ``--params FILE.json``: the defaults
    with the file's fields replaced. An unreadable file, a misspelled field or a bad value
    is a :class:`UsageError` naming the field and the valid ones."""
    from rlorca._config import from_mapping
    from rlorca.decision import DecisionParams

    if path is None:
        return DecisionParams()
    try:
        values = json.loads(Path(path).read_text())
    except OSError as exc:
        raise UsageError(f"--params {path}: cannot read it ({exc.strerror or exc}); pass a "
                         'JSON file such as {"safety_margin": 0.05}') from None
    except ValueError as exc:
        raise UsageError(f"--params {path} is not valid JSON ({exc}); write an object such "
                         'as {"safety_margin": 0.05}') from None
    if not isinstance(values, dict):
        raise UsageError(f"--params {path} holds a JSON {type(values).__name__}, not an "
                         'object; write one such as {"safety_margin": 0.05}')
    try:
        return from_mapping(DecisionParams, values)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--params {path}: {exc}") from None


@dataclass(frozen=True)
class PolicyChoice:
    """The policy a run uses, and where it came from (for summary.json)."""

    policy: "Policy | None"
    path: Path | None  #: resolved file, None for ``orca``
    sha256: str | None  #: of the file's bytes

    def describe(self) -> dict[str, Any]:
        return {"policy": None if self.path is None else str(self.path),
                "policy_sha256": self.sha256}


def resolve_policy(method: str, path: Path | None) -> PolicyChoice:
    """Load the policy ``method`` needs: ``path``, or the shipped one when ``path`` is None.

    ``orca`` needs none (``path`` is then ignored). A missing or damaged ``path`` is a
    :class:`UsageError`; a missing shipped policy is a :class:`RunError`.
    """
    from rlorca.policy import Policy, default_policy_path

    if method == "orca":
        return PolicyChoice(None, None, None)
    if path is None:
        path = default_policy_path()
        if not path.exists():
            raise RunError(
                f"method {method!r} needs a policy and none is shipped yet ({path} is missing); "
                "train one with `swarm train` and pass it with --policy PATH, "
                "or run --method orca, which needs none"
            )
    elif not path.is_file():
        raise UsageError(f"policy file {path} does not exist; pass the .npz that "
                         "`swarm train` wrote")
    try:
        data = path.read_bytes()
        policy = Policy.load(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot read policy {path}: {exc}; pass a .npz written by "
                         "`swarm train`") from None
    return PolicyChoice(policy, path.resolve(), hashlib.sha256(data).hexdigest())

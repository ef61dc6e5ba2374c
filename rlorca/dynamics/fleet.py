"""A fleet: one robot model per agent, each with its own radius.

A mixed fleet (``--dynamics mix``: bicycle, unicycle, double integrator in turn by agent id)
or a fleet of one model with radii drawn from a range is a :class:`Fleet`; a fleet of one
model and one radius is one as well (:meth:`Fleet.uniform`). Everything that moves or
measures the agents asks the fleet, per agent: their :meth:`step`, :attr:`radii`,
:attr:`max_speeds`. The decision takes the agents of one model together
(:attr:`groups`): the same model up to the radius decides in one call, each agent with its
own radius.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Iterable, Sequence

import numpy as np

from rlorca.dynamics import MODELS, RobotModel, make_model, model_name

MIX = "mix"
"""``--dynamics mix``: the models of :data:`rlorca.dynamics.MODELS` in turn by agent id."""


def group_key(model: RobotModel) -> RobotModel:
    """The model with its radius set aside: agents whose models differ only in radius decide
    together (the radius travels per agent)."""
    return dataclasses.replace(model, radius=1.0)


class Fleet:
    """Per-agent robot models ``models (N,)``."""

    def __init__(self, models: Sequence[RobotModel]) -> None:
        self.models = tuple(models)
        # Per distinct model object, not per agent: a uniform fleet of 10,000 is one model.
        distinct = {id(m): m for m in self.models}
        for m in distinct.values():
            model_name(m)  # one of the known models
        turn = {key: m.min_turn_radius for key, m in distinct.items()}
        group = {key: group_key(m) for key, m in distinct.items()}
        self.radii = np.array([m.radius for m in self.models], dtype=float)
        self.max_speeds = np.array([m.max_speed for m in self.models], dtype=float)
        self.min_turn_radii = np.array([turn[id(m)] for m in self.models], dtype=float)
        self.names = tuple(m.name for m in self.models)
        for array in (self.radii, self.max_speeds, self.min_turn_radii):
            array.flags.writeable = False  # fleets are shared (Fleet.uniform caches them)
        keys: dict[RobotModel, list[int]] = {}
        for i, m in enumerate(self.models):
            keys.setdefault(group[id(m)], []).append(i)
        #: (model, indices) for each model up to the radius, in order of first appearance;
        #: the model is the first agent's (its radius that agent's)
        self.groups = tuple((self.models[idx[0]], np.array(idx, dtype=np.int64)) for idx in keys.values())
        #: the model of the only group, when every agent decides and moves by one model up to
        #: the radius (its indices are then 0 .. N-1), else None
        self.only_group = self.groups[0][0] if len(self.groups) == 1 else None

    @classmethod
    def uniform(cls, model: RobotModel, n: int) -> "Fleet":
        return _uniform(cls, model, n)

    @classmethod
    def of(cls, robots: "RobotModel | Fleet", n: int) -> "Fleet":
        """``robots`` as a fleet of ``n`` agents (a single model: all of them)."""
        if isinstance(robots, Fleet):
            if len(robots) != n:
                raise ValueError(f"the fleet has {len(robots)} robots for {n} agents")
            return robots
        return cls.uniform(robots, n)

    def __len__(self) -> int:
        return len(self.models)

    def __eq__(self, other) -> bool:
        return isinstance(other, Fleet) and self.models == other.models

    def __hash__(self) -> int:
        return hash(self.models)

    @property
    def single(self) -> RobotModel | None:
        """The one model every agent has (radius included), or None for a mixed fleet."""
        return self.models[0] if self.models and all(m == self.models[0] for m in self.models) else None

    @property
    def radius(self) -> float:
        """[m] the largest radius (what a scenario's spacing is measured in)."""
        return float(self.radii.max()) if len(self.radii) else 0.0

    @property
    def max_speed(self) -> float:
        """[m/s] the fastest top speed."""
        return float(self.max_speeds.max()) if len(self.max_speeds) else 0.0

    def step(self, states: np.ndarray, actions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Every agent's next state and mean velocity, each by its own model."""
        states = np.asarray(states, dtype=float)
        actions = np.asarray(actions, dtype=float)
        if self.only_group is not None:  # one model: no gathering
            return self.only_group.step(states, actions, dt)
        nxt, vel = np.empty_like(states), np.empty((len(states), 2))
        for model, idx in self.groups:
            nxt[idx], vel[idx] = model.step(states[idx], actions[idx], dt)
        return nxt, vel

    def brake(self, states: np.ndarray, dt: float) -> np.ndarray:
        """Every agent's hardest stop without reversing."""
        states = np.asarray(states, dtype=float)
        out = np.zeros((len(states), 2))
        for model, idx in self.groups:
            out[idx] = model.brake(states[idx], dt)
        return out

    def forward_only(self, states: np.ndarray, actions: np.ndarray, dt: float, backing: np.ndarray) -> np.ndarray:
        """``actions (N, 2)`` (physical) as applied to the robots as they are: for every agent
        not ``backing`` off, an acceleration (the second component, every model's) that would
        take its speed below 0 through the step is raised to the one that stops it. An action
        decided for another state than the robot's (a late or held answer, a roll-forward that
        did not know the world had braked it) then never makes it reverse; one decided for this
        state is inside its box (floor 0) already and passes unchanged."""
        out = np.array(actions, dtype=float).reshape(len(self), 2)
        states = np.asarray(states, dtype=float)
        forward = ~np.asarray(backing, dtype=bool)
        for model, idx in self.groups:
            idx = idx[forward[idx]]
            if len(idx):
                lo, _ = model.action_box(states[idx], dt, floor=0.0)
                out[idx, 1] = np.maximum(out[idx, 1], lo[:, 1] * model.action_scale[1])
        return out

    def action_bounds(self) -> np.ndarray:
        """``(N, 2)`` the physical action's bounds per agent (``action_scale``)."""
        return np.array([m.action_scale for m in self.models]).reshape(len(self), 2)


def parse_dynamics(name: str) -> str:
    """``--dynamics``: a model's name or ``mix``; anything else a ValueError that lists them."""
    if name == MIX or name in MODELS:
        return name
    raise ValueError(f"unknown robot model {name!r}; choose one of {', '.join(MODELS)}, {MIX}")


def parse_radius(text: str) -> tuple[float, float]:
    """``--radius R`` or ``LO:HI`` [m] as ``(lo, hi)``: positive numbers, lo <= hi; else a
    ValueError saying what was expected."""
    parts = str(text).split(":")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or not all(np.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"radius {text!r} must be a positive number of metres, or LO:HI with 0 < LO <= HI")
    lo, hi = values[0], values[-1]
    if lo > hi:
        raise ValueError(f"radius {text!r}: LO must not exceed HI")
    return lo, hi


def fleet_models(n: int, dynamics: str = "bicycle", radius: tuple[float, float] | None = None,
                 seed: int = 0) -> list[RobotModel]:
    """The models of ``n`` agents: ``dynamics`` a model's name (all of them) or ``mix`` (the
    models in turn by id), with ``radius (lo, hi)`` [m] (equal: that radius; a range: drawn
    uniformly from the seed; None: each model's default)."""
    names = list(MODELS) if parse_dynamics(dynamics) == MIX else [dynamics]
    if radius is None:
        radii: Iterable = [None] * n
    elif radius[0] == radius[1]:
        radii = [float(radius[0])] * n
    else:
        rng = np.random.default_rng([int(seed), 0x7AD1])  # its own stream: the scenario's draws stay as they were
        radii = rng.uniform(radius[0], radius[1], n).round(6).tolist()
    return [make_model(names[i % len(names)], **({} if r is None else {"radius": r})) for i, r in zip(range(n), radii)]


@functools.lru_cache(maxsize=32)
def _uniform(cls: type, model: RobotModel, n: int) -> Fleet:
    """:meth:`Fleet.uniform`, built once per model and size (a decision of N agents of one
    model asks for it every tick; the fleet is never changed once built)."""
    return cls([model] * n)

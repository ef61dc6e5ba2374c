"""Robot models: how a robot moves under an action, in the terms the decision needs.

The decision (:mod:`rlorca.decision`, and its compiled twin ``rlorca/_kernel.c``) meets the
robot only through :class:`RobotModel`. Three models, by name (:data:`MODELS`):

* ``bicycle``: the paper's kinematic bicycle (:class:`BicycleParams`, a small car);
* ``unicycle``: differential drive, turning on the spot (:class:`UnicycleParams`);
* ``double-integrator``: holonomic with inertia (:class:`DoubleIntegratorParams`, a drone in
  a plane).

Every model's state starts ``[x, y, heading, speed]`` (:data:`POSITION`, :data:`HEADING`,
:data:`SPEED`), what the observation frame, the recovery, the dashboard and the run's
``final_states`` read; a model may keep more after them. Its action is two numbers, the
turning one first. A fleet of several models and radii is a :class:`rlorca.dynamics.fleet.Fleet`.
docs/algorithm.md ("Adding a robot model") says what a new one brings.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np

from rlorca.dynamics.bicycle import BicycleParams
from rlorca.dynamics.double_integrator import DoubleIntegratorParams
from rlorca.dynamics.unicycle import UnicycleParams

POSITION = slice(0, 2)  # every model's state starts with the centroid [m]
HEADING = 2  # state index of the heading [rad] that the observation frame turns with
SPEED = 3  # state index of the speed [m/s] along the heading

MODELS = {cls.name: cls for cls in (BicycleParams, UnicycleParams, DoubleIntegratorParams)}
"""Every robot model by its name (``--dynamics``, scenario files, policy files)."""


class RobotModel(Protocol):
    """What the decision asks of a robot. States are ``(N, S)`` with :data:`POSITION` and
    :data:`HEADING` where stated above; actions ``(N, 2)`` physical, and ``action_scale``
    times a normalised action in the box ``[-1, 1]^2`` (the policy's and the QP's units)."""

    name: str  #: the model's name in :data:`MODELS`
    radius: float  #: [m] the disc that bounds the robot
    max_speed: float  #: [m/s]
    min_speed: float  #: [m/s] <= 0; below 0 the robot can reverse (backing off)

    @property
    def min_turn_radius(self) -> float:
        """[m] the tightest circle it drives forward on (0: it turns on the spot)."""

    @property
    def action_scale(self) -> np.ndarray:
        """``(2,)`` the physical action of a normalised action (1, 1)."""

    def action_box(self, states: np.ndarray, dt: float, floor=0.0, ceiling=None) -> tuple[np.ndarray, np.ndarray]:
        """Normalised bounds ``(lo, hi) (N, 2)`` that keep the speed in [floor, ceiling]."""

    def velocity_jacobian(self, states: np.ndarray, actions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``A_v (N, 2, 2)``, ``b_v (N, 2)``: next mean velocity ~= A_v a + b_v near ``actions``."""

    def step(self, states: np.ndarray, actions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Next states and the mean velocities over the step."""

    def step_one(self, state, action, dt: float) -> tuple[tuple[float, ...], tuple[float, float]]:
        """:meth:`step` of one robot in Python floats (``state``, ``action`` sequences of
        floats): the next state and the mean velocity, as tuples."""

    def park(self, states: np.ndarray, decel: float, lo: np.ndarray, hi: np.ndarray, dt: float) -> np.ndarray:
        """Physical actions that brake to a standstill at ``decel``, inside the box."""

    def brake(self, states: np.ndarray, dt: float) -> np.ndarray:
        """Physical actions that stop soonest without reversing (the runtime's stale-data brake)."""

    def track(self, states: np.ndarray, desired: np.ndarray, dt: float) -> np.ndarray:
        """Physical actions towards the velocities ``desired (N, 2)`` (the ``orca`` baseline)."""


def model_names() -> str:
    """The models' names, for messages."""
    return ", ".join(MODELS)


def make_model(name: str, **overrides) -> RobotModel:
    """The model called ``name`` with its defaults, some replaced by ``overrides`` (e.g.
    ``radius``); an unknown name or parameter is a ValueError that lists the known ones."""
    cls = MODELS.get(name)
    if cls is None:
        raise ValueError(f"unknown robot model {name!r}; choose one of {model_names()}")
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"{name} has no parameter {unknown[0]!r}; it has {', '.join(sorted(fields))}")
    return cls(**overrides)


def model_name(model) -> str:
    """The name of ``model`` (an instance of one of :data:`MODELS`)."""
    name = getattr(model, "name", None)
    if MODELS.get(name) is not type(model):
        raise TypeError(f"{type(model).__name__} is not one of the robot models ({model_names()})")
    return name


def heading_velocity(states: np.ndarray) -> np.ndarray:
    """[m/s] ``v (cos psi, sin psi)``: the velocity along the heading, what a robot shows
    before its first step, when no mean velocity exists yet (for the double integrator the
    velocity itself)."""
    states = np.asarray(states, dtype=float)
    psi, v = states[..., HEADING], states[..., SPEED]
    return np.stack([v * np.cos(psi), v * np.sin(psi)], axis=-1)


def roll_forward(robot: RobotModel, state, velocity, pending, dt: float):
    """``(state, velocity)`` of one robot after the physical actions ``pending`` (a sequence
    of pairs, one per step of ``dt`` [s]), each step the model's ``step_one`` (Python floats);
    as given if there are none. An agent process's prediction of its own state when its
    answer lands ``len(pending)`` ticks after its view (swarm.runtime.agent); the compiled
    decision does the same sums (rlorca/_one_agent.h, a test holds them equal bit for bit)."""
    for action in pending:
        state, velocity = robot.step_one(state, action, dt)
    return state, velocity


__all__ = ["BicycleParams", "DoubleIntegratorParams", "HEADING", "MODELS", "POSITION", "RobotModel", "SPEED",
           "UnicycleParams", "heading_velocity", "make_model", "model_name", "model_names",
           "roll_forward"]

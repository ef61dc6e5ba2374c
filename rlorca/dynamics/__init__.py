"""Robot models: how a robot moves under an action, in the terms the decision needs.

The decision (:mod:`rlorca.decision`, and its compiled twin ``rlorca/_kernel.c``) meets the
robot only through :class:`RobotModel`; the kinematic bicycle of :mod:`rlorca.dynamics.bicycle`
(:class:`BicycleParams`) is the one model today. docs/algorithm.md ("Adding a robot model")
says what a new one brings.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from rlorca.dynamics.bicycle import BicycleParams

POSITION = slice(0, 2)  # every model's state starts with the centroid [m]
HEADING = 2  # state index of the heading [rad] that the observation frame turns with


class RobotModel(Protocol):
    """What the decision asks of a robot. States are ``(N, S)`` with :data:`POSITION` and
    :data:`HEADING` where stated above; actions ``(N, 2)`` physical, and ``action_scale``
    times a normalised action in the box ``[-1, 1]^2`` (the policy's and the QP's units)."""

    radius: float  #: [m] the disc that bounds the robot
    max_speed: float  #: [m/s]
    min_speed: float  #: [m/s] <= 0; below 0 the robot can reverse (backing off)

    @property
    def action_scale(self) -> np.ndarray:
        """``(2,)`` the physical action of a normalised action (1, 1)."""

    def action_box(self, states: np.ndarray, dt: float, floor=0.0, ceiling=None) -> tuple[np.ndarray, np.ndarray]:
        """Normalised bounds ``(lo, hi) (N, 2)`` that keep the speed in [floor, ceiling]."""

    def velocity_jacobian(self, states: np.ndarray, actions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``A_v (N, 2, 2)``, ``b_v (N, 2)``: next mean velocity ~= A_v a + b_v near ``actions``."""

    def step(self, states: np.ndarray, actions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Next states and the mean velocities over the step."""

    def park(self, states: np.ndarray, decel: float, lo: np.ndarray, hi: np.ndarray, dt: float) -> np.ndarray:
        """Physical actions that brake to a standstill at ``decel``, inside the box."""

    def track(self, states: np.ndarray, desired: np.ndarray, dt: float) -> np.ndarray:
        """Physical actions towards the velocities ``desired (N, 2)`` (the ``orca`` baseline)."""


__all__ = ["BicycleParams", "HEADING", "POSITION", "RobotModel"]

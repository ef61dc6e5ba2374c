"""Differential drive (a unicycle): a robot that drives along its heading and turns on the spot.

State per agent, shape ``(..., 4)``: ``[x, y, psi, v]``, the centre position [m], the heading
[rad] and the forward speed [m/s] (the layout every model shares, :mod:`rlorca.dynamics`).
Action, shape ``(..., 2)``: ``[omega, a]``, the yaw rate [rad/s] and the longitudinal
acceleration [m/s^2]. The turning command comes first in every model's action, so that the
policy's first output and the QP's ``steer_weight`` mean "turn" whatever the robot.

Continuous model (a differential-drive base, wheel speeds folded into ``v`` and ``omega``)::

    x' = v cos(psi)      y' = v sin(psi)      psi' = omega      v' = a

Discrete step under a zero-order hold: the heading turns by ``omega dt``; the distance
travelled is the integral of the (clipped) speed ramp, as for the bicycle; the centre moves
along the chord of a circular arc of that length and heading change. At constant speed that
is the exact solution (the robot stays on its circle to rounding); while the speed changes
under a turn, the true path is a clothoid-like curve and the chord differs from it by
O(a omega dt^3) (below 1e-4 m per step at full acceleration and yaw rate). At ``v = 0`` the
robot turns on the spot: the heading changes and the centre does not move.

The velocity the robot shows to others is its mean velocity over the step, ``(p_{k+1} -
p_k) / dt``; :meth:`UnicycleParams.velocity_jacobian` linearises it in the action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rlorca.dynamics.bicycle import DT, _distance_one, _distance_travelled, _sinc, _sinc_derivative, accel_bounds

X, Y, PSI, V = range(4)  # state layout
YAW, ACCEL = range(2)  # action layout


@dataclass(frozen=True)
class UnicycleParams:
    """A TurtleBot-class differential-drive base at this project's scale.

    Radius 0.25 m and top speed 1 m/s as the bicycle, so that the two share scenarios and
    results (a Kobuki/TurtleBot 2 base is 0.18 m in radius and drives 0.7 m/s; a Clearpath
    Jackal 0.25 m half-width at up to 2 m/s). Yaw rate 2 rad/s: below the Kobuki's 3.1 rad/s
    (180 deg/s) and a TurtleBot 3's 2.8 rad/s, what a base carrying a load turns at. 2 m/s^2
    as the bicycle's (the same stopping distance, 0.25 m from 1 m/s). It reverses at up to
    0.3 m/s, as the bicycle does, only while backing off (:mod:`rlorca.recovery`).
    """

    name: ClassVar[str] = "unicycle"

    radius: float = 0.25
    """[m] radius of the disc that bounds the robot."""
    max_speed: float = 1.0
    """[m/s] top speed; the speed stays in [min_speed, max_speed]."""
    min_speed: float = -0.3
    """[m/s] lowest speed, <= 0 (reversing)."""
    max_yaw_rate: float = 2.0
    """[rad/s] |omega| <= max_yaw_rate."""
    max_accel: float = 2.0
    """[m/s^2] |a| <= max_accel, for speeding up and braking alike."""

    def __post_init__(self) -> None:
        for name in ("radius", "max_speed", "max_yaw_rate", "max_accel"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"UnicycleParams.{name} must be a positive number, got {value!r}")
        if not (isinstance(self.min_speed, (int, float)) and np.isfinite(self.min_speed) and self.min_speed <= 0.0):
            raise ValueError(f"UnicycleParams.min_speed must be a number <= 0, got {self.min_speed!r}")

    @property
    def min_turn_radius(self) -> float:
        """[m] 0: it turns on the spot."""
        return 0.0

    @property
    def action_scale(self) -> np.ndarray:
        """[rad/s, m/s^2] the physical action of a normalised action (1, 1)."""
        return np.array([self.max_yaw_rate, self.max_accel])

    def action_box(self, states, dt: float, floor=0.0, ceiling=None):
        """Normalised bounds ``(lo, hi) (N, 2)``: any yaw rate, and the accelerations that keep
        the speed in [``floor``, ``ceiling``] (:func:`rlorca.dynamics.bicycle.accel_bounds`)."""
        a_lo, a_hi = accel_bounds(states, self, dt, floor, ceiling)
        ones = np.ones_like(a_lo)
        return (np.stack([-ones, a_lo / self.max_accel], axis=-1),
                np.stack([ones, a_hi / self.max_accel], axis=-1))

    def _parts(self, states, actions, dt):
        states = np.asarray(states, dtype=float)
        actions = np.asarray(actions, dtype=float)
        omega = np.clip(actions[..., YAW], -self.max_yaw_rate, self.max_yaw_rate)
        accel = np.clip(actions[..., ACCEL], -self.max_accel, self.max_accel)
        speed = np.clip(states[..., V], self.min_speed, self.max_speed)
        dist, ddist, end_speed = _distance_travelled(speed, accel, self, dt)
        half = 0.5 * omega * dt  # half the heading change [rad]
        return states, omega, accel, dist, ddist, end_speed, half

    def step(self, states, actions, dt: float = DT):
        """Next states ``(..., 4)`` and mean velocities ``(..., 2)`` [m/s] under ``actions``
        (clipped to the bounds first)."""
        states, _, _, dist, _, end_speed, half = self._parts(states, actions, dt)
        chord = dist * _sinc(half)
        theta = states[..., PSI] + half
        dx, dy = chord * np.cos(theta), chord * np.sin(theta)
        nxt = np.stack([states[..., X] + dx, states[..., Y] + dy, states[..., PSI] + 2.0 * half, end_speed], axis=-1)
        return nxt, np.stack([dx, dy], axis=-1) / dt

    def step_one(self, state, action, dt: float = DT):
        """:meth:`step` of one robot in Python floats: ``(next state, mean velocity)``, tuples
        (an agent's roll-forward, :func:`rlorca.dynamics.roll_forward`). The same formulas;
        equal to :meth:`step` to rounding (``sin(h) / h`` for numpy's ``sinc``; a test)."""
        x, y, psi, v = state
        omega = -self.max_yaw_rate if action[YAW] < -self.max_yaw_rate else \
            self.max_yaw_rate if action[YAW] > self.max_yaw_rate else float(action[YAW])
        accel = -self.max_accel if action[ACCEL] < -self.max_accel else \
            self.max_accel if action[ACCEL] > self.max_accel else float(action[ACCEL])
        speed = self.min_speed if v < self.min_speed else self.max_speed if v > self.max_speed else float(v)
        dist, end_speed = _distance_one(speed, accel, self.min_speed, self.max_speed, dt)
        half = 0.5 * omega * dt  # half the heading change [rad]
        chord = dist * (math.sin(half) / half if half != 0.0 else 1.0)
        theta = psi + half
        dx, dy = chord * math.cos(theta), chord * math.sin(theta)
        return (x + dx, y + dy, psi + 2.0 * half, end_speed), (dx / dt, dy / dt)

    def velocity_jacobian(self, states, actions, dt: float = DT):
        """``A_v (..., 2, 2)`` [m/s per rad/s, m/s per m/s^2], ``b_v (..., 2)`` [m/s]: the next
        mean velocity ~= A_v a + b_v around ``actions`` (physical), exact there."""
        states, omega, accel, dist, ddist, _, half = self._parts(states, actions, dt)
        sinc, dsinc = _sinc(half), _sinc_derivative(half)
        chord = dist * sinc
        chord_w = dist * dsinc * 0.5 * dt  # d chord / d omega
        chord_a = ddist * sinc
        theta = states[..., PSI] + half
        unit = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
        col_w = (chord_w[..., None] * unit + (chord * 0.5 * dt)[..., None] * normal) / dt
        col_a = chord_a[..., None] * unit / dt
        jac = np.stack([col_w, col_a], axis=-1)
        velocity = chord[..., None] * unit / dt
        offset = velocity - np.einsum("...ij,...j->...i", jac, np.stack([omega, accel], axis=-1))
        return jac, offset

    def park(self, states, decel: float, lo, hi, dt: float):
        """Physical actions ``(N, 2)``: no turning, braking towards standing at ``decel``
        [m/s^2], inside the normalised box ``lo, hi``."""
        stop = np.clip(np.clip(-np.asarray(states, dtype=float)[..., V] / dt, -decel, decel),
                       lo[..., 1] * self.max_accel, hi[..., 1] * self.max_accel)
        return np.stack([np.zeros_like(stop), stop], axis=-1)

    def brake(self, states, dt: float = DT):
        """The hardest stop without reversing, no turning: actions ``(..., 2)``."""
        accel = np.clip(-np.asarray(states, dtype=float)[..., V] / dt, -self.max_accel, self.max_accel)
        return np.stack([np.zeros_like(accel), accel], axis=-1)

    def track(self, states, desired, dt: float):
        """Physical actions towards the velocities ``desired (N, 2)`` [m/s] (the ``orca``
        baseline's controller): turn to the desired direction within the step where the yaw
        rate allows, and drive at the desired speed times the cosine of the heading error
        (none while facing away: it turns on the spot first)."""
        from rlorca.tracking import wrap_angle

        states = np.asarray(states, dtype=float)
        desired = np.asarray(desired, dtype=float)
        speed_des = np.hypot(desired[..., 0], desired[..., 1])
        error = np.where(speed_des > 1e-9,
                         wrap_angle(np.arctan2(desired[..., 1], desired[..., 0]) - states[..., PSI]), 0.0)
        omega = np.clip(error / dt, -self.max_yaw_rate, self.max_yaw_rate)
        target = speed_des * np.maximum(np.cos(error), 0.0)
        lo, hi = accel_bounds(states, self, dt)
        accel = np.clip((target - states[..., V]) / dt, lo, hi)
        return np.stack([omega, accel], axis=-1)

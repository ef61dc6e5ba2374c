"""A double integrator: a holonomic robot with inertia (a drone held at one height, an
omnidirectional base), accelerating in any direction up to a bound on the norm.

State per agent, shape ``(..., 4)``: ``[x, y, psi, v]``, the position [m], the direction of
motion [rad] and the speed [m/s] >= 0: the velocity ``v (cos psi, sin psi)`` in polar form,
in the layout every model shares (:mod:`rlorca.dynamics`), so that "heading" is the
direction of motion wherever a heading is shown or used (the observation frame, the
dashboard). At rest the direction of the last motion is kept, so the frame does not jump.

Action, shape ``(..., 2)``: ``[a_lat, a_lon]`` [m/s^2], the acceleration across and along the
direction of motion (the turning component first, as in every model), with
``|a| <= max_accel``: the step scales a longer action back onto that disc. The decision and the
policy choose inside the largest square in it (:meth:`DoubleIntegratorParams.action_box`).

Continuous model ``p'' = a``; discrete step under a zero-order hold, with the velocity
``w = v (cos psi, sin psi)``::

    w_end = w + dt (a_lon u + a_lat n)          # u, n: along and across the motion
    w_end <- w_end min(1, max_speed / |w_end|)   # the speed limit, at the end of the step
    p_{k+1} = p_k + dt (w + w_end) / 2          # exact for constant acceleration

so the mean velocity ``(w + w_end) / 2`` is linear in the action inside both limits, and the
velocity Jacobian there is exact everywhere, not only at the linearisation point (at the speed
limit it keeps that slope: :meth:`DoubleIntegratorParams.velocity_jacobian` says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rlorca.dynamics.bicycle import DT, accel_bounds

X, Y, PSI, V = range(4)  # state layout
SQUARE = 0.5**0.5  # half-width of the largest square inside the unit disc: the normalised action box
LAT, LON = range(2)  # action layout
_TINY = 1e-12  # [m/s] below this an end velocity has no direction: the heading is kept


@dataclass(frozen=True)
class DoubleIntegratorParams:
    """A small drone or omnidirectional base at this project's scale.

    Radius 0.25 m and top speed 1 m/s as the bicycle (a Crazyflie-class quadrotor swarm is
    flown indoors at about 1 m/s; its disc with propeller guards is smaller, a DJI Tello's
    about 0.1 m in radius); 2 m/s^2 in any direction, the bicycle's braking (it stops from
    1 m/s within 0.25 m, as every model does, when it brakes as hard as it can; the decision
    keeps to 1.41 m/s^2 on each axis, :meth:`action_box`). It cannot "reverse": braking
    through standstill turns the direction of motion round.
    """

    name: ClassVar[str] = "double-integrator"

    radius: float = 0.25
    """[m] radius of the disc that bounds the robot."""
    max_speed: float = 1.0
    """[m/s] top speed, |w| <= max_speed."""
    max_accel: float = 2.0
    """[m/s^2] |a| <= max_accel."""

    def __post_init__(self) -> None:
        for name in ("radius", "max_speed", "max_accel"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"DoubleIntegratorParams.{name} must be a positive number, got {value!r}")

    @property
    def min_speed(self) -> float:
        """[m/s] 0: the speed is a norm; backing off only brakes it to a standstill."""
        return 0.0

    @property
    def min_turn_radius(self) -> float:
        """[m] 0: it changes direction at rest."""
        return 0.0

    @property
    def action_scale(self) -> np.ndarray:
        """[m/s^2] the physical action of a normalised action (1, 1) (before the disc)."""
        return np.array([self.max_accel, self.max_accel])

    def action_box(self, states, dt: float, floor=0.0, ceiling=None):
        """Normalised bounds ``(lo, hi) (N, 2)``, inside the largest square that fits in the
        disc ``|a| <= max_accel`` (each axis to ``max_accel / sqrt 2``, :data:`SQUARE`):
        sideways any of it, and along the motion those that keep the speed in [``floor``,
        ``ceiling``] over the step.

        The square, not the disc's bounding box: the policy and the safety QP choose an action
        in this box, and the QP counts on the velocity it predicts for that action. A corner of
        the bounding box, ``(max_accel, max_accel)``, is scaled back by the step to 71 % of
        itself, so the QP would count on 41 % more velocity change than the robot makes; in
        crowds, where the QP is infeasible and its soft version pushes to those corners, that
        was the double integrator's contacts (random 20, seed 0: 6 contacts, 0.22 m deep).
        Inside the square every action is applied as chosen. The price: the decision brakes
        and turns at up to 1.41 m/s^2 (of the robot's 2), stopping from 1 m/s in 0.35 m."""
        a_lo, a_hi = accel_bounds(states, self, dt, np.maximum(floor, 0.0), ceiling)
        lo = np.clip(a_lo / self.max_accel, -SQUARE, SQUARE)
        hi = np.clip(a_hi / self.max_accel, lo, SQUARE)
        side = np.full_like(lo, SQUARE)
        return np.stack([-side, lo], axis=-1), np.stack([side, hi], axis=-1)

    def _clip_accel(self, actions):
        """The action on the disc ``|a| <= max_accel`` and its derivative ``(..., 2, 2)``."""
        actions = np.asarray(actions, dtype=float)
        norm = np.hypot(actions[..., 0], actions[..., 1])
        over = norm > self.max_accel
        safe = np.where(over, norm, 1.0)
        k = np.where(over, self.max_accel / safe, 1.0)
        clipped = actions * k[..., None]
        hat = actions / safe[..., None]
        eye = np.broadcast_to(np.eye(2), actions.shape + (2,))
        d = k[..., None, None] * (eye - np.where(over, 1.0, 0.0)[..., None, None] * hat[..., :, None] * hat[..., None, :])
        return clipped, d

    def _end_velocity(self, states, accel, dt):
        """The velocities ``w`` and ``w_end`` (clipped to ``max_speed``), the frame ``(u, n)``
        and the derivative of the clip ``(..., 2, 2)``."""
        states = np.asarray(states, dtype=float)
        psi = states[..., PSI]
        speed = np.clip(states[..., V], 0.0, self.max_speed)
        u = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        n = np.stack([-np.sin(psi), np.cos(psi)], axis=-1)
        w = speed[..., None] * u
        raw = w + dt * (accel[..., LON, None] * u + accel[..., LAT, None] * n)
        norm = np.hypot(raw[..., 0], raw[..., 1])
        over = norm > self.max_speed
        safe = np.where(over, norm, 1.0)
        k = np.where(over, self.max_speed / safe, 1.0)
        hat = raw / safe[..., None]
        eye = np.broadcast_to(np.eye(2), raw.shape + (2,))
        d = k[..., None, None] * (eye - np.where(over, 1.0, 0.0)[..., None, None] * hat[..., :, None] * hat[..., None, :])
        return states, w, raw * k[..., None], u, n, d

    def step(self, states, actions, dt: float = DT):
        """Next states ``(..., 4)`` and mean velocities ``(..., 2)`` [m/s]."""
        accel, _ = self._clip_accel(actions)
        states, w, w_end, u, _, _ = self._end_velocity(states, accel, dt)
        mean = 0.5 * (w + w_end)
        end_speed = np.hypot(w_end[..., 0], w_end[..., 1])
        # the turn of the direction of motion, measured from psi so the heading stays continuous
        along = np.einsum("...i,...i->...", w_end, u)
        across = u[..., 0] * w_end[..., 1] - u[..., 1] * w_end[..., 0]
        psi = states[..., PSI] + np.where(end_speed > _TINY, np.arctan2(across, along), 0.0)
        nxt = np.stack([states[..., X] + dt * mean[..., 0], states[..., Y] + dt * mean[..., 1], psi, end_speed],
                       axis=-1)
        return nxt, mean

    def step_one(self, state, action, dt: float = DT):
        """:meth:`step` of one robot in Python floats: ``(next state, mean velocity)``, tuples
        (an agent's roll-forward, :func:`rlorca.dynamics.roll_forward`). The same formulas,
        each norm ``sqrt(x * x + y * y)`` (numpy's ``hypot`` rounds otherwise): equal to
        :meth:`step` to rounding (a test)."""
        x, y, psi, v = state
        a_lat, a_lon = float(action[LAT]), float(action[LON])
        norm = math.sqrt(a_lat * a_lat + a_lon * a_lon)
        if norm > self.max_accel:  # onto the disc |a| <= max_accel
            k = self.max_accel / norm
            a_lat, a_lon = a_lat * k, a_lon * k
        speed = 0.0 if v < 0.0 else self.max_speed if v > self.max_speed else float(v)
        ux, uy, nx, ny = math.cos(psi), math.sin(psi), -math.sin(psi), math.cos(psi)
        wx, wy = speed * ux, speed * uy
        ex, ey = wx + dt * (a_lon * ux + a_lat * nx), wy + dt * (a_lon * uy + a_lat * ny)
        raw = math.sqrt(ex * ex + ey * ey)
        if raw > self.max_speed:  # the speed limit, at the end of the step
            k = self.max_speed / raw
            ex, ey = ex * k, ey * k
        mx, my = 0.5 * (wx + ex), 0.5 * (wy + ey)
        end_speed = math.sqrt(ex * ex + ey * ey)
        along, across = ex * ux + ey * uy, ux * ey - uy * ex
        turn = math.atan2(across, along) if end_speed > _TINY else 0.0
        return (x + dt * mx, y + dt * my, psi + turn, end_speed), (mx, my)

    def velocity_jacobian(self, states, actions, dt: float = DT):
        """``A_v (..., 2, 2)`` [m/s per m/s^2], ``b_v (..., 2)`` [m/s]: the next mean velocity
        ~= A_v a + b_v around ``actions``; exact at ``actions`` and, inside both limits, everywhere.

        The slope is that of the step **below the speed limit**, also where ``actions`` push
        the end velocity onto it. There the derivative of the speed clip is the projection
        across the motion (``_end_velocity``'s), blind to every change of speed: linearised
        with it, braking looks useless to the safety QP, which then never brakes (twelve
        double integrators on a circle, all at top speed and pushing sideways, closed in on
        the centre for 1.8 s under relaxed QPs and touched 0.22 m deep). The action box
        already keeps the acceleration along the motion from raising the speed
        (:meth:`action_box`), so the clip only trims the second-order gain of a sideways push
        at top speed, ``|w + dt a| - max_speed <= (dt a_lat)^2 / (2 max_speed)`` (2.5 mm/s at
        the defaults and the box's largest sideways push, half of it in the mean velocity): the
        slope below the limit is the derivative of every action the box allows but that
        sliver."""
        actions = np.asarray(actions, dtype=float)
        accel, d_accel = self._clip_accel(actions)
        _, w, w_end, u, n, _ = self._end_velocity(states, accel, dt)
        frame = np.stack([n, u], axis=-1)  # columns: d raw / d a_lat, d raw / d a_lon, per dt
        jac = 0.5 * dt * np.einsum("...jk,...kl->...jl", frame, d_accel)
        offset = 0.5 * (w + w_end) - np.einsum("...ij,...j->...i", jac, actions)
        return jac, offset

    def park(self, states, decel: float, lo, hi, dt: float):
        """Physical actions ``(N, 2)``: braking along the motion towards standing at
        ``decel`` [m/s^2], inside the normalised box."""
        stop = np.clip(np.clip(-np.asarray(states, dtype=float)[..., V] / dt, -decel, decel),
                       lo[..., 1] * self.max_accel, hi[..., 1] * self.max_accel)
        return np.stack([np.zeros_like(stop), stop], axis=-1)

    def brake(self, states, dt: float = DT):
        """The hardest stop: actions ``(..., 2)``."""
        accel = np.clip(-np.asarray(states, dtype=float)[..., V] / dt, -self.max_accel, self.max_accel)
        return np.stack([np.zeros_like(accel), accel], axis=-1)

    def track(self, states, desired, dt: float):
        """Physical actions towards the velocities ``desired (N, 2)`` [m/s]: the acceleration
        that reaches them within the step, on the disc (the ``orca`` baseline's controller)."""
        states = np.asarray(states, dtype=float)
        desired = np.asarray(desired, dtype=float)
        psi, speed = states[..., PSI], np.clip(states[..., V], 0.0, self.max_speed)
        ux, uy = np.cos(psi), np.sin(psi)
        ax = (desired[..., 0] - speed * ux) / dt
        ay = (desired[..., 1] - speed * uy) / dt
        accel, _ = self._clip_accel(np.stack([-uy * ax + ux * ay, ux * ax + uy * ay], axis=-1))
        return accel

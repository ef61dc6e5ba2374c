"""Kinematic bicycle model (paper eq. (bicycle); Rajamani 2011, Sec. 2.2).

State per agent, shape ``(..., 4)``: ``[x, y, psi, v]``, the centroid position [m], the
inertial heading [rad] and the speed [m/s]. Action, shape ``(..., 2)``: ``[delta, a]``, the
front steering angle [rad] and the longitudinal acceleration [m/s^2].

Continuous model::

    x' = v cos(psi + beta)       y' = v sin(psi + beta)
    psi' = v sin(beta) / l_r     v' = a
    beta = atan(l_r / (l_f + l_r) tan(delta))      # slip angle at the centroid

Integrator: the exact discretisation under a zero-order hold. With delta held for a step,
beta is constant, so the centroid moves on a circle of radius ``l_r / sin(beta)`` whatever
the speed profile; the distance travelled is the integral of the (clipped) speed ramp. The
step therefore moves the centroid along the chord of that arc, with no truncation error:
a bicycle on a constant-radius turn stays on its circle to rounding, and a straight run at
constant speed covers exactly ``v * t``. (Euler would spiral outwards on a turn; RK4 costs four
evaluations for what one closed form gives exactly.)

Speed stays in ``[min_speed, max_speed]``; a negative ``min_speed`` lets the robot reverse
(the kinematics are the same with ``v < 0``: it backs along the same arc).

The velocity an agent shows to others is its mean velocity over the last step,
``(p_{k+1} - p_k) / dt`` (:func:`step` returns it). That is the quantity ORCA's half-planes
constrain, and the one :func:`velocity_jacobian` linearises (paper eq. (linear)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import math

import numpy as np

DT = 0.05  # [s] the paper's discretisation time step (20 Hz)

X, Y, PSI, V = range(4)  # state layout
STEER, ACCEL = range(2)  # action layout


@dataclass(frozen=True)
class BicycleParams:
    """A small car-like robot, about 0.45 m long and 0.3 m wide, bounded by one disc.

    The defaults are those of a 1:10-scale research car slowed down for crowds (F1TENTH-like
    wheelbase and steering lock, a walking-pace speed limit).
    """

    name: ClassVar[str] = "bicycle"

    l_f: float = 0.15
    """[m] centroid to front axle (paper's l_f)."""
    l_r: float = 0.15
    """[m] centroid to rear axle (paper's l_r)."""
    radius: float = 0.25
    """[m] radius of the disc that bounds the robot; collisions are disc overlaps."""
    max_speed: float = 1.0
    """[m/s] top speed; the speed stays in [min_speed, max_speed]."""
    min_speed: float = -0.3
    """[m/s] lowest speed, <= 0: the robot can reverse this fast. Only the recovery manoeuvre
    (:mod:`rlorca.recovery`) uses it; everything else drives forward (see ``accel_bounds``)."""
    max_steer: float = 0.5
    """[rad] steering lock, |delta| <= max_steer (about 28.6 degrees)."""
    max_accel: float = 2.0
    """[m/s^2] |a| <= max_accel, for speeding up and braking alike."""

    def __post_init__(self) -> None:
        for name in ("l_f", "l_r", "radius", "max_speed", "max_steer", "max_accel"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"BicycleParams.{name} must be a positive number, got {value!r}")
        if not (np.isfinite(self.min_speed) and self.min_speed <= 0.0):
            raise ValueError(f"BicycleParams.min_speed must be a number <= 0, got {self.min_speed!r}")
        if self.max_steer >= np.pi / 2:
            raise ValueError(f"BicycleParams.max_steer must be below pi/2 rad, got {self.max_steer}")

    @property
    def wheelbase(self) -> float:
        """[m] l_f + l_r."""
        return self.l_f + self.l_r

    @property
    def max_slip(self) -> float:
        """[rad] the slip angle beta at full steering lock."""
        return float(np.arctan(self.l_r / self.wheelbase * np.tan(self.max_steer)))

    @property
    def min_turn_radius(self) -> float:
        """[m] radius of the centroid's circle at full steering lock, l_r / sin(beta_max)."""
        return self.l_r / np.sin(self.max_slip)

    @property
    def action_scale(self) -> np.ndarray:
        """[rad, m/s^2] the physical action for a normalised action of (1, 1)."""
        return np.array([self.max_steer, self.max_accel])

    # The robot-model interface (rlorca.dynamics.RobotModel), as the decision uses it.

    def action_box(self, states: np.ndarray, dt: float, floor=0.0, ceiling=None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(lo, hi) (N, 2)`` on the normalised action: full steering, and the
        accelerations that keep the speed in [``floor``, ``ceiling``] over the next step
        (:func:`accel_bounds`)."""
        a_lo, a_hi = accel_bounds(states, self, dt, floor, ceiling)
        ones = np.ones_like(a_lo)
        return (np.stack([-ones, a_lo / self.max_accel], axis=-1),
                np.stack([ones, a_hi / self.max_accel], axis=-1))

    def velocity_jacobian(self, states: np.ndarray, actions: np.ndarray, dt: float):
        """:func:`velocity_jacobian` of this robot."""
        return velocity_jacobian(states, actions, self, dt)

    def step(self, states: np.ndarray, actions: np.ndarray, dt: float):
        """:func:`step` of this robot."""
        return step(states, actions, self, dt)

    def step_one(self, state: tuple[float, float, float, float], action: tuple[float, float],
                 dt: float) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
        """:func:`step_one` of this robot."""
        return step_one(state, action, self, dt)

    def park(self, states: np.ndarray, decel: float, lo: np.ndarray, hi: np.ndarray, dt: float) -> np.ndarray:
        """Physical actions ``(N, 2)`` that brake towards standing still at ``decel`` [m/s^2]
        (from either side when the robot can reverse), straight wheels, inside the normalised
        box ``lo, hi (N, 2)``."""
        stop = np.clip(np.clip(-np.asarray(states, dtype=float)[..., V] / dt, -decel, decel),
                       lo[..., 1] * self.max_accel, hi[..., 1] * self.max_accel)
        return np.stack([np.zeros_like(stop), stop], axis=-1)

    def brake(self, states: np.ndarray, dt: float = DT) -> np.ndarray:
        """:func:`brake` of this robot (the runtime's stale-data brake)."""
        return brake(states, self, dt)

    def track(self, states: np.ndarray, desired: np.ndarray, dt: float) -> np.ndarray:
        """Physical actions that steer towards the velocities ``desired (N, 2)`` [m/s] (the
        ``orca`` baseline's controller, :func:`rlorca.tracking.track_velocity`)."""
        from rlorca.tracking import track_velocity  # it builds on this module

        return track_velocity(states, desired, self, dt)


def slip_angle(steer: np.ndarray, params: BicycleParams) -> np.ndarray:
    """[rad] beta = atan(l_r / (l_f + l_r) tan(delta)), paper eq. (bicycle e)."""
    return np.arctan(params.l_r / params.wheelbase * np.tan(steer))


def _sinc(h: np.ndarray) -> np.ndarray:
    """sin(h) / h, with the limit 1 at h = 0."""
    return np.sinc(h / np.pi)


def _sinc_derivative(h: np.ndarray) -> np.ndarray:
    """d/dh (sin h / h), evaluated by its Taylor series near 0 where the closed form cancels."""
    small = np.abs(h) < 1e-3
    safe = np.where(small, 1.0, h)
    closed = (safe * np.cos(safe) - np.sin(safe)) / safe**2
    series = -h / 3.0 + h**3 / 30.0
    return np.where(small, series, closed)


def _distance_travelled(speed, accel, params: BicycleParams, dt: float):
    """Signed arc length [m] over one step of a speed ramp clipped to [min_speed,
    max_speed], its derivative with respect to the acceleration [s^2], and the end speed."""
    v_min, v_max = params.min_speed, params.max_speed
    ramp_end = speed + accel * dt
    end_speed = np.clip(ramp_end, v_min, v_max)
    over = ramp_end > v_max  # reaches top speed within the step
    under = ramp_end < v_min  # reaches the lowest speed (0: stops) within the step
    clipped = over | under
    safe_accel = np.where(clipped, accel, 1.0)
    # Unclipped ramp: s = v dt + a dt^2 / 2.
    dist = speed * dt + 0.5 * accel * dt * dt
    ddist = np.full(np.shape(dist), 0.5 * dt * dt)
    # Reaches the bound b at t* = (b - v) / a, then holds it.
    bound = np.where(over, v_max, v_min)
    t_star = (bound - speed) / safe_accel
    dist = np.where(clipped, 0.5 * (speed + bound) * t_star + bound * (dt - t_star), dist)
    ddist = np.where(clipped, (bound - speed) ** 2 / (2.0 * safe_accel**2), ddist)
    return dist, ddist, end_speed


def step(
    states: np.ndarray, actions: np.ndarray, params: BicycleParams, dt: float = DT
) -> tuple[np.ndarray, np.ndarray]:
    """Advance ``states (..., 4)`` by one step under ``actions (..., 2)``.

    Actions are clipped to the bounds of ``params`` first. Returns ``(next_states (..., 4),
    velocities (..., 2))``, the velocity being the mean over the step [m/s].
    """
    states = np.asarray(states, dtype=float)
    steer = np.clip(actions[..., STEER], -params.max_steer, params.max_steer)
    accel = np.clip(actions[..., ACCEL], -params.max_accel, params.max_accel)
    speed = np.clip(states[..., V], params.min_speed, params.max_speed)
    beta = slip_angle(steer, params)
    dist, _, end_speed = _distance_travelled(speed, accel, params, dt)
    half_turn = 0.5 * dist * np.sin(beta) / params.l_r  # half the heading change [rad]
    chord = dist * _sinc(half_turn)
    theta = states[..., PSI] + beta + half_turn  # direction of the chord [rad]
    dx = chord * np.cos(theta)
    dy = chord * np.sin(theta)
    next_states = np.stack(
        [states[..., X] + dx, states[..., Y] + dy, states[..., PSI] + 2.0 * half_turn, end_speed],
        axis=-1,
    )
    velocities = np.stack([dx, dy], axis=-1) / dt
    return next_states, velocities


def step_one(state: tuple[float, float, float, float], action: tuple[float, float],
             params: BicycleParams, dt: float = DT) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
    """:func:`step` of one vehicle in Python floats: ``(next state, mean velocity)``.

    The same formulas, in the same order, without numpy's cost per call on arrays of one
    (an agent rolls itself forward over a few ticks before answering a stale view: about a
    tenth of :func:`step`'s time). Equal to :func:`step` to rounding (tests/test_bicycle.py
    compares them on random states, actions and parameters, clipped ones included)."""
    x, y, psi, v = state
    max_steer, max_accel, v_min, v_max = params.max_steer, params.max_accel, params.min_speed, params.max_speed
    steer, accel = float(action[STEER]), float(action[ACCEL])
    steer = -max_steer if steer < -max_steer else max_steer if steer > max_steer else steer
    accel = -max_accel if accel < -max_accel else max_accel if accel > max_accel else accel
    speed = v_min if v < v_min else v_max if v > v_max else float(v)
    l_r = params.l_r
    beta = math.atan(l_r / (params.l_f + l_r) * math.tan(steer))
    dist, end_speed = _distance_one(speed, accel, v_min, v_max, dt)
    half_turn = 0.5 * dist * math.sin(beta) / l_r
    chord = dist * (math.sin(half_turn) / half_turn if half_turn != 0.0 else 1.0)
    theta = psi + beta + half_turn
    dx, dy = chord * math.cos(theta), chord * math.sin(theta)
    return (x + dx, y + dy, psi + 2.0 * half_turn, end_speed), (dx / dt, dy / dt)


def _distance_one(speed: float, accel: float, v_min: float, v_max: float, dt: float) -> tuple[float, float]:
    """:func:`_distance_travelled` of one vehicle in Python floats: the arc length [m] and the
    end speed [m/s] (the roll-forward's, in :func:`step_one` and the other models')."""
    ramp_end = speed + accel * dt
    if ramp_end > v_max or ramp_end < v_min:  # reaches a bound at t*, then holds it
        bound = v_max if ramp_end > v_max else v_min
        t_star = (bound - speed) / accel
        return 0.5 * (speed + bound) * t_star + bound * (dt - t_star), bound
    return speed * dt + 0.5 * accel * dt * dt, ramp_end


def brake(states: np.ndarray, params: BicycleParams, dt: float = DT) -> np.ndarray:
    """Straight wheels and the deceleration that stops each vehicle of ``states (..., 4)``
    soonest without reversing: actions ``(..., 2)`` [rad, m/s^2]."""
    states = np.asarray(states, dtype=float)
    accel = np.clip(-states[..., V] / dt, -params.max_accel, params.max_accel)
    return np.stack([np.zeros_like(accel), accel], axis=-1)


def heading_velocity(states: np.ndarray) -> np.ndarray:
    """[m/s] ``v (cos psi, sin psi)``: the velocity of a robot with straight wheels, used
    before the first step, when no mean velocity exists yet."""
    states = np.asarray(states, dtype=float)
    psi, v = states[..., PSI], states[..., V]
    return np.stack([v * np.cos(psi), v * np.sin(psi)], axis=-1)


def accel_bounds(states: np.ndarray, params: BicycleParams, dt: float = DT, floor: float = 0.0,
                 ceiling=None):
    """[m/s^2] the accelerations ``(lo, hi)`` that keep the speed inside [``floor``,
    ``ceiling``] through the next step, intersected with ``[-max_accel, max_accel]``. Inside
    them the velocity is smooth in the action, so the linearisation holds.

    ``floor`` [m/s] is the lowest speed wanted: 0 (the default) drives forward only, a value
    down to ``min_speed`` allows reversing. From a speed below ``floor``, ``lo`` is the
    acceleration back towards it. ``ceiling`` [m/s] (scalar or per state; default
    ``max_speed``) is the highest: from above it, ``hi`` is the hardest braking ``lo``
    allows."""
    speed = np.clip(np.asarray(states, dtype=float)[..., V], params.min_speed, params.max_speed)
    top = params.max_speed if ceiling is None else ceiling
    lo = np.clip((floor - speed) / dt, -params.max_accel, params.max_accel)
    hi = np.maximum(np.minimum(params.max_accel, (top - speed) / dt), lo)
    return lo, hi


def velocity_jacobian(
    states: np.ndarray, actions: np.ndarray, params: BicycleParams, dt: float = DT
) -> tuple[np.ndarray, np.ndarray]:
    """Linearise the next mean velocity in the action: ``v_{k+1} ~= A_v a + b_v``.

    Paper eq. (linear), evaluated at ``states (..., 4)`` around ``actions (..., 2)``
    (physical units). Returns ``A_v (..., 2, 2)`` [m/s per rad, m/s per m/s^2] with one
    column per action component, and ``b_v (..., 2)`` [m/s], so that the model is exact at
    the linearisation point.
    """
    states = np.asarray(states, dtype=float)
    steer = np.clip(actions[..., STEER], -params.max_steer, params.max_steer)
    accel = np.clip(actions[..., ACCEL], -params.max_accel, params.max_accel)
    speed = np.clip(states[..., V], params.min_speed, params.max_speed)
    ratio = params.l_r / params.wheelbase
    beta = slip_angle(steer, params)
    dbeta = ratio / (np.cos(steer) ** 2 + ratio**2 * np.sin(steer) ** 2)  # d beta / d delta
    dist, ddist, _ = _distance_travelled(speed, accel, params, dt)
    half = 0.5 * dist * np.sin(beta) / params.l_r
    half_a = 0.5 * ddist * np.sin(beta) / params.l_r  # d half / d a
    half_d = 0.5 * dist * np.cos(beta) * dbeta / params.l_r  # d half / d delta
    sinc, dsinc = _sinc(half), _sinc_derivative(half)
    chord = dist * sinc
    chord_a = ddist * sinc + dist * dsinc * half_a
    chord_d = dist * dsinc * half_d
    theta = states[..., PSI] + beta + half
    unit = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
    col_d = (chord_d[..., None] * unit + (chord * (dbeta + half_d))[..., None] * normal) / dt
    col_a = (chord_a[..., None] * unit + (chord * half_a)[..., None] * normal) / dt
    jac = np.stack([col_d, col_a], axis=-1)
    velocity = chord[..., None] * unit / dt
    a0 = np.stack([steer, accel], axis=-1)
    offset = velocity - np.einsum("...ij,...j->...i", jac, a0)
    return jac, offset

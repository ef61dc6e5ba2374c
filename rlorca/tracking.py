"""A velocity-tracking controller for the bicycle: the ``orca`` baseline's low level.

ORCA picks a velocity as if the robot were holonomic; this turns it into steering and
acceleration, as car-like ORCA variants do with a fixed tracking controller (paper Sec. I):

* steering: the slip angle that points the velocity at the desired direction, i.e.
  ``beta* = clip(heading error, +-beta_max)``, then ``delta = atan(tan(beta*) (l_f + l_r) / l_r)``;
* speed: the desired speed times ``cos`` of the heading error, so the robot slows down
  while it turns round, but never below ``crawl`` of the desired speed (a bicycle at rest
  cannot turn); acceleration ``(v* - v) / dt``, clipped.
"""

from __future__ import annotations

import numpy as np

from rlorca.dynamics.bicycle import DT, BicycleParams, accel_bounds

CRAWL = 0.2  # fraction of the desired speed kept while the heading error exceeds 78 degrees


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """[rad] ``angle`` wrapped into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def track_velocity(
    states: np.ndarray, desired: np.ndarray, params: BicycleParams, dt: float = DT
) -> np.ndarray:
    """Physical actions ``(..., 2)`` that steer ``states (..., 4)`` towards the desired
    velocities ``(..., 2)`` [m/s]."""
    states = np.asarray(states, dtype=float)
    desired = np.asarray(desired, dtype=float)
    speed_des = np.sqrt(np.einsum("...i,...i->...", desired, desired))
    heading_des = np.arctan2(desired[..., 1], desired[..., 0])
    error = np.where(speed_des > 1e-9, wrap_angle(heading_des - states[..., 2]), 0.0)
    beta = np.clip(error, -params.max_slip, params.max_slip)
    steer = np.arctan(np.tan(beta) * params.wheelbase / params.l_r)
    target = speed_des * np.maximum(np.cos(error), CRAWL)
    lo, hi = accel_bounds(states, params, dt)
    accel = np.clip((target - states[..., 3]) / dt, lo, hi)
    return np.stack([steer, accel], axis=-1)

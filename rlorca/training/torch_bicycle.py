"""Torch twin of :mod:`rlorca.dynamics.bicycle`: the same exact zero-order-hold step, batched.

Line for line the numpy functions :func:`rlorca.dynamics.bicycle.step`,
:func:`rlorca.dynamics.bicycle.heading_velocity` and :func:`rlorca.dynamics.bicycle.accel_bounds`, on tensors
of any dtype; ``tests/test_training_twins.py`` proves that they agree. The model and its
derivation are documented in :mod:`rlorca.dynamics.bicycle`, not here.
"""

from __future__ import annotations

import math

import torch

from rlorca.dynamics.bicycle import ACCEL, DT, PSI, STEER, V, BicycleParams


def slip_angle(steer: torch.Tensor, params: BicycleParams) -> torch.Tensor:
    """[rad] beta = atan(l_r / (l_f + l_r) tan(delta))."""
    return torch.atan(params.l_r / params.wheelbase * torch.tan(steer))


def _distance_travelled(speed, accel, params: BicycleParams, dt: float):
    """Signed arc length [m] over one step of a speed ramp clipped to [min_speed, max_speed],
    and the end speed [m/s] (:func:`rlorca.dynamics.bicycle._distance_travelled` without the
    derivative)."""
    v_min, v_max = params.min_speed, params.max_speed
    ramp_end = speed + accel * dt
    end_speed = ramp_end.clamp(v_min, v_max)
    over = ramp_end > v_max
    under = ramp_end < v_min
    clipped = over | under
    safe_accel = torch.where(clipped, accel, torch.ones_like(accel))
    dist = speed * dt + 0.5 * accel * dt * dt
    bound = torch.where(over, torch.full_like(speed, v_max), torch.full_like(speed, v_min))
    t_star = (bound - speed) / safe_accel
    dist = torch.where(clipped, 0.5 * (speed + bound) * t_star + bound * (dt - t_star), dist)
    return dist, end_speed


def step_parts(x, y, psi, v, steer, accel, params: BicycleParams, dt: float = DT):
    """:func:`step` on the state and action components, each a tensor of the same shape:
    returns ``(x, y, psi, v)`` after the step and the mean velocity ``(vx, vy)``. (The
    rollout keeps its state this way: elementwise work on whole contiguous tensors is several
    times cheaper in torch than on slices of a stacked ``(..., 4)``.)"""
    steer = steer.clamp(-params.max_steer, params.max_steer)
    accel = accel.clamp(-params.max_accel, params.max_accel)
    speed = v.clamp(params.min_speed, params.max_speed)
    beta = slip_angle(steer, params)
    dist, end_speed = _distance_travelled(speed, accel, params, dt)
    half_turn = 0.5 * dist * torch.sin(beta) / params.l_r  # half the heading change [rad]
    chord = dist * torch.sinc(half_turn / math.pi)  # torch.sinc(x) = sin(pi x) / (pi x)
    theta = psi + beta + half_turn
    dx = chord * torch.cos(theta)
    dy = chord * torch.sin(theta)
    return x + dx, y + dy, psi + 2.0 * half_turn, end_speed, dx / dt, dy / dt


def step(
    states: torch.Tensor, actions: torch.Tensor, params: BicycleParams, dt: float = DT
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advance ``states (..., 4)`` under ``actions (..., 2)`` [rad, m/s^2] by one step; return
    ``(next_states (..., 4), mean velocities (..., 2))``."""
    x, y, psi, v, vx, vy = step_parts(*states.unbind(-1), actions[..., STEER], actions[..., ACCEL], params, dt)
    return torch.stack([x, y, psi, v], dim=-1), torch.stack([vx, vy], dim=-1)


def heading_velocity(states: torch.Tensor) -> torch.Tensor:
    """[m/s] ``v (cos psi, sin psi)``, the velocity shown before the first step."""
    psi, v = states[..., PSI], states[..., V]
    return torch.stack([v * torch.cos(psi), v * torch.sin(psi)], dim=-1)


def accel_bounds(states: torch.Tensor, params: BicycleParams, dt: float = DT, floor: float = 0.0):
    """[m/s^2] ``(lo, hi)``: :func:`rlorca.dynamics.bicycle.accel_bounds` (the accelerations that keep
    the speed in [floor, max_speed] over the next step, within [-max_accel, max_accel])."""
    return accel_bounds_parts(states[..., V], params, dt, floor)


def accel_bounds_parts(v: torch.Tensor, params: BicycleParams, dt: float = DT, floor: float = 0.0):
    """:func:`accel_bounds` from the speed ``v`` alone."""
    speed = v.clamp(params.min_speed, params.max_speed)
    lo = ((floor - speed) / dt).clamp(-params.max_accel, params.max_accel)
    hi = torch.maximum(((params.max_speed - speed) / dt).clamp(max=params.max_accel), lo)
    return lo, hi

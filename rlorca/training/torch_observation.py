"""Torch twin of :mod:`rlorca.observation`: the 8-number observation in the agent's frame.

Same layout and conventions as :func:`rlorca.observation.observe` and
:func:`rlorca.observation.absent_neighbour` (see there); ``tests/test_training_twins.py``
proves that they agree.
"""

from __future__ import annotations

import torch


def observe_parts(x, y, psi, vx, vy, gx, gy, nx, ny, nvx, nvy) -> list[torch.Tensor]:
    """:func:`observe` on components (tensors that broadcast together): the agent's
    position ``x, y`` [m], heading ``psi`` [rad], velocity ``vx, vy`` [m/s], goal ``gx, gy`` [m],
    the neighbour's position ``nx, ny`` [m] and velocity ``nvx, nvy`` [m/s]. Returns the 8
    observation entries in order."""
    cos, sin = torch.cos(psi), torch.sin(psi)
    out = []
    for wx, wy in ((gx - x, gy - y), (vx, vy), (nx - x, ny - y), (nvx, nvy)):
        out += [cos * wx + sin * wy, cos * wy - sin * wx]  # rotated by -psi
    return out


def observe(
    states: torch.Tensor,
    velocities: torch.Tensor,
    goals: torch.Tensor,
    nbr_positions: torch.Tensor,
    nbr_velocities: torch.Tensor,
) -> torch.Tensor:
    """Observations ``(..., K, 8)`` of agents ``states (..., 4)``, ``velocities (..., 2)``,
    ``goals (..., 2)`` on neighbours ``nbr_positions, nbr_velocities (..., K, 2)``."""
    own = [t[..., None] for t in (*states[..., :3].unbind(-1), *velocities.unbind(-1), *goals.unbind(-1))]
    parts = observe_parts(*own, *nbr_positions.unbind(-1), *nbr_velocities.unbind(-1))
    return torch.stack(torch.broadcast_tensors(*parts), dim=-1)


def absent_neighbour_parts(x, y, psi, sensing_range: float):
    """:func:`absent_neighbour` on components: the stand-in's position ``(x, y)`` [m]; its
    velocity is zero."""
    return x - sensing_range * torch.cos(psi), y - sensing_range * torch.sin(psi)


def absent_neighbour(states: torch.Tensor, sensing_range: float) -> tuple[torch.Tensor, torch.Tensor]:
    """World position and velocity ``(..., 2)`` of the stand-in for "nobody in range": at
    rest, ``sensing_range`` metres straight behind the agent."""
    gx, gy = absent_neighbour_parts(states[..., 0], states[..., 1], states[..., 2], sensing_range)
    position = torch.stack([gx, gy], dim=-1)
    return position, torch.zeros_like(position)

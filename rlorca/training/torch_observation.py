"""Torch twin of :mod:`rlorca.observation`: the 8-number observation in the agent's frame.

Same layout and conventions as :func:`rlorca.observation.observe` and
:func:`rlorca.observation.absent_neighbour` (see there); ``tests/test_training_twins.py``
proves that they agree.
"""

from __future__ import annotations

import torch


def _to_local(vectors: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate world vectors ``(..., 2)`` by ``-psi``."""
    x, y = vectors[..., 0], vectors[..., 1]
    return torch.stack([cos * x + sin * y, -sin * x + cos * y], dim=-1)


def observe(
    states: torch.Tensor,
    velocities: torch.Tensor,
    goals: torch.Tensor,
    nbr_positions: torch.Tensor,
    nbr_velocities: torch.Tensor,
) -> torch.Tensor:
    """Observations ``(..., K, 8)`` of agents ``states (..., 4)``, ``velocities (..., 2)``,
    ``goals (..., 2)`` on neighbours ``nbr_positions, nbr_velocities (..., K, 2)``."""
    cos, sin = torch.cos(states[..., 2]), torch.sin(states[..., 2])
    own = torch.cat(
        [_to_local(goals - states[..., :2], cos, sin), _to_local(velocities, cos, sin)], dim=-1
    )
    rel = _to_local(nbr_positions - states[..., None, :2], cos[..., None], sin[..., None])
    vel = _to_local(nbr_velocities, cos[..., None], sin[..., None])
    own = own[..., None, :].expand(*rel.shape[:-1], 4)
    return torch.cat([own, rel, vel], dim=-1)


def absent_neighbour(states: torch.Tensor, sensing_range: float) -> tuple[torch.Tensor, torch.Tensor]:
    """World position and velocity ``(..., 2)`` of the stand-in for "nobody in range": at
    rest, ``sensing_range`` metres straight behind the agent."""
    back = -torch.stack([torch.cos(states[..., 2]), torch.sin(states[..., 2])], dim=-1)
    return states[..., :2] + sensing_range * back, torch.zeros_like(back)

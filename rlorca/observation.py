"""The two-agent observation of the paper (Sec. V-A), in the observing agent's frame.

The frame has its origin at the agent's centroid and its x axis along the agent's heading
``psi``; every vector below is rotated by ``-psi`` into it. One observation per
(agent, neighbour) pair, 8 numbers:

====  ==================  =====  ==================================================
idx   name                unit   meaning
====  ==================  =====  ==================================================
0, 1  ``goal_x, goal_y``  m      the goal, relative to the agent
2, 3  ``vel_x, vel_y``    m/s    the agent's own velocity (mean over the last step)
4, 5  ``nbr_x, nbr_y``    m      the neighbour's position, relative to the agent
6, 7  ``nbr_vx, nbr_vy``  m/s    the neighbour's velocity
====  ==================  =====  ==================================================

The numbers are physical; scaling them for the network is the policy's business
(:class:`rlorca.policy.Policy`). An agent with no neighbour in sensing range observes the
*absent neighbour* (:func:`absent_neighbour`): a standing agent straight behind it at the edge
of sensing range. Training uses the same convention when the two agents are out of range.
"""

from __future__ import annotations

import numpy as np

OBS_SIZE = 8
OBS_NAMES = ("goal_x", "goal_y", "vel_x", "vel_y", "nbr_x", "nbr_y", "nbr_vx", "nbr_vy")


def _to_local(vectors: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Rotate world vectors ``(..., 2)`` by ``-psi``; ``cos``, ``sin`` broadcast to ``(...)``."""
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([cos * x + sin * y, -sin * x + cos * y], axis=-1)


def observe(
    states: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    nbr_positions: np.ndarray,
    nbr_velocities: np.ndarray,
) -> np.ndarray:
    """Observations ``(..., K, 8)`` of agents ``states (..., 4)``, ``velocities (..., 2)``,
    ``goals (..., 2)`` on neighbours ``nbr_positions, nbr_velocities (..., K, 2)``."""
    states = np.asarray(states, dtype=float)
    cos, sin = np.cos(states[..., 2]), np.sin(states[..., 2])
    own = np.concatenate(
        [
            _to_local(np.asarray(goals) - states[..., :2], cos, sin),
            _to_local(np.asarray(velocities), cos, sin),
        ],
        axis=-1,
    )
    rel = _to_local(np.asarray(nbr_positions) - states[..., None, :2], cos[..., None], sin[..., None])
    vel = _to_local(np.asarray(nbr_velocities), cos[..., None], sin[..., None])
    k = rel.shape[-2]
    own = np.broadcast_to(own[..., None, :], own.shape[:-1] + (k, 4))
    return np.concatenate([own, rel, vel], axis=-1)


def absent_neighbour(states: np.ndarray, sensing_range: float) -> tuple[np.ndarray, np.ndarray]:
    """World position and velocity ``(..., 2)`` of the stand-in for "nobody in range": at
    rest, ``sensing_range`` metres straight behind the agent."""
    states = np.asarray(states, dtype=float)
    back = -np.stack([np.cos(states[..., 2]), np.sin(states[..., 2])], axis=-1)
    return states[..., :2] + sensing_range * back, np.zeros(states.shape[:-1] + (2,))

"""Combining the per-neighbour policy actions into one (paper eq. (combine)).

Each neighbour ``j`` of agent ``i`` yields an action ``a_ij`` from the two-agent policy; they
are averaged with weights ``w_ij = exp(-alpha D_ij) / D_ij`` over a pseudo-distance ``D_ij``
that shrinks for neighbours coming towards ``i``::

    p = p_i - p_j                                   # where i is, seen from j
    D = |p|                                         if p . v_j < 0   (i is behind j)
    D = sqrt(|p x v_j|^2 + (gamma p . v_j)^2) / |v_j|   otherwise
    gamma = exp(-beta |v_j|)

i.e. the component of ``p`` along ``v_j`` is shortened by ``gamma`` < 1: the faster ``j``
drives at ``i``, the nearer it counts.
"""

from __future__ import annotations


import numpy as np

MIN_DISTANCE = 1e-3  # [m] floor on D, so that the weight of a touching neighbour stays finite
MIN_SPEED = 1e-9  # [m/s] below this a neighbour counts as standing (gamma = 1, D = |p|)


def pseudo_distance(rel_positions: np.ndarray, nbr_velocities: np.ndarray, beta: float) -> np.ndarray:
    """``D (...)`` [m] for ``rel_positions = p_i - p_j (..., 2)`` [m] and the neighbours'
    velocities ``(..., 2)`` [m/s]; ``beta`` [s/m] sets the velocity scaling."""
    p = np.asarray(rel_positions, dtype=float)
    v = np.asarray(nbr_velocities, dtype=float)
    dist = np.sqrt(np.einsum("...i,...i->...", p, p))
    speed = np.sqrt(np.einsum("...i,...i->...", v, v))
    moving = speed > MIN_SPEED
    safe_speed = np.where(moving, speed, 1.0)
    along = np.einsum("...i,...i->...", p, v) / safe_speed  # [m] component of p along v_j
    across = (p[..., 0] * v[..., 1] - p[..., 1] * v[..., 0]) / safe_speed
    gamma = np.exp(-beta * speed)
    scaled = np.sqrt(across**2 + (gamma * along) ** 2)
    return np.where(moving & (along >= 0.0), scaled, dist)


def combination_weights(distances: np.ndarray, alpha: float, mask: np.ndarray | None = None) -> np.ndarray:
    """Normalised weights ``(..., K)`` summing to 1 over the last axis, from ``D (..., K)``
    [m] and ``alpha`` [1/m]; entries where ``mask`` is False get weight 0.

    Computed in log space relative to the largest weight, so a neighbour at D -> 0 takes all
    the weight instead of overflowing, and a far crowd does not underflow to 0/0.
    """
    d = np.maximum(np.asarray(distances, dtype=float), MIN_DISTANCE)
    log_w = -alpha * d - np.log(d)
    if mask is not None:
        log_w = np.where(mask, log_w, -np.inf)
    top = np.max(log_w, axis=-1, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    w = np.exp(log_w - top)
    total = np.sum(w, axis=-1, keepdims=True)
    return w / np.where(total > 0.0, total, 1.0)


def combine_actions(actions: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The weighted mean ``(..., 2)`` of ``actions (..., K, 2)`` under ``weights (..., K)``."""
    return np.einsum("...k,...ki->...i", weights, actions)

"""ORCA half-planes (van den Berg, Guy, Lin, Manocha 2011), with RVO2's semantics.

A half-plane is a :class:`Lines` entry: a point on its boundary and a unit direction along
it. **The permitted velocities lie to the left of the direction**: ``v`` is allowed when
``det(direction, v - point) >= 0``, i.e. ``n . v >= n . point`` with the left normal
``n = (-d_y, d_x)``. This is RVO2's ``Line`` convention.

Each agent takes half of the responsibility for avoiding each neighbour (the ``0.5 u`` of
the paper's reciprocity), so two agents that run this function on each other get
mirror-image half-planes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Lines(NamedTuple):
    """ORCA half-planes: ``points (..., K, 2)`` [m/s] on the boundary and unit
    ``directions (..., K, 2)``; the permitted side is to the left of each direction."""

    points: np.ndarray
    directions: np.ndarray

    @property
    def normals(self) -> np.ndarray:
        """Unit normals pointing into the permitted side, ``(-d_y, d_x)``."""
        return np.stack([-self.directions[..., 1], self.directions[..., 0]], axis=-1)

    def slack(self, velocities: np.ndarray) -> np.ndarray:
        """Signed distance [m/s] of ``velocities (..., 2)`` from each boundary, positive on
        the permitted side; shape ``(..., K)``."""
        rel = np.asarray(velocities)[..., None, :] - self.points
        return _det(self.directions, rel)


def _det(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2-D cross product a_x b_y - a_y b_x over the last axis."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def orca_lines(
    position: np.ndarray,
    velocity: np.ndarray,
    radius: float | np.ndarray,
    nbr_positions: np.ndarray,
    nbr_velocities: np.ndarray,
    nbr_radii: float | np.ndarray,
    time_horizon: float,
    dt: float,
) -> Lines:
    """The ORCA half-plane of an agent for each of its K neighbours.

    ``position``, ``velocity``: ``(..., 2)`` [m], [m/s]; ``nbr_positions``,
    ``nbr_velocities``: ``(..., K, 2)``; ``radius`` scalar or ``(...)``, ``nbr_radii`` scalar
    or ``(..., K)`` [m]; ``time_horizon`` [s] the window within which collisions are
    avoided; ``dt`` [s] the time step, used instead of the horizon when the discs already
    overlap (RVO2's collision case). Returns :class:`Lines` of shape ``(..., K, 2)``.

    The three cases of RVO2's ``Agent::computeNewVelocity``: the relative velocity is pushed
    out of the truncated velocity obstacle through the cut-off circle or through the nearer
    leg, or, for overlapping discs, out of the circle of radius ``(r_i + r_j) / dt``.
    """
    position = np.asarray(position, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    rel_pos = np.asarray(nbr_positions, dtype=float) - position[..., None, :]
    rel_vel = velocity[..., None, :] - np.asarray(nbr_velocities, dtype=float)
    combined = np.broadcast_to(
        np.asarray(radius, dtype=float)[..., None] + np.asarray(nbr_radii, dtype=float),
        rel_pos.shape[:-1],
    )
    combined_sq = combined**2
    dist_sq = np.einsum("...i,...i->...", rel_pos, rel_pos)
    colliding = dist_sq <= combined_sq

    # Cut-off centre at rel_pos / tau; tau is the horizon, or dt when already overlapping.
    inv_tau = np.where(colliding, 1.0 / dt, 1.0 / time_horizon)
    w = rel_vel - inv_tau[..., None] * rel_pos  # from cut-off centre to relative velocity
    w_len_sq = np.einsum("...i,...i->...", w, w)
    dot1 = np.einsum("...i,...i->...", w, rel_pos)
    on_circle = colliding | ((dot1 < 0.0) & (dot1**2 > combined_sq * w_len_sq))

    # Projection on the cut-off circle.
    w_len = np.sqrt(w_len_sq)
    # w = 0 only when the relative velocity sits on the cut-off centre; any unit vector
    # then gives a valid half-plane, and RVO2's division by zero would give NaN.
    safe_len = np.where(w_len > 0.0, w_len, 1.0)
    unit_w = np.where((w_len > 0.0)[..., None], w / safe_len[..., None], _fallback_unit(rel_pos))
    circle_dir = np.stack([unit_w[..., 1], -unit_w[..., 0]], axis=-1)
    circle_u = ((combined * inv_tau - w_len))[..., None] * unit_w

    # Projection on the nearer leg of the cone.
    leg = np.sqrt(np.maximum(dist_sq - combined_sq, 0.0))
    safe_dist_sq = np.where(colliding, 1.0, dist_sq)
    px, py = rel_pos[..., 0], rel_pos[..., 1]
    left_leg = np.stack([px * leg - py * combined, px * combined + py * leg], axis=-1)
    right_leg = -np.stack([px * leg + py * combined, -px * combined + py * leg], axis=-1)
    on_left = _det(rel_pos, w) > 0.0
    leg_dir = np.where(on_left[..., None], left_leg, right_leg) / safe_dist_sq[..., None]
    dot2 = np.einsum("...i,...i->...", rel_vel, leg_dir)
    leg_u = dot2[..., None] * leg_dir - rel_vel

    directions = np.where(on_circle[..., None], circle_dir, leg_dir)
    u = np.where(on_circle[..., None], circle_u, leg_u)
    points = velocity[..., None, :] + 0.5 * u
    return Lines(points, directions)


def _fallback_unit(rel_pos: np.ndarray) -> np.ndarray:
    """A unit vector pointing away from the neighbour (or +x when the centres coincide)."""
    norm = np.sqrt(np.einsum("...i,...i->...", rel_pos, rel_pos))
    safe = np.where(norm > 0.0, norm, 1.0)
    away = -rel_pos / safe[..., None]
    return np.where((norm > 0.0)[..., None], away, np.array([1.0, 0.0]))

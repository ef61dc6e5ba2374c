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
    responsibility: float | np.ndarray = 0.5,
) -> Lines:
    """The ORCA half-plane of an agent for each of its K neighbours.

    ``position``, ``velocity``: ``(..., 2)`` [m], [m/s]; ``nbr_positions``,
    ``nbr_velocities``: ``(..., K, 2)``; ``radius`` scalar or ``(...)``, ``nbr_radii`` scalar
    or ``(..., K)`` [m]; ``time_horizon`` [s] (scalar or ``(..., K)``) the window within which collisions are
    avoided; ``dt`` [s] the time step, used instead of the horizon when the discs already
    overlap (RVO2's collision case); ``responsibility`` (scalar or ``(..., K)``) the share of
    the avoidance this agent takes: RVO2's 0.5 (reciprocal), or 1 towards a neighbour that
    will not take its half (RVO2 does so for static obstacles). Returns :class:`Lines` of
    shape ``(..., K, 2)``.

    The three cases of RVO2's ``Agent::computeNewVelocity``: the relative velocity is pushed
    out of the truncated velocity obstacle through the cut-off circle or through the nearer
    leg, or, for overlapping discs, out of the circle of radius ``(r_i + r_j) / dt``.
    """
    # Written component-wise (x and y arrays) rather than with stacked 2-vectors: for the
    # tens of neighbours an agent has, numpy's per-call cost dominates, and this halves it.
    position = np.asarray(position, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    nbr_positions = np.asarray(nbr_positions, dtype=float)
    nbr_velocities = np.asarray(nbr_velocities, dtype=float)
    px = nbr_positions[..., 0] - position[..., 0, None]
    py = nbr_positions[..., 1] - position[..., 1, None]
    vx = velocity[..., 0, None]
    vy = velocity[..., 1, None]
    rvx = vx - nbr_velocities[..., 0]
    rvy = vy - nbr_velocities[..., 1]
    comb = np.asarray(radius, dtype=float)[..., None] + nbr_radii
    comb_sq = comb * comb
    dist_sq = px * px + py * py
    colliding = dist_sq <= comb_sq
    inv_h = 1.0 / time_horizon
    inv_tau = inv_h + colliding * (1.0 / dt - inv_h)
    wx = rvx - inv_tau * px
    wy = rvy - inv_tau * py
    w_sq = wx * wx + wy * wy
    dot1 = wx * px + wy * py
    on_circle = colliding | ((dot1 < 0.0) & (dot1 * dot1 > comb_sq * w_sq))
    w_len = np.sqrt(w_sq)
    degenerate = w_len == 0.0
    ux = wx / (w_len + degenerate)
    uy = wy / (w_len + degenerate)
    if degenerate.any():
        norm = np.sqrt(dist_sq)
        far = norm > 0
        ux = np.where(degenerate, np.where(far, -px / (norm + ~far), 1.0), ux)
        uy = np.where(degenerate, np.where(far, -py / (norm + ~far), 0.0), uy)
    grow = comb * inv_tau - w_len
    leg = np.sqrt(np.maximum(dist_sq - comb_sq, 0.0))
    inv_d = 1.0 / (dist_sq + colliding)
    side = (px * wy - py * wx > 0.0) * 2.0 - 1.0  # +1 left leg, -1 right leg
    lx = (side * leg * px - comb * py) * inv_d
    ly = (comb * px + side * leg * py) * inv_d
    dot2 = rvx * lx + rvy * ly
    dir_x = np.where(on_circle, uy, lx)
    dir_y = np.where(on_circle, -ux, ly)
    u_x = np.where(on_circle, grow * ux, dot2 * lx - rvx)
    u_y = np.where(on_circle, grow * uy, dot2 * ly - rvy)
    shape = dir_x.shape + (2,)
    points = np.empty(shape)
    directions = np.empty(shape)
    points[..., 0] = vx + responsibility * u_x
    points[..., 1] = vy + responsibility * u_y
    directions[..., 0] = dir_x
    directions[..., 1] = dir_y
    return Lines(points, directions)

"""Who each agent is told about: the neighbours its decision can use, and no one else.

An agent's decision (:func:`rlorca.decision.decide`) considers the ``K = max_neighbours``
nearest agents strictly within ``R = sensing_range`` of its position (ties: the lower id
first). In lockstep it decides on the view as it is, so the world sends each agent its K
nearest within R (and any at the same distance as the K-th). In realtime an agent first
rolls the snapshot forward over the ticks its answer will take to land, at most
``horizon`` seconds (``MAX_LEAD`` ticks; :meth:`swarm.runtime.agent.Agent._predict`): itself
under its own actions, at most ``max_speed * horizon`` away, and every neighbour ``j``
along its velocity, ``|v_j| * horizon`` away. So the distance of ``j`` after the roll-forward
lies within ``m_j = (max_speed + |v_j|) * horizon`` of today's ``d_j``, and the world sends
every ``j`` whose nearest possible distance ``d_j - m_j`` is under R and not beyond the K-th
smallest farthest possible distance ``d_k + m_k``: whoever the agent's decision picks after
any roll-forward is among them (at least K agents end up no farther than that, so no one
nearer than it can be left out). The agent thus decides exactly as it would on everyone
around it, and a view holds about K agents and those that could come in range meanwhile,
however large and dense the swarm.

The search runs on square cells ``R + 2 max_speed horizon`` wide, so that everyone who could
count lies in the 3 x 3 block of cells around the agent; the distances are compared with a
margin of :data:`SLACK` so that rounding never leaves out one the agent would see.
"""

from __future__ import annotations

import math

import numpy as np

SLACK = 1e-6  # [m] added to every bound: who is on it by rounding is sent


class Neighbourhoods:
    """Views for agents that consider the ``max_neighbours`` nearest within
    ``sensing_range`` [m], rolled forward by at most ``horizon`` [s] (0 in lockstep) at most
    ``max_speed`` [m/s] fast."""

    def __init__(self, sensing_range: float, max_neighbours: int, horizon: float = 0.0,
                 max_speed: float = 0.0) -> None:
        for name, value in (("sensing range", sensing_range), ("horizon", horizon), ("max speed", max_speed)):
            if not (math.isfinite(value) and value >= 0) or (name == "sensing range" and not value > 0):
                raise ValueError(f"the {name} must be a {'positive' if name == 'sensing range' else 'non-negative'} "
                                 f"number, got {value!r}")
        if int(max_neighbours) != max_neighbours or max_neighbours < 1:
            raise ValueError(f"max_neighbours must be a positive integer, got {max_neighbours!r}")
        self.sensing_range = float(sensing_range)
        self.k = int(max_neighbours)
        self.horizon = float(horizon)
        self.max_speed = float(max_speed)
        self.cell_size = self.sensing_range + 2.0 * self.max_speed * self.horizon + SLACK

    def cells(self, positions: np.ndarray) -> np.ndarray:
        """``(N, 2)`` integer cell coordinates of ``positions (N, 2)`` [m]."""
        return np.floor(np.asarray(positions, dtype=float) / self.cell_size).astype(np.int64)

    def told(self, positions: np.ndarray, public: np.ndarray) -> list[np.ndarray]:
        """For each agent at ``positions (N, 2)`` [m], whose public rows ``public (N, 4)``
        are ``[x, y, vx, vy]``, the ids ``(M,)`` ascending of the others it is told about."""
        positions = np.asarray(positions, dtype=float)
        n = len(positions)
        x, y = positions[:, 0], positions[:, 1]
        velocities = np.asarray(public, dtype=float)[:, 2:]
        reach = (self.max_speed + np.hypot(velocities[:, 0], velocities[:, 1])) * self.horizon  # m_j [m]
        by_cell: dict[tuple[int, int], list[int]] = {}
        for i, cell in enumerate(map(tuple, self.cells(positions).tolist())):
            by_cell.setdefault(cell, []).append(i)
        out: list[np.ndarray] = [np.zeros(0, dtype=np.int64)] * n
        for (cx, cy), members in by_cell.items():
            mine = np.array(members)  # the agents of this cell, (a,)
            block = np.array(sorted(j for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                                    for j in by_cell.get((cx + dx, cy + dy), ())))  # (b,) ascending
            ddx = x[block][None, :] - x[mine][:, None]
            ddy = y[block][None, :] - y[mine][:, None]
            dist = np.sqrt(ddx * ddx + ddy * ddy)  # (a, b)
            valid = block[None, :] != mine[:, None]
            nearest = np.where(valid, dist - reach[block], np.inf)  # d_j - m_j
            farthest = np.where(valid, dist + reach[block], np.inf)  # d_j + m_j
            if len(block) > self.k:
                bound = np.partition(farthest, self.k - 1, axis=1)[:, self.k - 1:self.k]
            else:
                bound = np.full((len(mine), 1), np.inf)
            keep = (nearest < self.sensing_range + SLACK) & (nearest <= bound + SLACK)
            for row, i in enumerate(members):
                out[i] = block[keep[row]]
        return out

    def views(self, positions: np.ndarray, public: np.ndarray) -> list[tuple[bytes, bytes]]:
        """For each agent, :meth:`told` packed for the view message: ``(ids as int32 LE,
        their public rows (M, 4) as float64 LE)``."""
        public = np.asarray(public, dtype="<f8")
        return [(ids.astype("<i4").tobytes(), public[ids].tobytes()) for ids in self.told(positions, public)]

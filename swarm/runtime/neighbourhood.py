"""Who each agent is told about: the agents of the 3 x 3 block of grid cells around it.

The plane is cut into square cells one sensing range wide, so every agent within sensing
range of agent ``i`` lies in ``i``'s cell or one of its eight neighbours. The world packs,
once per occupied cell, the public output of that block (ids ascending, then
``[x, y, vx, vy]`` per agent) and sends it to each agent of the cell. An agent thus hears
of agents at most ``2 sqrt(2)`` sensing ranges away and never of the rest of the swarm, and
what it receives per tick stays flat as the swarm grows at fixed density.
"""

from __future__ import annotations

import math

import numpy as np


class Neighbourhoods:
    """Cells ``cell_size`` [m] wide (at least the sensing range)."""

    def __init__(self, cell_size: float) -> None:
        if not cell_size > 0 or not math.isfinite(cell_size):
            raise ValueError(f"cell size must be a positive number of metres, got {cell_size!r}")
        self.cell_size = float(cell_size)

    def cells(self, positions: np.ndarray) -> np.ndarray:
        """``(N, 2)`` integer cell coordinates of ``positions (N, 2)`` [m]."""
        return np.floor(np.asarray(positions, dtype=float) / self.cell_size).astype(np.int64)

    def members(self, positions: np.ndarray) -> list[np.ndarray]:
        """For each agent, the ids ``(M,)`` ascending of the agents in its 3 x 3 block,
        itself included."""
        cells = self.cells(positions)
        by_cell: dict[tuple[int, int], list[int]] = {}
        for i, (cx, cy) in enumerate(cells.tolist()):
            by_cell.setdefault((cx, cy), []).append(i)
        block: dict[tuple[int, int], np.ndarray] = {}
        for cx, cy in by_cell:
            ids = [j for dx in (-1, 0, 1) for dy in (-1, 0, 1) for j in by_cell.get((cx + dx, cy + dy), ())]
            block[(cx, cy)] = np.array(sorted(ids), dtype=np.int64)
        return [block[(cx, cy)] for cx, cy in cells.tolist()]

    def blocks(self, positions: np.ndarray, public: np.ndarray) -> list[tuple[bytes, bytes]]:
        """For each agent, its block packed for the view message: ``(ids as int32 LE,
        public rows (M, 4) as float64 LE)``; agents of one cell share the same bytes."""
        public = np.asarray(public, dtype="<f8")
        packed: dict[int, tuple[bytes, bytes]] = {}
        out = []
        for ids in self.members(positions):
            key = id(ids)  # one array object per cell
            if key not in packed:
                packed[key] = (ids.astype("<i4").tobytes(), np.ascontiguousarray(public[ids]).tobytes())
            out.append(packed[key])
        return out

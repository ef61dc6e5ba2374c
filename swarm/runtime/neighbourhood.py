"""Who each agent is told about: the neighbours its decision can use, and no one else.

An agent's decision (:func:`rlorca.decision.decide`) considers the ``K = max_neighbours``
nearest agents strictly within ``R = sensing_range`` of its position (ties: the lower id
first). In lockstep it decides on the view as it is, so the world sends each agent its K
nearest within R (and any at the same distance as the K-th). In realtime an agent first
rolls the snapshot forward over the ticks its answer will take to land, ``h = lead x dt``,
at most ``H`` (:meth:`swarm.runtime.agent.Agent._predict`): itself under its own actions,
every neighbour ``j`` along its velocity, to ``p_j + v_j h``. Its own robot, at speed ``s``
now and accelerating at most ``a``, moves at most ``b(h) = min(v_max h, s h + a h^2 / 2)``
over ``h`` (a speed that ramps by at most ``a dt`` a step, integrated exactly; ``v_max`` its
top speed); so the distance of ``j`` after the roll-forward lies within ``b(H)`` of the
distance from the agent's position now to the point ``p_j + v_j h``, which for some ``h`` in
``[0, H]`` is on the segment from ``p_j`` to ``p_j + v_j H``. The world sends every ``j``
whose nearest possible distance, ``n_j`` = (the segment's distance from the agent) - ``b(H)``,
is under R and not beyond the K-th smallest farthest possible distance ``f_k``, with ``f_j``
= (the farther of the segment's ends) + ``b(H)``: whoever the agent's decision picks after
any roll-forward of up to ``H`` is among them (for each ``h``, at least K agents are no
farther than ``f_k``, so no one nearer than it can be left out). The agent thus decides
exactly as it would on everyone around it, and a view holds about K agents and those that
could come in range meanwhile, however large and dense the swarm.

An agent that answers sooner rolls forward less: the world gives each agent the horizon
its recent answers needed (``horizons``, each at most ``horizon``; docs/protocol.md, the
view's ``reach``), and the margins above are those of that horizon, so a view holds little
more than the K nearest when answers are quick, and the larger margins only when they are
slow; a slow agent's own margin ``b`` is small too.

The search runs on square cells ``R + 2 max_speed horizon`` wide, so that everyone who could
count lies in the 3 x 3 block of cells around the agent; the distances are compared with a
margin of :data:`SLACK` so that rounding never leaves out one the agent would see.
"""

from __future__ import annotations

import math

import numpy as np

SLACK = 1e-6  # [m] added to every bound: who is on it by rounding is sent
PREFILTER_SLACK = 1e-3  # [m] beyond SLACK, what the prefilter keeps to spare for the roundings of the exact tests


class Neighbourhoods:
    """Views for agents that consider the ``max_neighbours`` nearest within
    ``sensing_range`` [m], rolled forward by at most ``horizon`` [s] (0 in lockstep) at most
    ``max_speed`` [m/s] fast, speeding up or braking at most ``max_accel`` [m/s^2] (inf: no
    bound but the top speed)."""

    def __init__(self, sensing_range: float, max_neighbours: int, horizon: float = 0.0,
                 max_speed: float = 0.0, max_accel: float = math.inf) -> None:
        if not (max_accel >= 0):
            raise ValueError(f"the max accel must be a non-negative number or inf, got {max_accel!r}")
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
        self.max_accel = float(max_accel)
        self.cell_size = self.sensing_range + 2.0 * self.max_speed * self.horizon + SLACK

    def cells(self, positions: np.ndarray) -> np.ndarray:
        """``(N, 2)`` integer cell coordinates of ``positions (N, 2)`` [m]."""
        return np.floor(np.asarray(positions, dtype=float) / self.cell_size).astype(np.int64)

    def told(self, positions: np.ndarray, public: np.ndarray, horizons: np.ndarray | None = None,
             speeds: np.ndarray | None = None) -> list[np.ndarray]:
        """For each agent at ``positions (N, 2)`` [m], whose public rows ``public (N, 4)``
        are ``[x, y, vx, vy]``, the ids ``(M,)`` ascending of the others it is told about,
        for a roll-forward of at most ``horizons (N,)`` [s] each (None: ``horizon``), from
        its own speed ``speeds (N,)`` [m/s] now (None: any up to ``max_speed``)."""
        ids, starts = self._choose(positions, public, horizons, speeds)
        return np.split(ids, starts[1:-1])

    def views(self, positions: np.ndarray, public: np.ndarray, horizons: np.ndarray | None = None,
              speeds: np.ndarray | None = None, *, arrived: np.ndarray | None = None) -> list[tuple[bytes, bytes, bytes]]:
        """For each agent, :meth:`told` packed for the view message: ``(ids as int32 LE,
        their public rows (M, 4) as float64 LE, their arrival flags (M,) as bytes 0 or 1)``,
        the flags from ``arrived (N,)`` (None: nobody has arrived)."""
        ids, starts = self._choose(positions, public, horizons, speeds)
        id_bytes = ids.astype("<i4").tobytes()
        row_bytes = np.asarray(public, dtype="<f8")[ids].tobytes()
        flags = np.zeros(len(positions), dtype=np.uint8) if arrived is None else np.asarray(arrived, dtype=np.uint8)
        flag_bytes = flags[ids].tobytes()
        bounds = starts.tolist()
        return [(id_bytes[4 * a:4 * b], row_bytes[32 * a:32 * b], flag_bytes[a:b]) for a, b in zip(bounds, bounds[1:])]

    def own_reach(self, horizons: np.ndarray, speeds: np.ndarray | None) -> np.ndarray:
        """``b (N,)`` [m]: the farthest each agent's own roll-forward of ``horizons (N,)`` [s]
        can take it from where it is, at speed ``speeds (N,)`` [m/s] now (None: any)."""
        top = self.max_speed * horizons
        if speeds is None or not math.isfinite(self.max_accel):
            return top
        return np.minimum(top, np.abs(speeds) * horizons + 0.5 * self.max_accel * horizons**2)

    def _choose(self, positions: np.ndarray, public: np.ndarray, horizons: np.ndarray | None,
                speeds: np.ndarray | None = None, prefilter: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Who each agent is told about, all agents at once: the ids ``(P,)`` of agent 0's,
        then agent 1's, ..., each ascending, and where each agent's start, ``(N + 1,)``.

        Every agent's candidates are the others in the 3 x 3 block of cells around it,
        laid out in one ``(N, C)`` table (C the most any agent has, the rest padded); the
        K-th smallest farthest possible distance of each row comes from one partition of
        the table. With ``prefilter`` (the default; False: the same answer the long way, for
        the test that holds them equal) the candidates surely out of range are dropped first,
        by their distance now: those farther from agent i than ``R + b(H_i) + v H_i`` (``v``
        the fastest anyone moves, and a rounding margin besides) have a nearest possible
        distance ``n_j`` of at least R, so they are never told, and a farthest one ``f_j``
        of at least R, so leaving them out of the partition changes no bound that counts:
        a bound it raises was at least R before, and no one at R or beyond is told anyway.
        In the 3 x 3 block of cells that is about two thirds of the candidates."""
        positions = np.asarray(positions, dtype=float)
        n = len(positions)
        if n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64)
        velocities = np.asarray(public, dtype=float)[:, 2:]
        if horizons is None:
            horizons = np.full(n, self.horizon)
        else:
            horizons = np.asarray(horizons, dtype=float)
            if horizons.shape != (n,) or not (np.all(horizons >= 0) and np.all(horizons <= self.horizon)):
                raise ValueError(f"horizons must be {n} numbers in [0, {self.horizon}] s")
        if speeds is not None:
            speeds = np.asarray(speeds, dtype=float)
            if speeds.shape != (n,) or not np.all(np.isfinite(speeds)):
                raise ValueError(f"speeds must be {n} finite numbers [m/s]")
        own = self.own_reach(horizons, speeds)  # (N,) b(H_i) [m]
        # cells numbered column by column, with a free row and column all round, so that a
        # neighbouring cell's number is the cell's own plus an offset
        cells = self.cells(positions)
        cells -= cells.min(axis=0) - 1
        rows = int(cells[:, 1].max()) + 2
        number = cells[:, 0] * rows + cells[:, 1]  # (N,)
        order = np.argsort(number, kind="stable")  # agents by cell, by id within one
        sorted_numbers = number[order]
        offsets = np.array([dx * rows + dy for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
        around = number[:, None] + offsets[None, :]  # (N, 9) the block's cells
        first = np.searchsorted(sorted_numbers, around, side="left")
        count = np.searchsorted(sorted_numbers, around, side="right") - first  # (N, 9) agents in each
        # the candidate pairs (i, j), flat: agent i's cells in turn, each cell's agents
        per_cell = count.ravel()
        total = int(per_cell.sum())
        pair_i = np.repeat(np.arange(n), count.sum(axis=1))
        cell_start = np.cumsum(per_cell) - per_cell  # where each (i, cell) begins among the pairs
        pair_j = order[np.repeat(first.ravel() - cell_start, per_cell) + np.arange(total)]
        others = pair_j != pair_i
        if prefilter and total:  # those surely out of range, by their distance now (the docstring)
            fastest = float(np.sqrt(np.max(velocities[:, 0] * velocities[:, 0] + velocities[:, 1] * velocities[:, 1])))
            reach = self.sensing_range + SLACK + own + fastest * horizons + PREFILTER_SLACK  # (N,) [m]
            dx = positions[pair_j, 0] - positions[pair_i, 0]
            dy = positions[pair_j, 1] - positions[pair_i, 1]
            others &= ~(dx * dx + dy * dy > (reach * reach)[pair_i])  # a NaN keeps its pair, as before
        pair_i, pair_j = pair_i[others], pair_j[others]  # still agent by agent
        where = positions[:, 0] + 1j * positions[:, 1]
        rel = where[pair_j] - where[pair_i]  # j from i now [m]
        way = (velocities[:, 0] + 1j * velocities[:, 1])[pair_j] * horizons[pair_i]  # j's way over H_i [m]
        # the point of j's way nearest to i, rel + t way with t in [0, 1]
        run = way.real * way.real + way.imag * way.imag
        t = -(rel.real * way.real + rel.imag * way.imag)
        np.divide(t, run, out=t, where=run > 0)  # where j stands still t stays 0 (or a rounding of it)
        np.clip(t, 0.0, 1.0, out=t)
        margin = own[pair_i]  # b(H_i) [m]
        nearest = np.abs(rel + t * way) - margin  # n_j
        farthest = np.maximum(np.abs(rel), np.abs(rel + way)) + margin  # f_j
        # the K-th smallest farthest of each agent (inf with fewer than K candidates)
        per_agent = np.bincount(pair_i, minlength=n)
        width = int(per_agent.max()) if len(pair_i) else 0
        if width > self.k:
            row_start = np.cumsum(per_agent) - per_agent
            table = np.full((n, width), np.inf)
            table[pair_i, np.arange(len(pair_i)) - row_start[pair_i]] = farthest
            bound = np.partition(table, self.k - 1, axis=1)[:, self.k - 1]
            keep = (nearest < self.sensing_range + SLACK) & (nearest <= bound[pair_i] + SLACK)
        else:
            keep = nearest < self.sensing_range + SLACK
        told = pair_i[keep] * n + pair_j[keep]
        told.sort()  # agent by agent, ids ascending
        starts = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(pair_i[keep], minlength=n), out=starts[1:])
        return told % n, starts

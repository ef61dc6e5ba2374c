"""Which neighbours an agent considers: the K nearest within sensing range.

:func:`nearest_within` is the definition (one agent, brute force, as an agent process does
it); :func:`neighbour_table` computes the same for N agents at once on a uniform grid of
cells, so only the cells around an agent are searched (compiled where built, else
:func:`neighbour_table_reference` in numpy).
"""

from __future__ import annotations

import numpy as np

try:  # the compiled pair search (rlorca/_kernel.c), built on install
    from rlorca import _kernel
except ImportError:
    _kernel = None


def nearest_within(position: np.ndarray, others: np.ndarray, k: int, sensing_range: float) -> np.ndarray:
    """Indices into ``others (M, 2)`` of the at most ``k`` points strictly closer than
    ``sensing_range`` [m] to ``position (2,)``, nearest first (ties: lower index first)."""
    others = np.asarray(others, dtype=float).reshape(-1, 2)
    dx = others[:, 0] - float(position[0])
    dy = others[:, 1] - float(position[1])
    dist_sq = dx * dx + dy * dy
    inside = np.flatnonzero(dist_sq < sensing_range * sensing_range)
    order = np.lexsort((inside, dist_sq[inside]))  # by distance, then by index
    return inside[order[:k]]


def neighbour_table(positions: np.ndarray, k: int, sensing_range: float) -> tuple[np.ndarray, np.ndarray]:
    """For each of N agents at ``positions (N, 2)``, the indices ``(N, k)`` of its at most
    ``k`` nearest other agents strictly within ``sensing_range``, nearest first (ties: lower
    index first), and a mask ``(N, k)`` of the slots that hold one (unused slots hold index
    0): compiled where built (the neighbours the compiled decision chooses; a test holds it to
    the reference), else :func:`neighbour_table_reference`."""
    positions = np.ascontiguousarray(positions, dtype=float).reshape(-1, 2)
    k = int(k)
    if _kernel is None or not hasattr(_kernel, "neighbour_table") or not (1 <= k <= 256 and sensing_range > 0):
        return neighbour_table_reference(positions, k, sensing_range)
    table = np.empty((len(positions), k), dtype=np.int64)
    _kernel.neighbour_table(positions=positions, k=k, sensing_range=float(sensing_range), table=table)
    mask = table >= 0
    return np.where(mask, table, 0), mask


def neighbour_table_reference(positions: np.ndarray, k: int, sensing_range: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`neighbour_table` in numpy, on a uniform grid of cells one sensing range wide
    (the 3 x 3 cells around an agent searched)."""
    positions = np.asarray(positions, dtype=float)
    n = len(positions)
    idx = np.zeros((n, k), dtype=np.int64)
    mask = np.zeros((n, k), dtype=bool)
    if n < 2:
        return idx, mask
    cells = np.floor(positions / sensing_range).astype(np.int64)
    cells -= cells.min(axis=0) - 1  # every cell and its neighbours have coordinates >= 0
    width = int(cells[:, 1].max()) + 2
    keys = cells[:, 0] * width + cells[:, 1]
    order = np.argsort(keys, kind="stable")
    uniq, starts, counts = np.unique(keys[order], return_index=True, return_counts=True)
    offsets = np.array([dx * width + dy for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
    look = keys[:, None] + offsets  # (N, 9) keys of the 3 x 3 block
    slot = np.minimum(np.searchsorted(uniq, look), len(uniq) - 1)
    found = uniq[slot] == look
    count = np.where(found, counts[slot], 0)
    span = np.arange(int(count.max()))
    member = span < count[..., None]  # (N, 9, M)
    cand = order[np.minimum(starts[slot][..., None] + span, n - 1)]
    cand = cand.reshape(n, -1)
    member = member.reshape(n, -1)
    rel = positions[cand] - positions[:, None, :]
    dist_sq = np.einsum("nmi,nmi->nm", rel, rel)
    valid = member & (cand != np.arange(n)[:, None]) & (dist_sq < sensing_range**2)
    dist_sq = np.where(valid, dist_sq, np.inf)
    # Nearest first, equal distances by index, as nearest_within orders them.
    ranked = np.lexsort((cand, dist_sq), axis=1)[:, :k]
    chosen = np.take_along_axis(cand, ranked, axis=1)
    ok = np.isfinite(np.take_along_axis(dist_sq, ranked, axis=1))
    width_k = chosen.shape[1]
    idx[:, :width_k] = np.where(ok, chosen, 0)
    mask[:, :width_k] = ok
    return idx, mask


def close_pairs(positions: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair ``i < j`` of ``positions (N, 2)`` strictly closer than ``cutoff`` [m]:
    ``(i (P,), j (P,), distance (P,))`` in no particular order, found on a grid of cells
    ``cutoff`` wide: compiled where built (the same pairs and distances, a test says so),
    else :func:`close_pairs_reference`."""
    positions = np.ascontiguousarray(positions, dtype=float)
    if _kernel is None or not hasattr(_kernel, "close_pairs") or not cutoff > 0:
        return close_pairs_reference(positions, cutoff)
    room = 4 * len(positions) + 16
    while True:
        i, j, d = np.empty(room, dtype=np.int64), np.empty(room, dtype=np.int64), np.empty(room)
        count = _kernel.close_pairs(positions=positions, cutoff=float(cutoff), i_out=i, j_out=j, d_out=d)
        if count <= room:
            return i[:count], j[:count], d[:count]
        room = count


def close_pairs_reference(positions: np.ndarray, cutoff: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`close_pairs` in numpy."""
    positions = np.asarray(positions, dtype=float)
    n = len(positions)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    if n < 2:
        return empty
    cells = np.floor(positions / cutoff).astype(np.int64)
    cells -= cells.min(axis=0) - 1
    width = int(cells[:, 1].max()) + 2
    keys = cells[:, 0] * width + cells[:, 1]
    order = np.argsort(keys, kind="stable")
    uniq, starts, counts = np.unique(keys[order], return_index=True, return_counts=True)
    firsts, seconds = [], []
    # Half of the 3 x 3 block (self cell, and 4 of the 8 neighbours) visits each pair once.
    for offset in (0, width - 1, width, width + 1, 1):
        look = keys + offset
        slot = np.minimum(np.searchsorted(uniq, look), len(uniq) - 1)
        count = np.where(uniq[slot] == look, counts[slot], 0)
        if count.max() == 0:
            continue
        span = np.arange(int(count.max()))
        member = span < count[:, None]
        cand = order[np.minimum(starts[slot][:, None] + span, n - 1)]
        rows = np.broadcast_to(np.arange(n)[:, None], cand.shape)
        keep = member & ((cand > rows) if offset == 0 else True)
        firsts.append(rows[keep])
        seconds.append(cand[keep])
    if not firsts:
        return empty
    i = np.concatenate(firsts)
    j = np.concatenate(seconds)
    dist = np.linalg.norm(positions[i] - positions[j], axis=1)
    close = dist < cutoff
    i, j, dist = i[close], j[close], dist[close]
    swap = i > j
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    return i, j, dist

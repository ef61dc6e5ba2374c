"""Who an agent is told about: every agent within sensing range, nobody far away."""

from __future__ import annotations

import numpy as np

from swarm.runtime.neighbourhood import Neighbourhoods


def test_everyone_within_range_is_in_the_block_and_nobody_beyond_two_cells():
    rng = np.random.default_rng(0)
    positions = rng.uniform(-30, 30, (300, 2))
    hood = Neighbourhoods(5.0)
    members = hood.members(positions)
    for i, ids in enumerate(members):
        dist = np.linalg.norm(positions - positions[i], axis=1)
        assert set(np.flatnonzero(dist < 5.0)) <= set(ids.tolist())
        assert np.all(dist[ids] < 2 * np.sqrt(2) * 5.0)
        assert np.all(np.diff(ids) > 0) and i in ids


def test_agents_of_one_cell_share_the_packed_bytes():
    positions = np.array([[0.5, 0.5], [1.0, 1.0], [12.0, 0.0]])
    public = np.arange(12.0).reshape(3, 4)
    blocks = Neighbourhoods(5.0).blocks(positions, public)
    assert blocks[0] is blocks[1]
    ids = np.frombuffer(blocks[2][0], dtype="<i4")
    assert ids.tolist() == [2]
    assert np.array_equal(np.frombuffer(blocks[0][1]).reshape(-1, 4), public[:2])


def test_cells_are_one_range_wide_on_both_sides_of_zero():
    hood = Neighbourhoods(2.0)
    assert hood.cells(np.array([[-0.1, 0.1], [3.9, -2.1]])).tolist() == [[-1, 0], [1, -2]]

"""The grid neighbour search against the brute-force definition."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca.neighbours import close_pairs, nearest_within, neighbour_table, neighbour_table_reference


def brute_force_table(positions, k, sensing_range):
    """:func:`nearest_within` per agent, over everybody else."""
    n = len(positions)
    idx = np.zeros((n, k), dtype=np.int64)
    mask = np.zeros((n, k), dtype=bool)
    for i in range(n):
        others = np.delete(np.arange(n), i)
        chosen = others[nearest_within(positions[i], positions[others], k, sensing_range)]
        idx[i, : len(chosen)] = chosen
        mask[i, : len(chosen)] = True
    return idx, mask


def point_sets():
    rng = np.random.default_rng(9)
    yield "empty", np.zeros((0, 2)), 3, 1.0
    yield "single", np.array([[0.3, 0.4]]), 3, 1.0
    yield "pair-in-range", np.array([[0.0, 0.0], [0.5, 0.5]]), 3, 1.0
    yield "pair-at-range", np.array([[0.0, 0.0], [3.0, 4.0]]), 3, 5.0  # exactly 5 m: not in range
    yield "uniform-50", rng.uniform(-5, 5, (50, 2)), 4, 2.0
    yield "uniform-300", rng.uniform(-20, 20, (300, 2)), 10, 3.0
    yield "far-from-origin", rng.uniform(-1, 1, (40, 2)) + [1e4, -3e4], 5, 0.5
    clusters = np.vstack([c + rng.normal(scale=0.2, size=(30, 2)) for c in ([0, 0], [1.5, 0], [40, 40])])
    yield "clusters", clusters, 6, 1.0  # far more agents in range than slots
    yield "coincident", np.zeros((5, 2)), 3, 1.0
    # A lattice with spacing equal to the range: every neighbour exactly at range, none in.
    lattice = np.stack(np.meshgrid(np.arange(6.0), np.arange(6.0)), axis=-1).reshape(-1, 2)
    yield "lattice-at-range", lattice, 4, 1.0
    # Diagonal neighbours at sqrt(2) on the same lattice: many exact ties for the slots.
    yield "lattice-ties", lattice, 3, 1.5


CASES = list(point_sets())


@pytest.mark.parametrize("table", [neighbour_table, neighbour_table_reference], ids=["fast", "reference"])
@pytest.mark.parametrize("name, positions, k, sensing_range", CASES, ids=[c[0] for c in CASES])
def test_grid_table_equals_brute_force(name, positions, k, sensing_range, table):
    idx, mask = table(positions, k, sensing_range)
    expected_idx, expected_mask = brute_force_table(positions, k, sensing_range)
    np.testing.assert_array_equal(mask, expected_mask)
    np.testing.assert_array_equal(idx, expected_idx)  # unused slots hold 0


def test_the_compiled_table_equals_the_reference_on_random_crowds():
    """The compiled neighbour table (rlorca/_kernel.c, the one the decision uses) against the
    numpy reference: random sizes, spreads, ranges and K, with coincident agents and ties."""
    from rlorca import neighbours

    if neighbours._kernel is None:
        pytest.skip("the compiled kernel is not built")
    rng = np.random.default_rng(11)
    for trial in range(80):
        n = int(rng.integers(0, 500))
        positions = rng.uniform(0, rng.uniform(0.5, 60), (n, 2))
        if trial % 4 == 0 and n > 4:
            positions[1] = positions[0]  # coincident
            positions[3] = positions[2] + [1.0, 0.0]
            positions[4] = positions[2] + [0.0, 1.0]  # two at the same distance from agent 2
        if trial % 7 == 0:
            positions = np.round(positions)  # a lattice of ties
        k, sensing_range = int(rng.integers(1, 16)), float(rng.uniform(0.3, 8.0))
        idx, mask = neighbour_table(positions, k, sensing_range)
        ref_idx, ref_mask = neighbour_table_reference(positions, k, sensing_range)
        np.testing.assert_array_equal(mask, ref_mask, err_msg=f"trial {trial}")
        np.testing.assert_array_equal(idx, ref_idx, err_msg=f"trial {trial}")


def test_nearest_within_by_hand():
    others = np.array([[3.0, 0.0], [1.0, 0.0], [0.0, 2.0], [5.0, 0.0], [0.0, -1.0]])
    np.testing.assert_array_equal(nearest_within(np.zeros(2), others, 3, 5.0), [1, 4, 2])
    np.testing.assert_array_equal(nearest_within(np.zeros(2), others, 10, 5.0), [1, 4, 2, 0])  # 5 m is out
    assert len(nearest_within(np.zeros(2), np.zeros((0, 2)), 3, 5.0)) == 0


def brute_force_pairs(positions, cutoff):
    n = len(positions)
    pairs = {}
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(positions[i] - positions[j])
            if d < cutoff:
                pairs[(i, j)] = d
    return pairs


@pytest.mark.parametrize("name, positions, k, sensing_range", CASES, ids=[c[0] for c in CASES])
def test_close_pairs_equal_brute_force(name, positions, k, sensing_range):
    i, j, d = close_pairs(positions, sensing_range)
    got = dict(zip(zip(i.tolist(), j.tolist()), d.tolist()))
    assert len(got) == len(i), "a pair was reported twice"
    assert np.all(i < j)
    expected = brute_force_pairs(positions, sensing_range)
    assert got.keys() == expected.keys()
    for pair, dist in expected.items():
        assert got[pair] == pytest.approx(dist, rel=1e-12)


def test_the_compiled_pair_search_finds_the_pairs_and_distances_of_the_reference():
    from rlorca import neighbours

    rng = np.random.default_rng(5)
    for trial in range(60):
        n = int(rng.integers(0, 400))
        positions = rng.uniform(0, rng.uniform(1, 40), (n, 2))
        if trial % 5 == 0 and n > 3:
            positions[1] = positions[0]  # a pair at distance 0
            positions[3] = positions[2] + [0.5, 0.0]  # one exactly at a cutoff of 0.5
        cutoff = float(rng.choice([0.5, rng.uniform(0.1, 3.0)]))
        i, j, d = close_pairs(positions, cutoff)
        ri, rj, rd = neighbours.close_pairs_reference(positions, cutoff)
        assert np.all(i < j)
        fast = sorted(zip(i.tolist(), j.tolist(), d.tolist()))
        ref = sorted(zip(ri.tolist(), rj.tolist(), rd.tolist()))
        assert fast == ref, f"trial {trial}"  # the same pairs, the distances to the bit

"""Action combination, paper eq. (combine): pseudo-distance and weights by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.combine import combination_weights, combine_actions, pseudo_distance


def test_agent_behind_its_neighbour_sees_the_euclidean_distance():
    # p = p_i - p_j = (-2, 1); j drives +x, away from i: p . v_j < 0.
    assert pseudo_distance(np.array([-2.0, 1.0]), np.array([1.0, 0.0]), beta=0.5) == pytest.approx(math.sqrt(5))


def test_agent_in_front_sees_the_along_track_part_shortened_by_gamma():
    # p = (3, 4), v_j = (2, 0): along = 3, across = |p x v| / |v| = 4, gamma = exp(-0.5 * 2).
    d = pseudo_distance(np.array([3.0, 4.0]), np.array([2.0, 0.0]), beta=0.5)
    assert d == pytest.approx(math.sqrt(4.0**2 + (math.exp(-1.0) * 3.0) ** 2), rel=1e-15)


def test_faster_neighbours_count_as_nearer():
    speeds = np.array([0.5, 1.0, 2.0, 4.0])
    d = pseudo_distance(np.tile([3.0, 1.0], (4, 1)), speeds[:, None] * np.array([1.0, 0.0]), beta=0.5)
    assert np.all(np.diff(d) < 0)
    assert np.all(d < math.sqrt(10)) and np.all(d >= 1.0)  # never below the across-track part


def test_standing_neighbour_and_zero_beta_give_the_euclidean_distance():
    p = np.array([3.0, 4.0])
    assert pseudo_distance(p, np.zeros(2), beta=0.5) == 5.0
    assert pseudo_distance(p, np.array([0.7, 0.2]), beta=0.0) == pytest.approx(5.0, rel=1e-15)


def test_pseudo_distance_is_vectorised():
    rng = np.random.default_rng(0)
    p, v = rng.normal(size=(4, 5, 2)), rng.normal(size=(4, 5, 2))
    d = pseudo_distance(p, v, 0.5)
    assert d.shape == (4, 5)
    for i in range(4):
        for k in range(5):
            assert d[i, k] == pseudo_distance(p[i, k], v[i, k], 0.5)


def test_weights_follow_exp_minus_alpha_d_over_d():
    d = np.array([0.5, 1.0, 2.0, 3.0])
    w = combination_weights(d, alpha=1.0)
    raw = np.exp(-d) / d
    np.testing.assert_allclose(w, raw / raw.sum(), rtol=1e-14)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)


def test_touching_neighbour_dominates_with_finite_weights():
    w = combination_weights(np.array([0.0, 1.0, 2.0]), alpha=1.0)
    assert np.all(np.isfinite(w))
    assert w[0] > 0.999
    assert w.sum() == pytest.approx(1.0, abs=1e-15)


def test_far_crowd_shares_the_weight_instead_of_underflowing():
    # exp(-1000) is 0 in float64; the weights must still be 1/3 each.
    w = combination_weights(np.array([1000.0, 1000.0, 1000.0]), alpha=1.0)
    np.testing.assert_allclose(w, [1 / 3] * 3, rtol=1e-14)


def test_masked_neighbours_get_no_weight():
    d = np.array([[1.0, 0.1, 2.0], [1.0, 1.0, 1.0]])
    mask = np.array([[True, False, True], [False, False, False]])
    w = combination_weights(d, alpha=1.0, mask=mask)
    assert w[0, 1] == 0.0
    assert w[0].sum() == pytest.approx(1.0)
    raw = np.exp(-np.array([1.0, 2.0])) / np.array([1.0, 2.0])
    np.testing.assert_allclose(w[0, [0, 2]], raw / raw.sum(), rtol=1e-14)
    np.testing.assert_array_equal(w[1], 0.0)  # nobody: all zero, not NaN


def test_combined_action_is_the_weighted_mean():
    actions = np.array([[1.0, 0.0], [0.0, -1.0], [0.5, 0.5]])
    np.testing.assert_allclose(combine_actions(actions, np.array([0.5, 0.25, 0.25])), [0.625, -0.125])

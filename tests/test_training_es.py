"""ES helpers by hand: centred ranks, the search gradient, Adam."""

import numpy as np
import pytest

from rlorca.training.es import Adam, compute_centered_ranks, compute_ranks, es_gradient


def test_ranks_by_hand():
    np.testing.assert_array_equal(compute_ranks(np.array([3.0, -1.0, 10.0, 0.5])), [2, 0, 3, 1])


def test_centered_ranks_by_hand():
    returns_n2 = np.array([[3.0, -1.0], [10.0, 0.5], [7.0, 2.0]])
    # ranks 0..5 over all six entries: 3 -> 3, -1 -> 0, 10 -> 5, 0.5 -> 1, 7 -> 4, 2 -> 2
    want = np.array([[3, 0], [5, 1], [4, 2]]) / 5.0 - 0.5
    np.testing.assert_allclose(compute_centered_ranks(returns_n2), want)


def test_centered_ranks_ignore_the_scale_and_outliers():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    y = np.array([-1e9, 2.0, 3.0, 1e9])
    np.testing.assert_array_equal(compute_centered_ranks(x), compute_centered_ranks(y))
    assert compute_centered_ranks(x).sum() == pytest.approx(0.0)


def test_es_gradient_by_hand():
    noise_nd = np.array([[1.0, 0.0], [0.0, 1.0]])
    # pair 0: + beats -, pair 1: - beats + ; ranks of [5, 1, 2, 4] are [3, 0, 1, 2] -> /3 - 0.5
    returns_n2 = np.array([[5.0, 1.0], [2.0, 4.0]])
    ranks = np.array([[3, 0], [1, 2]]) / 3.0 - 0.5
    want = ((ranks[:, 0] - ranks[:, 1])[:, None] * noise_nd).sum(0) / 4
    np.testing.assert_allclose(es_gradient(returns_n2, noise_nd), want)
    assert want[0] > 0 > want[1]


def test_es_gradient_checks_shapes():
    with pytest.raises(AssertionError):
        es_gradient(np.zeros((3, 2)), np.zeros((2, 5)))


def test_adam_first_step_is_lr_along_the_sign():
    adam = Adam(3, lr=0.1)
    theta = adam.step(np.zeros(3), np.array([2.0, -0.5, 0.0]))
    np.testing.assert_allclose(theta, [-0.1, 0.1, 0.0], atol=1e-6)


def test_adam_weight_decay_pulls_towards_zero():
    adam = Adam(2, lr=0.1, weight_decay=1.0)
    theta = adam.step(np.array([1.0, -1.0]), np.zeros(2))
    np.testing.assert_allclose(theta, [0.9, -0.9], atol=1e-6)


def test_adam_state_round_trip():
    a, b = Adam(2, lr=0.1), Adam(2, lr=0.1)
    theta = a.step(np.ones(2), np.array([1.0, 2.0]))
    b.load_state(a.state())
    np.testing.assert_array_equal(a.step(theta, np.ones(2)), b.step(theta, np.ones(2)))


def test_es_climbs_a_quadratic():
    rng = np.random.default_rng(0)
    target = np.array([1.0, -2.0, 0.5])
    theta, adam = np.zeros(3), Adam(3, lr=0.05)
    for _ in range(300):
        noise_nd = rng.standard_normal((8, 3))
        members = np.stack([theta + 0.1 * noise_nd, theta - 0.1 * noise_nd], axis=1)  # (n, 2, d)
        returns_n2 = -((members - target) ** 2).sum(-1)
        theta = adam.step(theta, -es_gradient(returns_n2, noise_nd))
    np.testing.assert_allclose(theta, target, atol=0.1)

"""The episode sampler: deterministic, within its stated bounds, and the validation set fixed."""

import numpy as np
import pytest

from rlorca.training.episodes import (
    EpisodeParams, Kind, sample_episodes, validation_episodes,
)


def test_same_generator_state_same_episodes():
    a = sample_episodes(np.random.default_rng(7), 50)
    b = sample_episodes(np.random.default_rng(7), 50)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_episodes_respect_the_bounds():
    p = EpisodeParams()
    eps = sample_episodes(np.random.default_rng(1), 400, p)
    assert eps.starts.shape == (400, 2, 4) and eps.goals.shape == (400, 2, 2)
    assert np.all(np.linalg.norm(eps.starts[:, 0, :2] - eps.starts[:, 1, :2], axis=1) >= p.min_separation)
    assert np.all(np.linalg.norm(eps.goals[:, 0] - eps.goals[:, 1], axis=1) >= p.min_separation)
    d0 = np.linalg.norm(eps.goals - eps.starts[..., :2], axis=2)
    assert d0.min() >= p.min_goal_distance
    assert d0.max() <= p.approach[1] + p.beyond[1] + 2 * p.lateral  # the longest path
    assert np.all((eps.starts[..., 3] >= 0) & (eps.starts[..., 3] <= p.bike.max_speed))
    assert np.all(np.abs(eps.starts[..., 2]) <= np.pi)
    counts = np.bincount(eps.kinds, minlength=len(Kind)) / 400
    np.testing.assert_allclose(counts, np.array(p.mix) / sum(p.mix), atol=0.07)
    assert (eps.starts[..., 3] == 0).mean() > 0.2  # some stand, some drive


def test_head_on_paths_are_opposite_and_overtaking_paths_alike():
    eps = sample_episodes(np.random.default_rng(2), 300)
    goal_dirs = eps.goals - eps.starts[..., :2]
    cos = np.einsum("ei,ei->e", goal_dirs[:, 0], goal_dirs[:, 1]) / np.prod(
        np.linalg.norm(goal_dirs, axis=2), axis=1)
    assert np.all(cos[eps.kinds == Kind.HEAD_ON] < -0.8)
    assert np.all(cos[eps.kinds == Kind.OVERTAKING] > 0.8)


def test_only_chosen_kinds_are_drawn():
    eps = sample_episodes(np.random.default_rng(3), 40, EpisodeParams(mix=(0, 1, 0, 0)))
    assert np.all(eps.kinds == Kind.HEAD_ON)


def test_validation_set_is_fixed_and_unlike_training_draws():
    a, b = validation_episodes(20), validation_episodes(20)
    np.testing.assert_array_equal(a.starts, b.starts)
    train = sample_episodes(np.random.default_rng(np.random.SeedSequence(0, spawn_key=(0,))), 20)
    assert not np.allclose(a.starts, train.starts)


@pytest.mark.parametrize("bad", [
    {"mix": (1.0, 0.0)}, {"mix": (0, 0, 0, 0)}, {"approach": (3.0, 1.0)}, {"standing": 1.5},
    {"min_separation": 0.4},
])
def test_bad_parameters_are_rejected(bad):
    with pytest.raises(ValueError):
        EpisodeParams(**bad)

"""ORCA's velocity LP (RVO2's linearProgram1/2/3): hand cases and brute-force optimality."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.linear_program import solve_velocity
from rlorca.orca import Lines

NO_LINES = Lines(np.zeros((0, 2)), np.zeros((0, 2)))
# Half-planes, permitted to the left of the direction:
X_AT_MOST = lambda c: ((c, 0.0), (0.0, 1.0))  # noqa: E731  x <= c
X_AT_LEAST = lambda c: ((c, 0.0), (0.0, -1.0))  # noqa: E731  x >= c
Y_AT_MOST = lambda c: ((0.0, c), (-1.0, 0.0))  # noqa: E731  y <= c
Y_AT_LEAST = lambda c: ((0.0, c), (1.0, 0.0))  # noqa: E731  y >= c


def make_lines(*lines):
    return Lines(np.array([p for p, _ in lines], float), np.array([d for _, d in lines], float))


def test_no_lines_clips_the_preferred_velocity_to_the_speed_circle():
    v, feasible = solve_velocity(NO_LINES, np.array([3.0, 4.0]), 1.0)
    np.testing.assert_allclose(v, [0.6, 0.8], atol=1e-15)
    assert feasible
    v, _ = solve_velocity(NO_LINES, np.array([0.3, -0.1]), 1.0)
    np.testing.assert_array_equal(v, [0.3, -0.1])


def test_one_line_projects_the_preferred_velocity():
    v, feasible = solve_velocity(make_lines(X_AT_MOST(0.5)), np.array([0.8, 0.3]), 2.0)
    np.testing.assert_allclose(v, [0.5, 0.3], atol=1e-15)
    assert feasible


def test_one_line_already_satisfied_changes_nothing():
    v, feasible = solve_velocity(make_lines(X_AT_MOST(0.5)), np.array([0.2, 0.3]), 2.0)
    np.testing.assert_array_equal(v, [0.2, 0.3])
    assert feasible


def test_projection_that_leaves_the_speed_circle_stops_at_the_corner():
    # The disc of radius 1 cut by x <= 0.5; nearest point to (0.9, 0.9) is the corner
    # (0.5, sqrt(0.75)), since the nearest point of the circle, (0.707, 0.707), has x > 0.5.
    v, feasible = solve_velocity(make_lines(X_AT_MOST(0.5)), np.array([0.9, 0.9]), 1.0)
    np.testing.assert_allclose(v, [0.5, math.sqrt(0.75)], atol=1e-15)
    assert feasible


def test_two_lines_meet_at_a_corner():
    v, feasible = solve_velocity(make_lines(X_AT_MOST(0.5), Y_AT_MOST(0.2)), np.array([1.0, 1.0]), 2.0)
    np.testing.assert_allclose(v, [0.5, 0.2], atol=1e-15)
    assert feasible


def test_infeasible_pair_returns_the_point_on_the_bisector():
    # x <= -2 and y >= 2 never meet inside the unit speed circle. The largest violation
    # max(x + 2, 2 - y) is smallest on the bisector y = -x, as far out as the circle allows.
    v, feasible = solve_velocity(make_lines(X_AT_MOST(-2.0), Y_AT_LEAST(2.0)), np.array([1.0, 0.0]), 1.0)
    assert not feasible
    np.testing.assert_allclose(v, [-math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)


def test_opposite_parallel_lines_meet_in_the_middle():
    lines = make_lines(X_AT_MOST(-0.5), X_AT_LEAST(0.5))
    v, feasible = solve_velocity(lines, np.array([0.7, 0.1]), 1.0)
    assert not feasible
    assert v[0] == pytest.approx(0.0, abs=1e-12)  # both violated by 0.5; y is free
    np.testing.assert_allclose(lines.slack(v), [-0.5, -0.5], atol=1e-12)
    assert np.linalg.norm(v) <= 1.0 + 1e-12


# -- brute force -----------------------------------------------------------------------------


def disc_samples(rng, radius, n=40000):
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def random_lines(rng, k, spread):
    angles = rng.uniform(-np.pi, np.pi, k)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    points = rng.uniform(-spread, spread, (k, 2))
    return Lines(points, directions)


def test_feasible_answers_are_the_nearest_feasible_velocity():
    rng = np.random.default_rng(11)
    checked = 0
    while checked < 40:
        lines = random_lines(rng, int(rng.integers(1, 6)), 0.8)
        preferred = rng.uniform(-2, 2, 2)
        v, feasible = solve_velocity(lines, preferred, 1.5)
        if not feasible:
            continue
        checked += 1
        assert np.all(lines.slack(v) >= -1e-9) and np.linalg.norm(v) <= 1.5 + 1e-9
        # Samples all over the speed disc, and densely around the answer (local optimality).
        samples = np.vstack([disc_samples(rng, 1.5), v + disc_samples(rng, 0.05, 10000)])
        samples = samples[np.linalg.norm(samples, axis=1) <= 1.5]
        ok = samples[np.all(lines.slack(samples) >= 0, axis=1)]
        best = np.linalg.norm(ok - preferred, axis=1).min()
        found = np.linalg.norm(v - preferred)
        assert found <= best + 1e-9, "a sampled feasible velocity is nearer the preferred one"
        assert found >= best - 0.01, "the sampling should come near the optimum"


def test_infeasible_answers_minimise_the_largest_violation():
    rng = np.random.default_rng(12)
    checked = 0
    while checked < 40:
        lines = random_lines(rng, int(rng.integers(2, 6)), 2.5)
        v, feasible = solve_velocity(lines, rng.uniform(-1, 1, 2), 1.0)
        if feasible:
            continue
        checked += 1
        assert np.linalg.norm(v) <= 1.0 + 1e-9
        worst = -lines.slack(v).min()
        assert worst > 0
        samples = np.vstack([disc_samples(rng, 1.0), v + disc_samples(rng, 0.05, 10000)])
        samples = samples[np.linalg.norm(samples, axis=1) <= 1.0]
        sampled = -lines.slack(samples).min(axis=1)
        assert worst <= sampled.min() + 1e-9, "a sampled velocity violates the lines less"
        assert worst >= sampled.min() - 0.01

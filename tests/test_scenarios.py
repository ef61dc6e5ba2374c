"""Scenario geometry by hand, seeded randomness, and argument checking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlorca.dynamics.bicycle import BicycleParams
from rlorca.scenarios import DEFAULT_AGENTS, SCENARIOS, make_scenario

BIKE = BicycleParams()  # radius 0.25 m: one diameter is 0.5 m


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def test_swap_ring_by_hand():
    # 4 agents 4 diameters (2 m) apart: a square with side 2, circumradius sqrt(2).
    s = make_scenario("swap", agents=4, spacing=4.0)
    assert s.agents == 4
    np.testing.assert_allclose(np.linalg.norm(s.starts[:, :2], axis=1), math.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(s.starts[0, :2], [math.sqrt(2), 0.0], atol=1e-12)
    gaps = np.linalg.norm(s.starts[:, :2] - np.roll(s.starts[:, :2], 1, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 2.0, atol=1e-12)
    np.testing.assert_allclose(s.goals, -s.starts[:, :2], atol=1e-15)  # antipodal
    facing = np.arctan2(-s.starts[:, 1], -s.starts[:, 0])  # towards the centre
    np.testing.assert_allclose(wrap(s.starts[:, 2] - facing), 0.0, atol=1e-12)
    np.testing.assert_array_equal(s.starts[:, 3], 0.0)
    # 2 sqrt(2) m at 1 m/s, twice, plus 20 s, rounded up.
    assert s.max_time == math.ceil(2 * 2 * math.sqrt(2) + 20)


@pytest.mark.parametrize("n", [3, 8, 42])
def test_ring_radius_follows_from_the_spacing(n):
    s = make_scenario("swap", agents=n, spacing=3.0)
    radius = 3.0 * 0.5 / (2 * math.sin(math.pi / n))
    np.testing.assert_allclose(np.linalg.norm(s.starts[:, :2], axis=1), radius, rtol=1e-12)
    gaps = np.linalg.norm(s.starts[:, :2] - np.roll(s.starts[:, :2], 1, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 1.5, rtol=1e-12)


def test_circle_heads_at_the_clockwise_neighbour_at_half_speed():
    s = make_scenario("circle", agents=4, spacing=4.0)
    r = math.sqrt(2)
    # Agent 0 at (r, 0); its clockwise neighbour is agent 3 at (0, -r): heading -135 deg.
    assert wrap(s.starts[0, 2] - (-3 * math.pi / 4)) == pytest.approx(0.0, abs=1e-12)
    angles = np.arctan2(s.starts[:, 1], s.starts[:, 0])
    assert np.all(wrap(np.roll(angles, 1) - angles) < 0)  # the target lies clockwise
    for i in range(4):
        towards = s.starts[i - 1, :2] - s.starts[i, :2]
        assert wrap(s.starts[i, 2] - math.atan2(towards[1], towards[0])) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(s.starts[:, 3], 0.5 * BIKE.max_speed)
    np.testing.assert_allclose(s.goals, -s.starts[:, :2], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(s.starts[:, :2], axis=1), r, atol=1e-12)


@pytest.mark.parametrize("n", [20, 7])
def test_flower_goals_lie_on_the_other_ring_through_the_centre(n):
    s = make_scenario("flower", agents=n, spacing=4.0)
    n_out = (n + 1) // 2
    r_out = 4.0 * 0.5 / (2 * math.sin(math.pi / n_out))
    r_in = 0.6 * r_out  # FLOWER_INNER_RATIO, by hand
    start, goal = s.starts[:, :2], s.goals
    radii = np.linalg.norm(start, axis=1)
    np.testing.assert_allclose(radii[:n_out], r_out, rtol=1e-12)
    np.testing.assert_allclose(radii[n_out:], r_in, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(goal, axis=1), np.where(np.arange(n) < n_out, r_in, r_out), rtol=1e-12)
    cross = start[:, 0] * goal[:, 1] - start[:, 1] * goal[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)  # on the line through the centre
    assert np.all(np.einsum("ni,ni->n", start, goal) < 0)  # on the far side
    # The inner ring sits half a step round from the outer one.
    inner_angles = np.arctan2(start[n_out:, 1], start[n_out:, 0])
    assert wrap(inner_angles[0] - math.pi / n_out) == pytest.approx(0.0, abs=1e-12)
    facing = np.arctan2(-start[:, 1], -start[:, 0])
    np.testing.assert_allclose(wrap(s.starts[:, 2] - facing), 0.0, atol=1e-12)


def test_random_is_seeded_and_reproducible():
    a = make_scenario("random", agents=20, seed=7)
    b = make_scenario("random", agents=20, seed=7)
    c = make_scenario("random", agents=20, seed=8)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.goals, b.goals)
    assert not np.array_equal(a.starts, c.starts)


@pytest.mark.parametrize("seed", range(5))
def test_random_keeps_its_gaps(seed):
    s = make_scenario("random", agents=20, spacing=4.0, seed=seed)
    side = 4.0 * 0.5 * math.sqrt(20)
    for points in (s.starts[:, :2], s.goals):
        d = np.linalg.norm(points[:, None] - points[None], axis=2)
        d[np.diag_indices(20)] = np.inf
        assert d.min() >= 2 * 0.5  # two diameters
        assert np.all(np.abs(points) <= side / 2)
    assert s.straight_distances.min() >= side / 4
    np.testing.assert_array_equal(s.starts[:, 3], 0.0)
    assert np.all(np.abs(s.starts[:, 2]) <= math.pi)


def test_random_placement_decides_as_the_check_against_every_point_would():
    """The grid in _spread checks a draw against nearby points only: every draw it accepts
    keeps its gap to all points placed before, and every draw it rejects was too close to
    one of them (the decisions of the plain O(n^2) rejection sampler), on random sizes."""
    from rlorca import scenarios

    rng = np.random.default_rng(11)
    for trial in range(20):
        n, gap = int(rng.integers(2, 300)), float(rng.uniform(0.3, 2.0))
        side = gap * math.sqrt(n) * float(rng.uniform(1.6, 4.0))
        seed = int(rng.integers(1 << 30))
        pts = scenarios._spread(np.random.default_rng(seed), n, side, gap)
        replay, placed = np.random.default_rng(seed), []
        for _ in range(n):  # the plain sampler on the same draws
            while True:
                p = replay.uniform(-side / 2, side / 2, size=2)
                if not placed or np.min(np.linalg.norm(np.array(placed) - p, axis=1)) >= gap:
                    placed.append(p)
                    break
        np.testing.assert_array_equal(pts, np.array(placed))


def test_defaults():
    for name in SCENARIOS:
        s = make_scenario(name)
        assert s.agents == DEFAULT_AGENTS[name] and s.name == name and s.seed == 0
        assert s.spacing <= 4.0
    assert make_scenario("swap", agents=3, max_time=12.5).max_time == 12.5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(name="swirl"), "swap, circle, flower, random"),
        (dict(name="swap", agents=1), "at least 2"),
        (dict(name="flower", agents=3), "at least 4"),
        (dict(name="random", agents=0), "at least 1"),
        (dict(name="swap", spacing=0.0), "spacing"),
        (dict(name="swap", spacing=float("nan")), "spacing"),
        (dict(name="circle", spacing=0.5), "overlapping"),
        (dict(name="swap", max_time=-1.0), "max_time"),
        (dict(name="swap", max_time=float("inf")), "max_time"),
        (dict(name="random", agents=30, spacing=0.2), "spacing"),  # cannot be packed
    ],
)
def test_bad_arguments_raise_helpful_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_scenario(**kwargs)


def test_perturbed_starts_move_each_start_a_little_and_nothing_else():
    from rlorca.scenarios import perturb_starts

    base = make_scenario("flower", 20)
    a, b, c = perturb_starts(base, 3), perturb_starts(base, 3), perturb_starts(base, 4)
    np.testing.assert_array_equal(a.starts, b.starts)  # seeded
    assert not np.array_equal(a.starts, c.starts)
    moved = a.starts - base.starts
    assert 0.0 < np.abs(moved[:, :3]).max() < 0.06  # 1 cm, 0.01 rad: within 6 sigma
    np.testing.assert_array_equal(moved[:, 3], 0.0)  # speeds stay
    np.testing.assert_array_equal(a.goals, base.goals)
    assert a.max_time == base.max_time and a.name == base.name
    np.testing.assert_array_equal(perturb_starts(base, 3, sigma=0.0, sigma_heading=0.0).starts, base.starts)
    with pytest.raises(ValueError, match="sigma"):
        perturb_starts(base, 0, sigma=-0.1)

"""The safety QP: hand cases, a brute-force reference, infeasible and broken inputs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rlorca.safety import Status, filter_action, max_violation

BOX_LO, BOX_HI = np.array([-1.0, -1.0]), np.array([1.0, 1.0])


def test_already_safe_action_is_returned_unchanged():
    target = np.array([0.3, -0.2])
    result = filter_action(target, np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0.0, -0.5]), BOX_LO, BOX_HI)
    assert result.status is Status.FREE
    np.testing.assert_array_equal(result.action, target)
    assert result.violation == 0.0


def test_no_constraints_only_clips_to_the_box():
    result = filter_action(np.array([3.0, -0.5]), np.zeros((0, 2)), np.zeros(0), BOX_LO, BOX_HI)
    assert result.status is Status.FREE
    np.testing.assert_array_equal(result.action, [1.0, -0.5])


def test_one_active_constraint_gives_the_projection():
    # u1 + u2 >= 1 from the origin: the foot of the perpendicular, (0.5, 0.5).
    result = filter_action(np.zeros(2), np.array([[1.0, 1.0]]), np.array([1.0]), BOX_LO, BOX_HI)
    assert result.status is Status.SOLVED
    np.testing.assert_allclose(result.action, [0.5, 0.5], atol=1e-7)
    assert result.violation <= 1e-6


def test_the_box_is_respected():
    # From (-1, 0), the projection on u1 + u2 >= 1.5 would be (-0.25, 1.25), outside u2 <= 1;
    # along the line's part inside the box the distance grows away from the corner (0.5, 1).
    result = filter_action(np.array([-1.0, 0.0]), np.array([[1.0, 1.0]]), np.array([1.5]), BOX_LO, BOX_HI)
    assert result.status is Status.SOLVED
    np.testing.assert_allclose(result.action, [0.5, 1.0], atol=1e-7)


def test_distance_is_measured_from_the_target_not_its_clipped_copy():
    # Paper eq. (mca) minimises |a - a_comb|^2 over the box. From (0.2, 1.4) the foot on
    # u1 + u2 <= 0.5 is (-0.35, 0.85), inside the box; from the clipped (0.2, 1) it would be
    # (-0.15, 0.65).
    result = filter_action(np.array([0.2, 1.4]), np.array([[-1.0, -1.0]]), np.array([-0.5]), BOX_LO, BOX_HI)
    assert result.status is Status.SOLVED
    np.testing.assert_allclose(result.action, [-0.35, 0.85], atol=1e-7)


def test_contradictory_constraints_minimise_the_largest_violation():
    # u1 >= 0.5 and u1 <= -0.5: the least worst violation is 0.5, at u1 = 0; u2 stays as
    # close to the target as it can.
    G, h = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0.5, 0.5])
    result = filter_action(np.array([0.3, 0.2]), G, h, BOX_LO, BOX_HI)
    assert result.status is Status.RELAXED
    assert result.violation == pytest.approx(0.5, abs=1e-7)
    np.testing.assert_allclose(result.action, [0.0, 0.2], atol=1e-4)
    assert result.violation == pytest.approx(max_violation(G, h, result.action), abs=1e-12)


def test_constraint_beyond_the_box_is_met_as_far_as_the_box_allows():
    # u1 >= 2 with u1 <= 1: violation 1 at u1 = 1.
    result = filter_action(np.array([0.3, 0.2]), np.array([[1.0, 0.0]]), np.array([2.0]), BOX_LO, BOX_HI)
    assert result.status is Status.RELAXED
    assert result.violation == pytest.approx(1.0, abs=1e-7)
    np.testing.assert_allclose(result.action, [1.0, 0.2], atol=1e-4)


def reference_projection(target, G, h, lo, hi):
    """The nearest point of the polygon {G u >= h, lo <= u <= hi} to ``target``, by brute
    force: the optimum is the target itself, the foot on one edge line, or a vertex."""
    rows = np.vstack([G, np.eye(2), -np.eye(2)])
    rhs = np.concatenate([h, lo, -hi])
    candidates = [target]
    for a, b in zip(rows, rhs):
        candidates.append(target + (b - a @ target) / (a @ a) * a)
    for (a1, b1), (a2, b2) in itertools.combinations(zip(rows, rhs), 2):
        m = np.array([a1, a2])
        if abs(np.linalg.det(m)) > 1e-12:
            candidates.append(np.linalg.solve(m, [b1, b2]))
    feasible = [c for c in candidates if np.all(rows @ c >= rhs - 1e-12)]
    if not feasible:
        return None
    return min(feasible, key=lambda c: np.linalg.norm(c - target))


def test_solved_actions_match_a_brute_force_projection():
    rng = np.random.default_rng(5)
    solved = 0
    for case in range(150):
        k = int(rng.integers(1, 5))
        angles = rng.uniform(-np.pi, np.pi, k)
        G = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.2, 2.0, (k, 1))
        h = rng.uniform(-1.0, 0.8, k)
        lo = np.array([-1.0, rng.uniform(-1.0, 0.0)])
        hi = np.array([1.0, rng.uniform(0.0, 1.0)])
        target = rng.uniform(-1.5, 1.5, 2)
        result = filter_action(target, G, h, lo, hi)
        expected = reference_projection(target, G, h, lo, hi)
        assert np.all(result.action >= lo) and np.all(result.action <= hi)
        if expected is None:
            assert result.status is Status.RELAXED, f"case {case}"
            continue
        assert result.status in (Status.FREE, Status.SOLVED), f"case {case}: {result}"
        solved += result.status is Status.SOLVED
        np.testing.assert_allclose(result.action, expected, atol=1e-6, err_msg=f"case {case}")
    assert solved >= 30


def test_relaxed_violation_matches_a_grid_search():
    rng = np.random.default_rng(6)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 301), np.linspace(-1, 1, 301)), axis=-1).reshape(-1, 2)
    relaxed = 0
    while relaxed < 10:
        k = int(rng.integers(2, 6))
        angles = rng.uniform(-np.pi, np.pi, k)
        G = np.column_stack([np.cos(angles), np.sin(angles)])
        h = rng.uniform(0.0, 1.5, k)
        result = filter_action(rng.uniform(-1, 1, 2), G, h, BOX_LO, BOX_HI)
        if result.status is not Status.RELAXED:
            continue
        relaxed += 1
        best = np.max(h[None] - grid @ G.T, axis=1).min()
        assert result.violation <= best + 1e-6
        assert result.violation >= best - 0.01  # grid step 0.0067, unit rows


@pytest.mark.parametrize(
    "target, G, h, lo, hi",
    [
        ([np.nan, 0.2], [[1.0, 0.0]], [0.5], BOX_LO, BOX_HI),
        ([np.inf, -np.inf], [[1.0, 0.0]], [0.5], BOX_LO, BOX_HI),
        ([0.0, 0.0], [[np.nan, 0.0], [1.0, 0.0]], [0.5, 0.2], BOX_LO, BOX_HI),
        ([0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]], [np.inf, np.nan], BOX_LO, BOX_HI),
        ([0.0, 0.0], [[1e300, 1e300]], [1e300], BOX_LO, BOX_HI),
        ([0.0, 0.0], [[0.0, 0.0]], [0.5], BOX_LO, BOX_HI),
        ([0.0, 0.0], [[1.0, 0.0]], [0.5], [np.nan, np.nan], BOX_HI),
        ([0.0, 0.0], [[1.0, 0.0]], [0.5], BOX_LO, [np.nan, np.inf]),
        ([0.5, 0.5], [[1.0, 0.0]], [0.5], BOX_HI, BOX_LO),  # an empty box
    ],
    ids=["nan-target", "inf-target", "nan-row", "inf-nan-h", "huge-row", "zero-row", "nan-lo",
         "nan-hi", "empty-box"],
)
def test_broken_inputs_give_a_finite_action(target, G, h, lo, hi):
    result = filter_action(np.array(target), np.array(G), np.array(h), np.array(lo), np.array(hi))
    assert np.all(np.isfinite(result.action)), result
    assert np.isfinite(result.violation)
    assert isinstance(result.status, Status)


@pytest.mark.parametrize("weighted", [False, True], ids=["plain", "steer-weights"])
def test_the_batch_filter_equals_the_one_agent_filter_everywhere(weighted):
    # filter_batch enumerates the QP exactly; filter_action uses a closed form for one active
    # row and piqp otherwise. Random problems: free, one active row, vertices, infeasible;
    # with steering weights of 1, 8 and 0.5 mixed in the batch, or none.
    from rlorca.safety import filter_batch

    rng = np.random.default_rng(0)
    b, k = 600, 8
    targets = rng.uniform(-1.5, 1.5, (b, 2))
    G = rng.normal(size=(b, k, 2)) * rng.uniform(0.01, 1.0, (b, k, 1))
    h = rng.normal(size=(b, k)) * 0.3 - 0.4
    mask = rng.uniform(size=(b, k)) < 0.7
    lo = np.column_stack([-np.ones(b), rng.uniform(-1, 0, b)])
    hi = np.column_stack([np.ones(b), rng.uniform(0, 1, b)])
    weights = rng.choice([1.0, 8.0, 0.5], b) if weighted else np.ones(b)
    hard = rng.integers(0, 4, b)  # leading rows kept whole when infeasible (the obstacles')
    actions, status, violation = filter_batch(targets, G, h, mask, lo, hi, weights if weighted else None, hard=hard)
    seen = set()
    for i in range(b):
        one = filter_action(targets[i], G[i][mask[i]], h[i][mask[i]], lo[i], hi[i], steer_weight=weights[i],
                            hard=int(np.count_nonzero(mask[i][:hard[i]])))
        assert int(one.status) == int(status[i]), i
        np.testing.assert_allclose(actions[i], one.action, atol=1e-5, err_msg=str(i))
        assert violation[i] == pytest.approx(one.violation, abs=1e-9)
        seen.add((Status(int(status[i])), weights[i]))
    assert np.all(actions >= lo) and np.all(actions <= hi)
    for w in (1.0, 8.0) if weighted else (1.0,):
        assert {(Status.FREE, w), (Status.SOLVED, w), (Status.RELAXED, w)} <= seen, w


def test_one_active_row_is_solved_in_closed_form_as_piqp_would():
    from rlorca import safety

    G, h = np.array([[1.0, 0.5]]), np.array([0.9])
    target = np.array([0.1, 0.2])
    result = safety.filter_action(target, G, h, BOX_LO, BOX_HI)
    # projection onto 1.0 u0 + 0.5 u1 = 0.9: t + (0.9 - 0.2) / 1.25 * (1, 0.5)
    np.testing.assert_allclose(result.action, [0.1 + 0.56, 0.2 + 0.28], atol=1e-15)
    assert result.status is Status.SOLVED
    x = safety._solve(safety._HARD_P, -2.0 * target, np.asfortranarray(G), h, BOX_LO, BOX_HI)
    np.testing.assert_allclose(result.action, x, atol=1e-6)


def test_a_steering_weight_gives_the_nearest_action_in_the_weighted_distance():
    # Brute force in u itself: the feasible polygon's vertices and, on each edge line, the
    # foot of the weighted projection; the smallest w du_steer^2 + du_accel^2 wins.
    rng = np.random.default_rng(11)
    solved = 0
    for case in range(150):
        w = float(rng.choice([0.25, 4.0, 8.0]))
        k = int(rng.integers(1, 5))
        angles = rng.uniform(-np.pi, np.pi, k)
        G = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.2, 2.0, (k, 1))
        h = rng.uniform(-1.0, 0.8, k)
        lo, hi = np.array([-1.0, rng.uniform(-1.0, 0.0)]), np.array([1.0, rng.uniform(0.0, 1.0)])
        target = rng.uniform(-1.5, 1.5, 2)
        rows = np.vstack([G, np.eye(2), -np.eye(2)])
        rhs = np.concatenate([h, lo, -hi])
        inv = np.array([1.0 / w, 1.0])  # W^-1: the weighted foot is target + W^-1 a t
        candidates = [target] + [target + (b - a @ target) / (a @ (inv * a)) * inv * a for a, b in zip(rows, rhs)]
        for (a1, b1), (a2, b2) in itertools.combinations(zip(rows, rhs), 2):
            if abs(np.linalg.det(np.array([a1, a2]))) > 1e-12:
                candidates.append(np.linalg.solve(np.array([a1, a2]), [b1, b2]))
        feasible = [c for c in candidates if np.all(rows @ c >= rhs - 1e-12)]
        result = filter_action(target, G, h, lo, hi, steer_weight=w)
        assert np.all(result.action >= lo) and np.all(result.action <= hi)
        if not feasible:
            assert result.status is Status.RELAXED, f"case {case}"
            continue
        expected = min(feasible, key=lambda c: w * (c[0] - target[0]) ** 2 + (c[1] - target[1]) ** 2)
        solved += result.status is Status.SOLVED
        np.testing.assert_allclose(result.action, expected, atol=1e-6, err_msg=f"case {case}, w {w}")
    assert solved >= 30


def test_weighted_steering_is_given_up_last():
    # One row, u_steer - u_accel >= 0: steering right (u_steer < 0) only while braking as
    # hard. The target asks for hard right at constant speed; the plain distance meets the
    # row halfway (-0.4, -0.4), the weighted one keeps most of the turn and brakes for it.
    plain = filter_action([-0.8, 0.0], [[1.0, -1.0]], [0.0], BOX_LO, BOX_HI)
    heavy = filter_action([-0.8, 0.0], [[1.0, -1.0]], [0.0], BOX_LO, BOX_HI, steer_weight=8.0)
    np.testing.assert_allclose(plain.action, [-0.4, -0.4], atol=1e-9)
    np.testing.assert_allclose(heavy.action, [-0.8 / 1.125, -0.8 / 1.125], atol=1e-9)
    assert heavy.status is plain.status is Status.SOLVED
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="steer_weight"):
            filter_action([0.0, 0.0], [[1.0, 0.0]], [0.5], BOX_LO, BOX_HI, steer_weight=bad)



def _infeasible_cases(rng, count, weighted=False):
    """Random problems whose rows leave no room in the box, each with a brake action in the box."""
    found = 0
    while found < count:
        k = int(rng.integers(2, 7))
        angles = rng.uniform(-np.pi, np.pi, k)
        G = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.05, 2.0, (k, 1))
        h = rng.uniform(-0.5, 1.5, k)
        lo = np.array([-1.0, rng.uniform(-1.0, 0.0)])
        hi = np.array([1.0, rng.uniform(lo[1], 1.0)])
        brake = np.array([rng.choice([0.0, rng.uniform(-1, 1)]), rng.choice([lo[1], rng.uniform(lo[1], hi[1])])])
        weight = float(rng.choice([1.0, 8.0, 0.5])) if weighted else 1.0
        result = filter_action(rng.uniform(-1.5, 1.5, 2), G, h, lo, hi, weight, brake=brake)
        if result.status is Status.RELAXED:
            found += 1
            yield G, h, lo, hi, brake, result


@pytest.mark.parametrize("weighted", [False, True], ids=["plain", "steer-weights"])
def test_an_infeasible_filter_is_no_worse_than_braking_for_any_row(weighted):
    # The property of the fallback: with no action meeting every row, the action chosen
    # violates each row at most as much as braking does (FEASIBILITY_TOL aside).
    rng = np.random.default_rng(11)
    for case, (G, h, lo, hi, brake, result) in enumerate(_infeasible_cases(rng, 300, weighted)):
        u = result.action
        assert np.all(u >= lo) and np.all(u <= hi), f"case {case}"
        mine, braking = h - G @ u, np.maximum(h - G @ brake, 0.0)
        assert np.all(mine <= braking + 1e-9), f"case {case}: {mine} against braking's {braking}"
        assert result.violation == pytest.approx(max(0.0, mine.max()), abs=1e-12)


def test_among_those_its_largest_violation_is_the_least():
    # ... and no action that is also no worse than braking for every row violates less: a
    # grid over the box, keeping the points that meet braking's floors.
    rng = np.random.default_rng(12)
    for case, (G, h, lo, hi, brake, result) in enumerate(_infeasible_cases(rng, 40)):
        xs, ys = np.linspace(lo[0], hi[0], 201), np.linspace(lo[1], hi[1], 201)
        grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        floors = np.minimum(h, G @ brake)
        admissible = grid[np.all(grid @ G.T >= floors - 1e-12, axis=1)]
        admissible = np.vstack([admissible, brake])
        best = np.max(h[None] - admissible @ G.T, axis=1).min()
        assert result.violation <= best + 1e-9, f"case {case}"


def test_backing_off_it_does_not_buy_room_ahead_with_the_agent_behind():
    # u[1] is the acceleration, reversing allowed down to -1; the brake action, -0.3, stops.
    # Ahead: -u1 >= 1.2 (reverse harder than the box allows; braking misses it by 1.5).
    # Behind: u1 >= -0.5 (braking meets it). RVO2's least violation (no brake given) evens
    # the two at u1 = -0.85, 0.35 into the one behind; with the brake it stops at -0.5.
    G, h = np.array([[0.0, -1.0], [0.0, 1.0]]), np.array([1.2, -0.5])
    plain = filter_action(np.array([0.0, -1.0]), G, h, BOX_LO, BOX_HI)
    assert plain.status is Status.RELAXED
    np.testing.assert_allclose(plain.action, [0.0, -0.85], atol=1e-9)
    safe = filter_action(np.array([0.0, -1.0]), G, h, BOX_LO, BOX_HI, brake=np.array([0.0, -0.3]))
    assert safe.status is Status.RELAXED
    np.testing.assert_allclose(safe.action, [0.0, -0.5], atol=1e-9)
    assert safe.violation == pytest.approx(0.7)
    assert max_violation(G[1:], h[1:], safe.action) <= 1e-12  # the one behind: untouched


def test_without_a_corner_it_brakes():
    # An empty box has no vertex: FALLBACK, braking (no worse than itself), finite.
    G, h = np.array([[1.0, 0.0]]), np.array([0.5])
    result = filter_action(np.array([0.5, 0.5]), G, h, BOX_HI, BOX_LO, brake=np.array([0.0, -1.0]))
    assert result.status is Status.FALLBACK
    assert np.all(np.isfinite(result.action))


def _least_largest_violation(G, h, lo, hi, fixed=None):
    """scipy's LP, independent of the enumeration: min t over the box subject to G u + t >= h
    and, for each ``(row, floor)`` of ``fixed``, row . u >= floor."""
    from scipy.optimize import linprog

    a_ub = [[-g0, -g1, -1.0] for g0, g1 in G]
    b_ub = [-v for v in h]
    for (g0, g1), floor in fixed or ():
        a_ub.append([-g0, -g1, 0.0])
        b_ub.append(-floor)
    out = linprog([0.0, 0.0, 1.0], A_ub=a_ub, b_ub=b_ub, bounds=[(lo[0], hi[0]), (lo[1], hi[1]), (None, None)],
                  method="highs")
    assert out.status == 0, out.message
    return float(out.fun)


def _walls_and_neighbours(rng, count):
    """Random infeasible problems of 1-3 obstacle rows first, then 1-5 neighbours' rows."""
    found = 0
    while found < count:
        hard, soft = int(rng.integers(1, 4)), int(rng.integers(1, 6))
        angles = rng.uniform(-np.pi, np.pi, hard + soft)
        G = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.05, 2.0, (hard + soft, 1))
        h = rng.uniform(-0.5, 1.5, hard + soft)
        lo = np.array([-1.0, rng.uniform(-1.0, 0.0)])
        hi = np.array([1.0, rng.uniform(lo[1], 1.0)])
        weight = float(rng.choice([1.0, 8.0]))
        result = filter_action(rng.uniform(-1.5, 1.5, 2), G, h, lo, hi, weight, hard=hard)
        if result.status is Status.RELAXED:
            found += 1
            yield G, h, lo, hi, hard, result


def test_an_infeasible_filter_keeps_the_obstacle_rows_whole():
    # The fallback relaxes the neighbours' rows only, as RVO2's linearProgram3 does: where
    # some action in the box meets every obstacle row, the one chosen meets them all, and
    # the neighbours' largest violation is the least any such action has (scipy's LP says
    # what that is); where none does, the obstacle rows are violated as little as the box
    # allows, and the neighbours' rows least among those actions.
    rng = np.random.default_rng(21)
    walls_met = walls_relaxed = 0
    for case, (G, h, lo, hi, hard, result) in enumerate(_walls_and_neighbours(rng, 300)):
        u = result.action
        assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12), f"case {case}"
        wall_least = max(0.0, _least_largest_violation(G[:hard], h[:hard], lo, hi))
        wall_mine = max_violation(G[:hard], h[:hard], u)
        assert wall_mine <= wall_least + 1e-7, f"case {case}: walls violated by {wall_mine}, least {wall_least}"
        walls = list(zip(G[:hard].tolist(), (h[:hard] - wall_least - 1e-9).tolist()))
        rest_least = _least_largest_violation(G[hard:], h[hard:], lo, hi, fixed=walls)
        rest_mine = float(np.max(h[hard:] - G[hard:] @ u))
        assert rest_mine <= rest_least + 1e-6, f"case {case}: neighbours violated by {rest_mine}, least {rest_least}"
        walls_met += wall_least == 0.0
        walls_relaxed += wall_least > 0.0
    assert walls_met > 50 and walls_relaxed > 20, (walls_met, walls_relaxed)


def test_a_wall_is_not_traded_for_a_neighbour():
    # u[1] is the acceleration. A wall ahead: -u1 >= 0.4 (brake at least this hard); a
    # neighbour behind: u1 >= -0.2 (do not brake harder than this). RVO2's plain least
    # violation splits the difference (u1 = -0.3, 0.1 into the wall); kept whole, the wall
    # is met (u1 = -0.4) and the neighbour's row takes the 0.2.
    G, h = np.array([[0.0, -1.0], [0.0, 1.0]]), np.array([0.4, -0.2])
    plain = filter_action(np.array([0.0, 0.5]), G, h, BOX_LO, BOX_HI)
    np.testing.assert_allclose(plain.action, [0.0, -0.3], atol=1e-9)
    kept = filter_action(np.array([0.0, 0.5]), G, h, BOX_LO, BOX_HI, hard=1)
    assert kept.status is Status.RELAXED
    np.testing.assert_allclose(kept.action, [0.0, -0.4], atol=1e-9)
    assert kept.violation == pytest.approx(0.2)
    # A wall the box cannot meet (brake harder than the box's -1) is violated least, 0.2, and
    # the neighbour's row, which that leaves no room either, then as little as it can be.
    G, h = np.array([[0.0, -1.0], [0.0, 1.0]]), np.array([1.2, -0.2])
    kept = filter_action(np.array([0.0, 0.5]), G, h, BOX_LO, BOX_HI, hard=1)
    np.testing.assert_allclose(kept.action, [0.0, -1.0], atol=1e-9)
    assert kept.violation == pytest.approx(0.8)

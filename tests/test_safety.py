"""The safety QP: hand cases, a brute-force reference, a general QP solver (piqp) on random
problems, infeasible and broken inputs."""

from __future__ import annotations

import itertools

import numpy as np
import piqp
import pytest

from rlorca.safety import SOFT_TIE_WEIGHT, Status, filter_action, max_violation

BOX_LO, BOX_HI = np.array([-1.0, -1.0]), np.array([1.0, 1.0])


def piqp_solve(P, c, G, h, lo, hi):
    """One piqp solve of min 1/2 x'Px + c'x, G x >= h, lo <= x <= hi: x, or None."""
    solver = piqp.DenseSolver()
    solver.settings.eps_abs = solver.settings.eps_rel = 1e-11
    solver.setup(np.asfortranarray(P), c, None, None, np.asfortranarray(G), h, None, lo, hi)
    return solver.result.x.copy() if solver.solve() == piqp.PIQP_SOLVED else None


def piqp_filter(target, G, h, lo, hi, w=1.0):
    """The QP of rlorca.safety solved by piqp, in the plain variables (sqrt(w) u_steer,
    u_accel): the hard QP when it is feasible (status SOLVED), else the soft QP (RELAXED)."""
    k = np.array([np.sqrt(w), 1.0])
    aim, G, lo, hi = np.asarray(target) * k, np.asarray(G).reshape(-1, 2) / k, np.asarray(lo) * k, np.asarray(hi) * k
    x = piqp_solve(2.0 * np.eye(2), -2.0 * aim, G, np.asarray(h, dtype=float), lo, hi)
    if x is not None and max_violation(G, h, x) <= 1e-9:
        return x / k, Status.SOLVED
    eps2 = 2.0 * SOFT_TIE_WEIGHT
    x = piqp_solve(np.diag([eps2, eps2, 0.0]), np.array([-eps2 * aim[0], -eps2 * aim[1], 1.0]),
                   np.column_stack([G, np.ones(len(G))]), np.asarray(h, dtype=float), np.append(lo, 0.0),
                   np.append(hi, 10.0))
    return x[:2] / k, Status.RELAXED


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
def test_the_batch_filter_equals_a_general_qp_solver(weighted):
    # filter_batch enumerates the QP, hard or soft, exactly; piqp solves the same problems as
    # any QP. Random problems: free, one active row, vertices, infeasible; with steering
    # weights of 1, 8 and 0.5 mixed in the batch, or none.
    from rlorca.safety import filter_batch

    rng = np.random.default_rng(0)
    b, k = 400, 8
    targets = rng.uniform(-1.5, 1.5, (b, 2))
    G = rng.normal(size=(b, k, 2)) * rng.uniform(0.01, 1.0, (b, k, 1))
    h = rng.normal(size=(b, k)) * 0.3 - 0.4
    mask = rng.uniform(size=(b, k)) < 0.7
    lo = np.column_stack([-np.ones(b), rng.uniform(-1, 0, b)])
    hi = np.column_stack([np.ones(b), rng.uniform(0, 1, b)])
    weights = rng.choice([1.0, 8.0, 0.5], b) if weighted else np.ones(b)
    actions, status, violation = filter_batch(targets, G, h, mask, lo, hi, weights if weighted else None)
    seen = set()
    for i in range(b):
        one = filter_action(targets[i], G[i][mask[i]], h[i][mask[i]], lo[i], hi[i], steer_weight=weights[i])
        assert np.array_equal(one.action, actions[i]) and int(one.status) == int(status[i]), i  # one agent: the same
        seen.add((Status(int(status[i])), weights[i]))
        if status[i] == Status.FREE:
            continue
        expected, expected_status = piqp_filter(targets[i], G[i][mask[i]], h[i][mask[i]], lo[i], hi[i], weights[i])
        assert int(expected_status) == int(status[i]), i
        np.testing.assert_allclose(actions[i], expected, atol=1e-5, err_msg=str(i))  # piqp: interior point
        assert violation[i] == pytest.approx(max_violation(G[i][mask[i]], h[i][mask[i]], actions[i]), abs=1e-12)
    assert np.all(actions >= lo) and np.all(actions <= hi)
    for w in (1.0, 8.0) if weighted else (1.0,):
        assert {(Status.FREE, w), (Status.SOLVED, w), (Status.RELAXED, w)} <= seen, w


def test_the_soft_qp_is_never_worse_than_a_general_solver_s():
    # The soft QP's objective, max(0, max_j h_j - g_j u) + eps |u - aim|^2, at the
    # enumeration's answer against piqp's (to 1e-11), on infeasible problems of 1 to 14 rows.
    rng = np.random.default_rng(3)
    relaxed = 0
    for case in range(300):
        k = int(rng.integers(1, 15))
        G, h = rng.normal(size=(k, 2)), rng.normal(size=k) * 0.8 + 0.5
        lo, hi = np.array([-1.0, rng.uniform(-1, 0)]), np.array([1.0, rng.uniform(0, 1)])
        aim = rng.uniform(-1.5, 1.5, 2)
        result = filter_action(aim, G, h, lo, hi)
        if result.status is not Status.RELAXED:
            continue
        relaxed += 1
        expected, _ = piqp_filter(aim, G, h, lo, hi)

        def objective(u):
            return max(0.0, float(np.max(h - G @ u))) + SOFT_TIE_WEIGHT * float(np.sum((u - aim) ** 2))

        assert objective(result.action) <= objective(expected) + 1e-12, case
        np.testing.assert_allclose(result.action, expected, atol=1e-5, err_msg=str(case))
    assert relaxed > 100


def test_one_active_row_gives_the_projection_as_a_general_solver_does():
    G, h = np.array([[1.0, 0.5]]), np.array([0.9])
    target = np.array([0.1, 0.2])
    result = filter_action(target, G, h, BOX_LO, BOX_HI)
    # projection onto 1.0 u0 + 0.5 u1 = 0.9: t + (0.9 - 0.2) / 1.25 * (1, 0.5)
    np.testing.assert_allclose(result.action, [0.1 + 0.56, 0.2 + 0.28], atol=1e-15)
    assert result.status is Status.SOLVED
    np.testing.assert_allclose(result.action, piqp_filter(target, G, h, BOX_LO, BOX_HI)[0], atol=1e-6)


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


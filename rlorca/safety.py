"""The safety filter: paper eq. (mca), a QP over the action, solved exactly by enumeration.

The decision uses :func:`filter_batch` (the reference of rlorca/_kernel.c); :func:`filter_action`
solves one agent's QP with piqp, a general solver the tests hold the enumeration to.

In normalised action units ``u`` (``u * action_scale`` is the physical action)::

    minimise    w (u_steer - c_steer)^2 + (u_accel - c_accel)^2      (c = u_comb)
    subject to  G u >= h        # ORCA half-planes mapped into action space (paper eq. (cons))
                lo <= u <= hi   # the action box

``w`` (``steer_weight``) is 1 in the paper, whose distance is plain: then the QP gives up
steering as readily as speed. With ``w > 1`` it would rather brake than turn away from
where it meant to go (:attr:`rlorca.decision.DecisionParams.steer_weight` says when the
decision asks for that). Every function here solves the weighted problem as the plain one
in the variables ``(sqrt(w) u_steer, u_accel)``, so one code path serves both.

Each row of ``G u >= h`` is one half-plane ``n . (A_v u + b_v) >= n . point`` with the unit
normal ``n``, so a row's violation ``h - G u`` is in velocity units [m/s].

When ``u_comb`` already satisfies everything, no solver runs (:attr:`Status.FREE`); nor when
a single half-plane is active, where the solution is the projection onto its boundary in
closed form (a test holds it to piqp's answer). When the
half-planes leave no room inside the box, the filter keeps the first ``hard`` rows (the static
obstacles') whole and minimises the largest violation ``t`` of the others instead (the choice
RVO2's ``linearProgram3`` makes in velocity space), among the actions that violate **no row
more than braking does**, and nearest ``u_comb`` among the minimisers (written here for
``hard = 0``; :func:`kept_whole` says how the obstacles' rows are kept, and what happens when
the box leaves them no room either)::

    minimise    t
    subject to  G u + t >= h,  lo <= u <= hi,
                G u >= min(h, G b)                       (b: the brake action, in the box)

and reports :attr:`Status.RELAXED` (the decision passes ``b`` only with
:attr:`rlorca.decision.DecisionParams.no_worse_than_braking`, off by default: without ``b``
it is RVO2's plain least violation). The last rows are what makes the fallback safe to state:
*when the constraints are infeasible, the action chosen is, for every neighbour and every
obstacle edge, no worse than braking* (its violation of that row is at most braking's), and
its largest violation is the least of all such actions. Braking meets them all, so the
problem always has a solution; without them the least largest violation can be bought by
driving into a neighbour whose row braking met (a packed crowd backing off into the agent
behind). :func:`least_violation` solves it exactly, by enumeration, so that two
implementations handing it the same problem to rounding get the same answer to rounding.
When the set has no corner (an empty box) the filter brakes (``u_comb`` clipped to the box
instead if that is no worse than braking for any row and violates less)
(:attr:`Status.FALLBACK`). Without a brake action (``brake=None``) it is RVO2's plain least
violation. It never raises and never returns NaN.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np

FEASIBILITY_TOL = 1e-9  # [m/s] a row counts as satisfied when G u >= h - this


class Status(enum.IntEnum):
    """What the safety filter did for one decision."""

    FREE = 0  #: the combined action already satisfied every constraint; no solve
    SOLVED = 1  #: the QP moved it to the nearest safe action
    RELAXED = 2  #: the constraints were infeasible; the largest violation was minimised (no row worse than braking, if asked)
    FALLBACK = 3  #: the infeasible problem had no corner (an empty box): braking, or u_comb if no worse
    ARRIVED = 4  #: the agent is at its goal and brakes; no filter ran (``rl-orca``: its brake goes through the stopping guard)
    UNFILTERED = 5  #: the method has no safety layer (``rl``)
    BRAKED = 6  #: not the agent's decision: the runtime braked for it (no action in time, or a view too old)


class SafetyResult(NamedTuple):
    action: np.ndarray  #: (2,) normalised action
    status: Status
    violation: float  #: [m/s] largest violation max(h - G u, 0) of the chosen action


def _as_rows(G, h) -> tuple[list, list]:
    """``G (K, 2)`` and ``h (K,)`` as lists of float pairs and floats (lists pass through)."""
    if not isinstance(G, list):
        G = np.asarray(G, dtype=float).reshape(-1, 2).tolist()
    if not isinstance(h, list):
        h = np.asarray(h, dtype=float).reshape(-1).tolist()
    return G, h


def max_violation(G, h, u) -> float:
    """[m/s] largest amount by which ``u (2,)`` misses a row of ``G (K, 2) u >= h (K,)``
    (0 when it meets all)."""
    u0, u1 = float(u[0]), float(u[1])
    worst = 0.0
    for (g0, g1), hh in zip(*_as_rows(G, h)):
        worst = max(worst, hh - g0 * u0 - g1 * u1)
    return worst


_HARD_P = np.asfortranarray(2.0 * np.eye(2))


def _solve(P, c, G, h_l, x_l, x_u):
    """One piqp solve (``h_u`` = +inf); returns x as a list, or None. ``setup`` must succeed
    before ``solve`` (piqp crashes the process otherwise), so a failing setup returns None."""
    import piqp  # only filter_action, the general solver the tests check the enumeration by, needs it

    solver = piqp.DenseSolver()
    try:
        solver.setup(P, c, None, None, G, h_l, None, x_l, x_u)
    except Exception:  # noqa: BLE001 - any setup failure means: do not call solve()
        return None
    if solver.solve() != piqp.PIQP_SOLVED:
        return None
    x = solver.result.x.tolist()
    return x if all(math.isfinite(v) for v in x) else None


def _clamp(v: float, low: float, high: float) -> float:
    return min(max(v, low), high)


def brake_floors(rows, rhs, brake) -> list:
    """Per row of ``rows u >= rhs``, ``min(rhs, row . brake)``: an action ``u`` with ``row . u``
    at least this violates the row no more than ``brake (2,)`` does."""
    b0, b1 = brake
    return [min(hh, g0 * b0 + g1 * b1) for (g0, g1), hh in zip(rows, rhs)]


def toward_brake(u, brake, rows, floors) -> tuple[float, float]:
    """``u`` if it meets every ``row . x >= floor`` to ``FEASIBILITY_TOL`` (``floors`` from
    :func:`brake_floors`), else the point of the segment from ``brake`` (which meets them all)
    towards ``u`` nearest ``u`` that does: the rows are linear, so those points form an
    interval of the segment, starting at ``brake``."""
    b0, b1 = brake
    d0, d1 = u[0] - b0, u[1] - b1
    s = 1.0
    for (g0, g1), floor in zip(rows, floors):
        if g0 * u[0] + g1 * u[1] >= floor - FEASIBILITY_TOL:
            continue
        worse = g0 * d0 + g1 * d1  # < 0: row . x falls from brake towards u
        room = max(g0 * b0 + g1 * b1 - floor, 0.0)
        s = min(s, room / -worse)
    if s >= 1.0:
        return float(u[0]), float(u[1])
    return b0 + s * d0, b1 + s * d1


def filter_action(target, G, h, lo, hi, steer_weight: float = 1.0, brake=None, hard: int = 0) -> SafetyResult:
    """The action nearest ``target (2,)`` satisfying ``G (K, 2) u >= h (K,)`` and the box
    ``lo <= u <= hi``, nearest in the distance that counts steering ``steer_weight`` times
    (module docstring); see there too for what happens when no action satisfies them, for
    ``hard``, the number of leading rows (the static obstacles') the fallback keeps whole,
    and for ``brake (2,)``, the normalised action that stops the robot (clipped to the box
    here; None: none, the plain least violation).

    Written in plain floats around the solver calls: with two unknowns and tens of rows,
    numpy's per-call cost would exceed the solve itself.
    """
    if steer_weight != 1.0:
        if not steer_weight > 0.0 or not math.isfinite(steer_weight):
            raise ValueError(f"steer_weight must be positive and finite, got {steer_weight!r}")
        k = math.sqrt(steer_weight)  # w = k u_steer: the plain problem in (w, u_accel)
        rows, rhs = _as_rows(G, h)
        inner = filter_action((float(target[0]) * k, float(target[1])), [(g0 / k, g1) for g0, g1 in rows], rhs,
                              (float(lo[0]) * k, float(lo[1])), (float(hi[0]) * k, float(hi[1])),
                              brake=None if brake is None else (float(brake[0]) * k, float(brake[1])), hard=hard)
        # Back to u; the clamp (a NaN bound is none) only undoes rounding at the box's edge.
        action = np.array([_clamp(float(inner.action[0]) / k, float(lo[0]), float(hi[0])), float(inner.action[1])])
        return SafetyResult(action, inner.status, inner.violation)
    (lo0, lo1, hi0, hi1), (s0, s1), (aim0, aim1), rows, rhs, hard = _plain_problem(target, G, h, lo, hi, hard)
    miss = max((hh - g0 * s0 - g1 * s1 for (g0, g1), hh in zip(rows, rhs)), default=0.0)
    start = np.array([s0, s1])
    if miss <= FEASIBILITY_TOL:
        return SafetyResult(start, Status.FREE, 0.0)

    # One active constraint: the projection of the aim onto a violated half-plane's boundary,
    # if it lies in the box and meets every other row, is the QP's solution (the feasible set
    # lies inside that half-plane), exactly; no solver needed.
    for (g0, g1), hh in zip(rows, rhs):
        gap = hh - g0 * aim0 - g1 * aim1
        norm = g0 * g0 + g1 * g1
        if gap <= 0.0 or norm < 1e-12:
            continue
        c0, c1 = aim0 + gap / norm * g0, aim1 + gap / norm * g1
        if lo0 <= c0 <= hi0 and lo1 <= c1 <= hi1 and max_violation(rows, rhs, (c0, c1)) <= FEASIBILITY_TOL:
            return SafetyResult(np.array([c0, c1]), Status.SOLVED, 0.0)

    G_arr = np.array(rows, order="F")
    h_arr = np.array(rhs)
    box_lo = np.array([lo0, lo1])
    box_hi = np.array([hi0, hi1])

    # Hard QP: min |u - aim|^2  <=>  1/2 u^T (2I) u + (-2 aim)^T u.
    x = _solve(_HARD_P, np.array([-2.0 * aim0, -2.0 * aim1]), G_arr, h_arr, box_lo, box_hi)
    if x is not None:
        u = np.array([_clamp(x[0], lo0, hi0), _clamp(x[1], lo1, hi1)])
        violation = max_violation(rows, rhs, u)
        if violation <= 1e-6:
            return SafetyResult(u, Status.SOLVED, violation)

    return _relaxed((lo0, lo1, hi0, hi1), (s0, s1), (aim0, aim1), rows, rhs, brake, hard)


def _plain_problem(target, G, h, lo, hi, hard: int = 0):
    """The problem of :func:`filter_action` in plain floats: the box ``(lo0, lo1, hi0, hi1)``
    (a NaN bound is none), the start (the target clipped to it, a non-finite component
    counting as 0), the aim (the target, its non-finite components the start's), the finite
    rows with their right-hand sides, and how many of those come from the first ``hard``."""
    lo0, lo1 = (v if v == v else -math.inf for v in (float(lo[0]), float(lo[1])))
    hi0, hi1 = (v if v == v else math.inf for v in (float(hi[0]), float(hi[1])))
    t0, t1 = (float(v) for v in target)
    s0 = _clamp(t0 if math.isfinite(t0) else 0.0, lo0, hi0)
    s1 = _clamp(t1 if math.isfinite(t1) else 0.0, lo1, hi1)
    # The QP measures the distance from the target itself, not from its clipped copy: outside
    # the box the two give different nearest points (paper eq. (mca) uses a_comb as it is).
    aim0 = t0 if math.isfinite(t0) else s0
    aim1 = t1 if math.isfinite(t1) else s1
    rows, rhs, kept_hard = [], [], 0
    for r, ((g0, g1), hh) in enumerate(zip(*_as_rows(G, h))):
        if math.isfinite(g0) and math.isfinite(g1) and math.isfinite(hh):
            rows.append((g0, g1))
            rhs.append(hh)
            kept_hard += r < hard
    return (lo0, lo1, hi0, hi1), (s0, s1), (aim0, aim1), rows, rhs, kept_hard


def relaxed_action(target, G, h, lo, hi, brake=None, hard: int = 0) -> SafetyResult:
    """:func:`filter_action`'s answer, plain distance, for a problem already known to leave
    no room (no action meets every row in the box): the least largest violation of the rows
    after the first ``hard``, keeping those whole (or violated as little as the box allows),
    no worse than ``brake`` for any row (module docstring), without trying the hard QP first."""
    box, start, aim, rows, rhs, hard = _plain_problem(target, G, h, lo, hi, hard)
    return _relaxed(box, start, aim, rows, rhs, brake, hard)


def _relaxed(box, start, aim, rows, rhs, brake, hard: int = 0) -> SafetyResult:
    """The infeasible case of :func:`filter_action`, on :func:`_plain_problem`'s parts."""
    (lo0, lo1, hi0, hi1), (s0, s1), (aim0, aim1) = box, start, aim
    start = np.array([s0, s1])
    # No action meets every row: the least largest violation, among the actions no worse than
    # the brake action b for every row (G u >= min(h, G b)) when there is one.
    box = [(g, v) for g, v in (((1.0, 0.0), lo0), ((-1.0, 0.0), -hi0), ((0.0, 1.0), lo1), ((0.0, -1.0), -hi1))
           if math.isfinite(v)]
    keep = list(box)
    if brake is not None:
        b0, b1 = (float(v) for v in brake)
        b = (_clamp(b0 if math.isfinite(b0) else 0.0, lo0, hi0), _clamp(b1 if math.isfinite(b1) else -1.0, lo1, hi1))
        floors = brake_floors(rows, rhs, b)
        keep += list(zip(rows, floors))
    else:
        b = (_clamp(0.0, lo0, hi0), _clamp(-1.0, lo1, hi1))
    u = kept_whole(rows, rhs, keep, (aim0, aim1), hard)
    if u is not None:
        u = (_clamp(u[0], lo0, hi0), _clamp(u[1], lo1, hi1))
        if brake is not None:
            u = toward_brake(u, b, rows, floors)  # only rounding can have left it worse than b
        u = np.array(u)
        return SafetyResult(u, Status.RELAXED, max_violation(rows, rhs, u))
    # No vertex (an empty box, or no bounded corner): u_comb clipped where it is no worse than
    # braking for every row and violates less, braking otherwise.
    candidates = [np.array(b), start]
    if brake is not None and not all(g0 * s0 + g1 * s1 >= f for (g0, g1), f in zip(rows, floors)):
        candidates.pop()
    u = min(candidates, key=lambda cand: max_violation(rows, rhs, cand))
    return SafetyResult(u, Status.FALLBACK, max_violation(rows, rhs, u))


def kept_whole(rows, rhs, keep, aim, hard: int):
    """:func:`least_violation` with the first ``hard`` rows kept whole: the least largest
    violation ``t_o`` of those alone over ``keep`` first (0 when some point of ``keep`` meets
    them all), then the least largest violation of the others over ``keep`` and ``rows_o u >=
    rhs_o - t_o``, nearest ``aim``; None when ``keep`` has no corner. RVO2's linearProgram3
    keeps its obstacle lines so; here the box can leave the obstacles' rows no room too, and
    then they are what is relaxed, least, first."""
    if hard <= 0 or hard >= len(rows):
        return least_violation(rows, rhs, keep, aim)
    first = least_violation(rows[:hard], rhs[:hard], keep, aim)
    if first is None:
        return None
    t = max_violation(rows[:hard], rhs[:hard], first)
    whole = list(keep) + [(g, hh - t) for g, hh in zip(rows[:hard], rhs[:hard])]
    u = least_violation(rows[hard:], rhs[hard:], whole, aim)
    return first if u is None else u


def _crossings(a, b):
    """The points where line ``a[i] . u = b[i]`` meets ``a[j] . u = b[j]``, for every pair
    ``i < j`` of ``a (L, 2)``, ``b (L,)`` that are not parallel: ``(P, 2)``."""
    i, j = np.triu_indices(len(a), 1)
    det = a[i, 0] * a[j, 1] - a[i, 1] * a[j, 0]
    ok = np.abs(det) > 1e-12
    i, j, det = i[ok], j[ok], det[ok]
    x = (b[i] * a[j, 1] - a[i, 1] * b[j]) / det
    y = (a[i, 0] * b[j] - b[i] * a[j, 0]) / det
    return np.stack([x, y], axis=-1)


def least_violation(rows, rhs, keep, aim):
    """The action ``u`` that minimises the largest violation ``max_j (rhs_j - rows_j . u)`` of
    ``rows u >= rhs`` over the convex set ``keep`` (pairs ``(row, floor)``: ``row . u >= floor``,
    the box among them), nearest ``aim`` among those that do; None when ``keep`` has no
    corner. Exact, by enumeration (two unknowns): the minimum of a piecewise-linear convex
    function over a polygon lies where two of ``keep``'s lines cross, where one of them meets a
    line on which two violations are equal, or where three violations are equal; the nearest
    point of the set of minimisers is then ``aim``, its foot on one of their boundaries, or a
    crossing of two.
    """
    g, h = np.array(rows, dtype=float).reshape(-1, 2), np.array(rhs, dtype=float).reshape(-1)
    kg = np.array([r for r, _ in keep], dtype=float).reshape(-1, 2)
    kf = np.array([f for _, f in keep], dtype=float).reshape(-1)
    i, j = np.triu_indices(len(g), 1)
    eq_g, eq_h = g[i] - g[j], h[i] - h[j]  # violation i = violation j
    lines_g, lines_h = np.concatenate([kg, eq_g]), np.concatenate([kf, eq_h])
    cand = _crossings(lines_g, lines_h)  # (keep, keep), (keep, equal), (equal, equal) crossings
    if not len(cand):
        return None
    inside = np.all(cand @ kg.T >= kf - FEASIBILITY_TOL, axis=1)
    if not np.any(inside):
        return None
    cand = cand[inside]
    worst = np.max(h[None, :] - cand @ g.T, axis=1)
    best = float(worst.min())
    # The minimisers: keep, and every row violated by at most the least largest violation.
    sg, sh = np.concatenate([kg, g]), np.concatenate([kf, h - best])
    norm = np.einsum("lj,lj->l", sg, sg)
    real = norm > 1e-12
    aim = np.array(aim, dtype=float)
    feet = aim + ((sh[real] - sg[real] @ aim) / norm[real])[:, None] * sg[real]
    near = np.concatenate([aim[None], feet, _crossings(sg, sh), cand[worst <= best]])
    ok = np.all(near @ sg.T >= sh - FEASIBILITY_TOL, axis=1)
    near = near[ok]  # never empty: the minimisers found above are in it
    off = near - aim
    return tuple(near[int(np.argmin(off[:, 0] ** 2 + off[:, 1] ** 2))].tolist())


def filter_batch(targets, G, h, mask, lo, hi, steer_weight=None, brake=None,
                 hard=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`filter_action` for B agents at once: ``targets (B, 2)``, rows ``G (B, K, 2)``,
    ``h (B, K)`` of which ``mask (B, K)`` are real, box ``lo, hi (B, 2)``, ``steer_weight
    (B,)`` (None: 1 for all), brake actions ``brake (B, 2)`` (None: none), ``hard (B,)`` how
    many leading rows of each the fallback keeps whole (None: none). Returns
    ``(actions (B, 2), status (B,), violation (B,))``.

    The QP has two unknowns, so its solution is the aim itself, its projection onto one
    constraint's boundary, or a vertex where two boundaries (rows or box edges) cross: all
    are enumerated at once, in numpy, and the nearest feasible one is the exact answer. An
    agent with no feasible candidate has infeasible constraints: :func:`relaxed_action` (the
    least violation, obstacle rows kept whole, no worse than braking) decides for it, one by one. A test holds this to
    ``filter_action`` everywhere; rlorca/_kernel.c (``qp_solve``) computes the same.
    """
    if steer_weight is not None:
        weight = np.asarray(steer_weight, dtype=float).reshape(-1)
        if not np.all((weight > 0.0) & np.isfinite(weight)):
            raise ValueError("steer_weight must be positive and finite")
        if np.any(weight != 1.0):  # the plain problem in (sqrt(w) u_steer, u_accel)
            k = np.stack([np.sqrt(weight), np.ones_like(weight)], axis=1)  # (B, 2)
            lo_k, hi_k = np.asarray(lo, dtype=float) * k, np.asarray(hi, dtype=float) * k
            actions, status, violation = filter_batch(np.asarray(targets, dtype=float) * k,
                                                      np.asarray(G, dtype=float) / k[:, None, :], h, mask, lo_k, hi_k,
                                                      brake=None if brake is None else np.asarray(brake, float) * k,
                                                      hard=hard)
            lo_u = np.where(np.isnan(lo), -np.inf, lo)  # the clip only undoes rounding at the box's edge
            hi_u = np.where(np.isnan(hi), np.inf, hi)
            return np.clip(actions / k, lo_u, hi_u), status, violation
    targets = np.asarray(targets, dtype=float)
    lo = np.where(np.isnan(lo), -np.inf, np.asarray(lo, dtype=float))
    hi = np.where(np.isnan(hi), np.inf, np.asarray(hi, dtype=float))
    b = len(targets)
    ok_rows = np.asarray(mask, dtype=bool) & np.isfinite(G).all(axis=-1) & np.isfinite(h)
    g = np.where(ok_rows[..., None], G, 0.0)
    hh = np.where(ok_rows, h, -1.0)  # a row 0 u >= -1: always met
    finite_aim = np.isfinite(targets)
    start = np.clip(np.where(finite_aim, targets, 0.0), lo, hi)
    aim = np.where(finite_aim, targets, start)
    # Every boundary as a row (g, h): the K constraints, then the 4 box edges.
    eye = np.broadcast_to(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), (b, 4, 2))
    box_h = np.stack([lo[:, 0], -hi[:, 0], lo[:, 1], -hi[:, 1]], axis=1)
    finite_box = np.isfinite(box_h)
    rows_g = np.concatenate([g, np.where(finite_box[..., None], eye, 0.0)], axis=1)  # (B, L, 2)
    rows_h = np.concatenate([hh, np.where(finite_box, box_h, -1.0)], axis=1)  # (B, L)
    norm = np.einsum("blj,blj->bl", rows_g, rows_g)
    real = norm > 1e-12
    gap = rows_h - np.einsum("blj,bj->bl", rows_g, aim)
    step = np.where(real, gap / np.where(real, norm, 1.0), 0.0)
    proj = aim[:, None, :] + step[..., None] * rows_g  # (B, L, 2)
    ia, ib = np.triu_indices(rows_g.shape[1], 1)
    ga, gb = rows_g[:, ia], rows_g[:, ib]
    det = ga[..., 0] * gb[..., 1] - ga[..., 1] * gb[..., 0]
    crossing = np.abs(det) > 1e-12
    safe_det = np.where(crossing, det, 1.0)
    ha, hb = rows_h[:, ia], rows_h[:, ib]
    vx = (ha * gb[..., 1] - ga[..., 1] * hb) / safe_det
    vy = (ga[..., 0] * hb - ha * gb[..., 0]) / safe_det
    vert = np.stack([vx, vy], axis=-1)  # (B, P, 2)
    cand = np.concatenate([aim[:, None, :], proj, vert], axis=1)  # (B, C, 2)
    valid = np.concatenate([np.ones((b, 1), bool), real, crossing], axis=1)
    slack = (cand[..., 0, None] * rows_g[:, None, :, 0] + cand[..., 1, None] * rows_g[:, None, :, 1]
             - rows_h[:, None, :])  # (B, C, L)
    feasible = valid & (slack.min(axis=2) >= -FEASIBILITY_TOL)
    off = cand - aim[:, None]
    dist = np.where(feasible, off[..., 0] ** 2 + off[..., 1] ** 2, np.inf)
    best = np.argmin(dist, axis=1)
    solved = np.isfinite(dist[np.arange(b), best])
    actions = np.clip(cand[np.arange(b), best], lo, hi)
    free = np.all(np.einsum("blj,bj->bl", g, start) - hh >= -FEASIBILITY_TOL, axis=1)
    actions = np.where(free[:, None], start, actions)
    status = np.where(free, np.int8(Status.FREE), np.int8(Status.SOLVED))
    violation = np.zeros(b)
    for i in np.flatnonzero(~solved & ~free):
        rows = ok_rows[i]
        result = relaxed_action(targets[i], G[i][rows], h[i][rows], lo[i], hi[i],
                                brake=None if brake is None else brake[i],
                                hard=0 if hard is None else int(np.count_nonzero(rows[:int(hard[i])])))
        actions[i], status[i], violation[i] = result.action, result.status, result.violation
    return actions, status, violation

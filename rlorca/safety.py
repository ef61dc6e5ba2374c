"""The safety filter: paper eq. (mca), a QP over the action, solved exactly by enumeration.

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

When ``u_comb`` already satisfies everything, nothing is solved (:attr:`Status.FREE`).
Otherwise, with two unknowns, the QP's solution is the aim itself, its projection onto one
boundary (a row or a box edge) or a crossing of two: :func:`filter_batch` enumerates them
all and keeps the nearest feasible one, the exact answer (:attr:`Status.SOLVED`). When the
half-planes leave no room inside the box, it solves a **soft** version instead: it
minimises the largest violation ``t >= 0`` (the choice RVO2's ``linearProgram3`` makes in
velocity space), breaking ties by closeness to ``u_comb``::

    minimise    t + eps |u - u_comb|^2
    subject to  G u + t >= h,  t >= 0,  lo <= u <= hi

and reports :attr:`Status.RELAXED`; it too is solved exactly by enumeration
(:func:`soft_action`). Should no candidate be finite (broken inputs), the filter returns the
better of ``u_comb`` clipped to the box and full braking (:attr:`Status.FALLBACK`). It never
raises and never returns NaN. rlorca/_kernel.c computes the same, step for step; the tests
hold both to a general QP solver (piqp).
"""

from __future__ import annotations

import enum
import itertools
from typing import NamedTuple

import numpy as np

FEASIBILITY_TOL = 1e-9  # [m/s] a row counts as satisfied when G u >= h - this
SOFT_TIE_WEIGHT = 1e-3  # eps: weight of |u - u_comb|^2 against the largest violation [m/s]
PARALLEL_TOL = 1e-12  # |n|^2 or |det| below which a boundary or a crossing counts as absent


class Status(enum.IntEnum):
    """What the safety filter did for one decision."""

    FREE = 0  #: the combined action already satisfied every constraint; no solve
    SOLVED = 1  #: the QP moved it to the nearest safe action
    RELAXED = 2  #: the constraints were infeasible; the largest violation was minimised
    FALLBACK = 3  #: no candidate was finite (broken inputs); a finite best-effort action was taken
    ARRIVED = 4  #: the agent is at its goal and brakes; no filter ran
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


def filter_action(target, G, h, lo, hi, steer_weight: float = 1.0) -> SafetyResult:
    """The action nearest ``target (2,)`` satisfying ``G (K, 2) u >= h (K,)`` and the box
    ``lo <= u <= hi``, nearest in the distance that counts steering ``steer_weight`` times
    (module docstring); see there too for what happens when no action satisfies them.
    :func:`filter_batch` for one agent."""
    target = np.asarray(target, dtype=float).reshape(1, 2)
    G = np.asarray(G, dtype=float).reshape(1, -1, 2)
    h = np.asarray(h, dtype=float).reshape(1, -1)
    weight = float(steer_weight)
    if not (weight > 0.0 and np.isfinite(weight)):
        raise ValueError(f"steer_weight must be positive and finite, got {steer_weight!r}")
    actions, status, violation = filter_batch(target, G, h, np.ones(h.shape, dtype=bool),
                                              np.asarray(lo, dtype=float).reshape(1, 2),
                                              np.asarray(hi, dtype=float).reshape(1, 2), np.array([weight]))
    return SafetyResult(actions[0], Status(int(status[0])), float(violation[0]))


def soft_action(aim, start, G, h, lo, hi) -> tuple[np.ndarray, Status, float]:
    """The soft QP of one agent whose finite rows ``G (K, 2) u >= h (K,)`` leave no room in
    the box ``lo, hi (2,)`` (bounds may be infinite), plain distance: ``(u (2,), status,
    violation)``, :attr:`Status.RELAXED`, or :attr:`Status.FALLBACK` (the better of
    ``start`` and full braking) when no candidate is finite.

    Its objective ``max(0, max_j h_j - g_j u) + eps |u - aim|^2`` is the largest of the
    pieces ``h_j - g_j u`` (and the zero piece), plus a strictly convex term: the minimiser
    over the box is the stationary point of the pieces and box edges active there. The
    candidates, each piece's own minimiser ``aim + g / (2 eps)``, alone or moved onto one box
    edge; the box corners; for two pieces, the minimiser on the line where they are equal,
    alone or where that line meets a box edge; and for three pieces the point where all
    three are equal. The in-box candidate of least objective is the exact answer.
    rlorca/_kernel.c (``qp_soft``) enumerates them in the same order with the same
    formulas."""
    eps = SOFT_TIE_WEIGHT
    g = np.vstack([np.asarray(G, dtype=float).reshape(-1, 2), np.zeros((1, 2))])  # the pieces, then the zero one
    hp = np.append(np.asarray(h, dtype=float).reshape(-1), 0.0)
    edges = [(axis, value) for axis, value in ((0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1])) if np.isfinite(value)]
    centre = aim + g / (2.0 * eps)  # (P, 2)
    cands = [centre]
    for axis, value in edges:  # a piece's minimiser, on one box edge
        moved = centre.copy()
        moved[:, axis] = value
        cands.append(moved)
    cands.append(np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                           if np.isfinite(x) and np.isfinite(y)]).reshape(-1, 2))  # the corners
    ia, ib = np.triu_indices(len(g), 1)  # two pieces equal: n . u = c
    n, c = g[ia] - g[ib], hp[ia] - hp[ib]
    nn = n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1]
    line = nn > PARALLEL_TOL
    m = centre[ia][line]
    step = (c[line] - (n[line, 0] * m[:, 0] + n[line, 1] * m[:, 1])) / nn[line]
    cands.append(m + step[:, None] * n[line])  # the first piece's minimiser on that line
    for axis, value in edges:  # ... and where that line meets a box edge
        other = 1 - axis
        crossing = np.abs(n[:, other]) > PARALLEL_TOL
        point = np.empty((int(crossing.sum()), 2))
        point[:, axis] = value
        point[:, other] = (c[crossing] - n[crossing, axis] * value) / n[crossing, other]
        cands.append(point)
    if len(g) >= 3:  # three pieces equal
        tri = np.array(list(itertools.combinations(range(len(g)), 3)))
        p, q, r = tri[:, 0], tri[:, 1], tri[:, 2]
        n1, c1, n2, c2 = g[p] - g[q], hp[p] - hp[q], g[p] - g[r], hp[p] - hp[r]
        det = n1[:, 0] * n2[:, 1] - n1[:, 1] * n2[:, 0]
        vertex = np.abs(det) > PARALLEL_TOL
        n1, c1, n2, c2, det = n1[vertex], c1[vertex], n2[vertex], c2[vertex], det[vertex]
        cands.append(np.column_stack([(c1 * n2[:, 1] - n1[:, 1] * c2) / det, (n1[:, 0] * c2 - c1 * n2[:, 0]) / det]))
    cand = np.concatenate(cands)
    x, y = cand[:, 0:1], cand[:, 1:2]
    worst = np.max(hp - x * g[:, 0] - y * g[:, 1], axis=1)  # >= 0: the zero piece
    dx, dy = cand[:, 0] - aim[0], cand[:, 1] - aim[1]
    objective = worst + eps * (dx * dx + dy * dy)
    inside = (cand[:, 0] >= lo[0]) & (cand[:, 0] <= hi[0]) & (cand[:, 1] >= lo[1]) & (cand[:, 1] <= hi[1])
    objective = np.where(inside & np.isfinite(objective), objective, np.inf)
    best = int(np.argmin(objective)) if len(objective) else 0
    if len(objective) and np.isfinite(objective[best]):
        u = cand[best].copy()
        return u, Status.RELAXED, max_violation(G, h, u)
    brake = np.array([min(max(0.0, lo[0]), hi[0]), min(max(-1.0, lo[1]), hi[1])])
    u = min((np.asarray(start, dtype=float), brake), key=lambda cand: max_violation(G, h, cand))
    return u.copy(), Status.FALLBACK, max_violation(G, h, u)


def filter_batch(targets, G, h, mask, lo, hi, steer_weight=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`filter_action` for B agents at once: ``targets (B, 2)``, rows ``G (B, K, 2)``,
    ``h (B, K)`` of which ``mask (B, K)`` are real, box ``lo, hi (B, 2)``, ``steer_weight
    (B,)`` (None: 1 for all). Returns ``(actions (B, 2), status (B,), violation (B,))``.

    The QP has two unknowns, so its solution is the aim itself, its projection onto one
    constraint's boundary, or a vertex where two boundaries (rows or box edges) cross: all
    are enumerated at once, in numpy, and the nearest feasible one is the exact answer. An
    agent with no feasible candidate has infeasible constraints: :func:`soft_action` decides
    for it, one by one. The reference of rlorca/_kernel.c's ``qp_enumerate`` and ``qp_soft``.
    """
    if steer_weight is not None:
        weight = np.asarray(steer_weight, dtype=float).reshape(-1)
        if not np.all((weight > 0.0) & np.isfinite(weight)):
            raise ValueError("steer_weight must be positive and finite")
        if np.any(weight != 1.0):  # the plain problem in (sqrt(w) u_steer, u_accel)
            k = np.stack([np.sqrt(weight), np.ones_like(weight)], axis=1)  # (B, 2)
            lo_k, hi_k = np.asarray(lo, dtype=float) * k, np.asarray(hi, dtype=float) * k
            actions, status, violation = filter_batch(np.asarray(targets, dtype=float) * k,
                                                      np.asarray(G, dtype=float) / k[:, None, :], h, mask, lo_k, hi_k)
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
        actions[i], status[i], violation[i] = soft_action(aim[i], start[i], G[i][rows], h[i][rows], lo[i], hi[i])
    return actions, status, violation

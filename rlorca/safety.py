"""The safety filter: paper eq. (mca), a QP over the action, solved with piqp.

In normalised action units ``u`` (``u * action_scale`` is the physical action)::

    minimise    |u - u_comb|^2
    subject to  G u >= h        # ORCA half-planes mapped into action space (paper eq. (cons))
                lo <= u <= hi   # the action box

Each row of ``G u >= h`` is one half-plane ``n . (A_v u + b_v) >= n . point`` with the unit
normal ``n``, so a row's violation ``h - G u`` is in velocity units [m/s].

When ``u_comb`` already satisfies everything, no solver runs (:attr:`Status.FREE`); nor when
a single half-plane is active, where the solution is the projection onto its boundary in
closed form (a test holds it to piqp's answer). When the
half-planes leave no room inside the box, the filter solves a **soft** version instead: it
minimises the largest violation ``t >= 0`` (the choice RVO2's ``linearProgram3`` makes in
velocity space), breaking ties by closeness to ``u_comb``::

    minimise    t + eps |u - u_comb|^2
    subject to  G u + t >= h,  t >= 0,  lo <= u <= hi

and reports :attr:`Status.RELAXED`. Should piqp itself fail, the filter returns the better of
``u_comb`` clipped to the box and full braking (:attr:`Status.FALLBACK`). It never raises and
never returns NaN.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np
import piqp

FEASIBILITY_TOL = 1e-9  # [m/s] a row counts as satisfied when G u >= h - this
SOFT_TIE_WEIGHT = 1e-3  # eps: weight of |u - u_comb|^2 against the largest violation [m/s]


class Status(enum.IntEnum):
    """What the safety filter did for one decision."""

    FREE = 0  #: the combined action already satisfied every constraint; no solve
    SOLVED = 1  #: the QP moved it to the nearest safe action
    RELAXED = 2  #: the constraints were infeasible; the largest violation was minimised
    FALLBACK = 3  #: the solver failed; a finite best-effort action was taken
    ARRIVED = 4  #: the agent is at its goal and brakes; no filter ran
    UNFILTERED = 5  #: the method has no safety layer (``rl``)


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
_SOFT_P = np.asfortranarray(np.diag([2.0 * SOFT_TIE_WEIGHT, 2.0 * SOFT_TIE_WEIGHT, 0.0]))


def _solve(P, c, G, h_l, x_l, x_u):
    """One piqp solve (``h_u`` = +inf); returns x as a list, or None. ``setup`` must succeed
    before ``solve`` (piqp crashes the process otherwise), so a failing setup returns None."""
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


def filter_action(target, G, h, lo, hi) -> SafetyResult:
    """The action nearest ``target (2,)`` satisfying ``G (K, 2) u >= h (K,)`` and the box
    ``lo <= u <= hi``; see the module docstring for what happens when none does.

    Written in plain floats around the solver calls: with two unknowns and tens of rows,
    numpy's per-call cost would exceed the solve itself.
    """
    # A NaN bound is no bound; a non-finite target component counts as 0 for the start.
    lo0, lo1 = (v if v == v else -math.inf for v in (float(lo[0]), float(lo[1])))
    hi0, hi1 = (v if v == v else math.inf for v in (float(hi[0]), float(hi[1])))
    t0, t1 = (float(v) for v in target)
    s0 = _clamp(t0 if math.isfinite(t0) else 0.0, lo0, hi0)
    s1 = _clamp(t1 if math.isfinite(t1) else 0.0, lo1, hi1)
    # The QP measures the distance from the target itself, not from its clipped copy: outside
    # the box the two give different nearest points (paper eq. (mca) uses a_comb as it is).
    aim0 = t0 if math.isfinite(t0) else s0
    aim1 = t1 if math.isfinite(t1) else s1
    rows, rhs = [], []
    for (g0, g1), hh in zip(*_as_rows(G, h)):
        if math.isfinite(g0) and math.isfinite(g1) and math.isfinite(hh):
            rows.append((g0, g1))
            rhs.append(hh)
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

    # Soft QP over (u, t): min eps |u - aim|^2 + t,  G u + t >= h,  t >= 0.
    eps2 = 2.0 * SOFT_TIE_WEIGHT
    G_soft = np.array([(g0, g1, 1.0) for g0, g1 in rows], order="F")
    x = _solve(
        _SOFT_P, np.array([-eps2 * aim0, -eps2 * aim1, 1.0]), G_soft, h_arr,
        np.array([lo0, lo1, 0.0]), np.array([hi0, hi1, miss + 1.0]),
    )
    if x is not None:
        u = np.array([_clamp(x[0], lo0, hi0), _clamp(x[1], lo1, hi1)])
        return SafetyResult(u, Status.RELAXED, max_violation(rows, rhs, u))

    brake = np.array([_clamp(0.0, lo0, hi0), _clamp(-1.0, lo1, hi1)])
    u = min((start, brake), key=lambda cand: max_violation(rows, rhs, cand))
    return SafetyResult(u, Status.FALLBACK, max_violation(rows, rhs, u))

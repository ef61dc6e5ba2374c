"""The safety filter: paper eq. (mca), a QP over the action, solved with piqp.

In normalised action units ``u`` (``u * action_scale`` is the physical action)::

    minimise    |u - u_comb|^2
    subject to  G u >= h        # ORCA half-planes mapped into action space (paper eq. (cons))
                lo <= u <= hi   # the action box

Each row of ``G u >= h`` is one half-plane ``n . (A_v u + b_v) >= n . point`` with the unit
normal ``n``, so a row's violation ``h - G u`` is in velocity units [m/s].

When ``u_comb`` already satisfies everything, no solver runs (:attr:`Status.FREE`). When the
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


def max_violation(G: np.ndarray, h: np.ndarray, u: np.ndarray) -> float:
    """[m/s] largest amount by which ``u`` misses a row of ``G u >= h`` (0 when it meets all)."""
    if len(h) == 0:
        return 0.0
    return float(max(0.0, np.max(h - G @ u)))


def _solve(P, c, G, h_l, x_l, x_u):
    """One piqp solve; returns x or None. ``setup`` must succeed before ``solve`` (piqp
    crashes the process otherwise), so a failing setup returns None here."""
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    h_u = np.full(len(h_l), np.inf)
    try:
        solver.setup(np.asfortranarray(P), c, None, None, np.asfortranarray(G), h_l, h_u, x_l, x_u)
    except Exception:  # noqa: BLE001 - any setup failure means: do not call solve()
        return None
    status = solver.solve()
    if status != piqp.PIQP_SOLVED:
        return None
    x = np.array(solver.result.x, dtype=float)
    return x if np.all(np.isfinite(x)) else None


def filter_action(
    target: np.ndarray, G: np.ndarray, h: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> SafetyResult:
    """The action nearest ``target (2,)`` satisfying ``G (K, 2) u >= h (K,)`` and the box
    ``lo <= u <= hi``; see the module docstring for what happens when none does."""
    target = np.asarray(target, dtype=float)
    # A NaN bound is no bound (np.clip would turn the action into NaN).
    lo = np.where(np.isnan(lo), -np.inf, np.asarray(lo, dtype=float))
    hi = np.where(np.isnan(hi), np.inf, np.asarray(hi, dtype=float))
    G = np.asarray(G, dtype=float).reshape(-1, 2)
    h = np.asarray(h, dtype=float).reshape(-1)
    start = np.clip(np.nan_to_num(target), lo, hi)
    rows = np.all(np.isfinite(G), axis=1) & np.isfinite(h)
    G, h = G[rows], h[rows]
    if len(h) == 0 or np.all(G @ start >= h - FEASIBILITY_TOL):
        return SafetyResult(start, Status.FREE, 0.0)

    # The distance is measured from the target itself, not from its clipped copy: outside the
    # box the two give different nearest points (paper eq. (mca) uses a_comb as it is).
    aim = np.where(np.isfinite(target), target, start)
    # Hard QP: min |u|^2 - 2 u.target  <=>  1/2 u^T (2I) u + (-2 target)^T u.
    x = _solve(2.0 * np.eye(2), -2.0 * aim, G, h, lo, hi)
    if x is not None and max_violation(G, h, x) <= 1e-6:
        return SafetyResult(np.clip(x, lo, hi), Status.SOLVED, max_violation(G, h, x))

    # Soft QP over (u, t): min eps |u - target|^2 + t,  G u + t >= h,  t >= 0.
    P = np.diag([2.0 * SOFT_TIE_WEIGHT, 2.0 * SOFT_TIE_WEIGHT, 0.0])
    c = np.array([-2.0 * SOFT_TIE_WEIGHT * aim[0], -2.0 * SOFT_TIE_WEIGHT * aim[1], 1.0])
    G_soft = np.hstack([G, np.ones((len(h), 1))])
    t_max = float(np.max(h - G @ start)) + 1.0
    x = _solve(P, c, G_soft, h, np.r_[lo, 0.0], np.r_[hi, max(t_max, 1.0)])
    if x is not None:
        u = np.clip(x[:2], lo, hi)
        return SafetyResult(u, Status.RELAXED, max_violation(G, h, u))

    brake = np.clip(np.array([0.0, -1.0]), lo, hi)
    candidates = [start, brake]
    u = min(candidates, key=lambda cand: max_violation(G, h, cand))
    return SafetyResult(u, Status.FALLBACK, max_violation(G, h, u))

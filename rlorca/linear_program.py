"""The velocity-space linear programs of ORCA (van den Berg et al. 2011, Sec. 5.2).

Finds the velocity closest to a preferred velocity inside a speed circle and a set of ORCA
half-planes (:class:`rlorca.orca.Lines`, permitted side to the left), by the randomised
incremental 2-D LP that RVO2 uses (its ``linearProgram1/2/3``). When the half-planes leave no
room, it returns the velocity that minimises the largest violation, as RVO2 does.

This is the plain-ORCA baseline (method ``orca``); ``rl-orca`` works in action space with a
QP instead (:mod:`rlorca.safety`). Scalar Python over K lines: K is small (tens).
"""

from __future__ import annotations

import math

import numpy as np

from rlorca.orca import Lines

_EPS = 1e-5  # [m/s] parallel-line tolerance, RVO_EPSILON


def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


def _on_line(lines, line_no, radius, opt, direction_opt, result):
    """Optimise along the boundary of line ``line_no`` subject to the lines before it and
    the speed circle (RVO2's linearProgram1). Returns False when that boundary has no
    feasible point."""
    (px, py), (dx, dy) = lines[line_no]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return False  # the speed circle lies wholly outside this half-plane
    root = math.sqrt(disc)
    t_left, t_right = -dot - root, -dot + root
    for i in range(line_no):
        (qx, qy), (ex, ey) = lines[i]
        denom = _det(dx, dy, ex, ey)
        numer = _det(ex, ey, px - qx, py - qy)
        if abs(denom) <= _EPS:
            if numer < 0.0:
                return False  # parallel and on the forbidden side
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False
    if direction_opt:
        t = t_right if opt[0] * dx + opt[1] * dy > 0.0 else t_left
    else:
        t = min(max(dx * (opt[0] - px) + dy * (opt[1] - py), t_left), t_right)
    result[0], result[1] = px + t * dx, py + t * dy
    return True


def _incremental(lines, radius, opt, direction_opt, result):
    """RVO2's linearProgram2: returns the index of the first line that could not be
    satisfied, or ``len(lines)`` on success; ``result`` holds the best velocity so far."""
    if direction_opt:
        result[0], result[1] = opt[0] * radius, opt[1] * radius
    else:
        norm = math.hypot(opt[0], opt[1])
        scale = radius / norm if norm > radius else 1.0
        result[0], result[1] = opt[0] * scale, opt[1] * scale
    for i, ((px, py), (dx, dy)) in enumerate(lines):
        if _det(dx, dy, px - result[0], py - result[1]) > 0.0:
            saved = (result[0], result[1])
            if not _on_line(lines, i, radius, opt, direction_opt, result):
                result[0], result[1] = saved
                return i
    return len(lines)


def _least_violation(lines, begin, radius, result, hard=0):
    """RVO2's linearProgram3: from line ``begin`` on, minimise the largest violation by
    solving a 1-D-lower LP over the bisectors of the violated lines. The first ``hard``
    lines (obstacles') are kept whole, never traded against the others."""
    distance = 0.0
    for i in range(begin, len(lines)):
        (px, py), (dx, dy) = lines[i]
        if _det(dx, dy, px - result[0], py - result[1]) <= distance:
            continue
        projected = list(lines[:hard])
        for j in range(hard, i):
            (qx, qy), (ex, ey) = lines[j]
            determinant = _det(dx, dy, ex, ey)
            if abs(determinant) <= _EPS:
                if dx * ex + dy * ey > 0.0:
                    continue  # same direction: line j is no tighter here
                point = (0.5 * (px + qx), 0.5 * (py + qy))
            else:
                t = _det(ex, ey, px - qx, py - qy) / determinant
                point = (px + t * dx, py + t * dy)
            bx, by = ex - dx, ey - dy
            norm = math.hypot(bx, by)
            projected.append((point, (bx / norm, by / norm)))
        saved = (result[0], result[1])
        if _incremental(projected, radius, (-dy, dx), True, result) < len(projected):
            # Only rounding can get here: the result is already optimal.
            result[0], result[1] = saved
        distance = _det(dx, dy, px - result[0], py - result[1])


def solve_velocity(lines: Lines, preferred: np.ndarray, max_speed: float, hard: int = 0) -> tuple[np.ndarray, bool]:
    """The velocity [m/s] closest to ``preferred (2,)`` with speed at most ``max_speed``
    that satisfies every half-plane of ``lines (K, 2)``. Returns ``(velocity (2,),
    feasible)``; when no velocity satisfies them all, ``feasible`` is False and the velocity
    is the one that minimises the largest violation, keeping the first ``hard`` lines (the
    static obstacles', which RVO2 lists first) satisfied where they leave room."""
    as_list = [
        ((float(p[0]), float(p[1])), (float(d[0]), float(d[1])))
        for p, d in zip(np.asarray(lines.points), np.asarray(lines.directions))
    ]
    result = [0.0, 0.0]
    opt = (float(preferred[0]), float(preferred[1]))
    failed = _incremental(as_list, float(max_speed), opt, False, result)
    feasible = failed == len(as_list)
    if not feasible:
        _least_violation(as_list, failed, float(max_speed), result, hard)
    return np.array(result), feasible

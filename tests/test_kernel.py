"""rlorca/_kernel.c against the float path of rlorca.decision.decide it mirrors."""

from __future__ import annotations

import numpy as np
import pytest

import rlorca.decision as decision
from rlorca import bicycle
from rlorca.decision import DecisionParams, decide

kernel = pytest.importorskip("rlorca._kernel", reason="the compiled kernel is not built (pip install -e .)")


def both(monkeypatch, *args, **kwargs):
    compiled = decide(*args, **kwargs)
    with monkeypatch.context() as m:
        m.setattr(decision, "_kernel", None)
        floats = decide(*args, **kwargs)
    return compiled, floats


def crowd_cases(seed, count):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        m = int(rng.integers(0, 25))
        state = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi), rng.uniform(-0.3, 1.0)])
        velocity = bicycle.heading_velocity(state) + rng.normal(scale=0.05, size=2)
        goal = rng.uniform(-6, 6, 2)
        nbr_pos = rng.uniform(-4, 4, (m, 2))
        nbr_vel = rng.normal(scale=0.5, size=(m, 2)) * (rng.uniform(size=(m, 1)) < 0.7)  # some standing
        yield state, velocity, goal, nbr_pos, nbr_vel, bool(rng.uniform() < 0.2)


@pytest.mark.parametrize("method", ["rl-orca", "rl"])
def test_the_compiled_decision_equals_the_float_path(monkeypatch, make_policy, method):
    policy = make_policy(4)
    statuses = set()
    params = DecisionParams()
    for state, velocity, goal, nbr_pos, nbr_vel, backing in crowd_cases(1, 300):
        one, ref = both(monkeypatch, state, velocity, goal, nbr_pos, nbr_vel, False, backing,
                        policy=policy, method=method, params=params)
        np.testing.assert_array_equal(one.neighbours, ref.neighbours)
        assert one.status == ref.status and one.backing == ref.backing
        np.testing.assert_allclose(one.combined, ref.combined, atol=1e-12)
        np.testing.assert_allclose(one.lines.points, ref.lines.points, atol=1e-12)
        np.testing.assert_allclose(one.lines.directions, ref.lines.directions, atol=1e-12)
        # the kernel solves a feasible QP exactly; the float path asks piqp
        np.testing.assert_allclose(one.action, ref.action, atol=1e-5)
        assert one.violation == pytest.approx(ref.violation, abs=1e-9)
        weight = decision.qp_steer_weight(state[0], state[1], nbr_pos[one.neighbours].tolist(),
                                          nbr_vel[one.neighbours].tolist(), backing, params)
        statuses.add(one.status.name if one.status.name in ("FREE", "UNFILTERED") else f"{one.status.name} w{weight:g}")
    if method == "rl-orca":  # both QP weights, feasible and not
        assert {"FREE", "SOLVED w1", "SOLVED w8", "RELAXED w1", "RELAXED w8"} <= statuses, statuses
    else:
        assert statuses == {"UNFILTERED"}


def test_bad_buffers_raise_instead_of_crashing():
    with pytest.raises(ValueError, match="wrong size"):
        kernel.decide_core(np.zeros(4), np.zeros(2), np.zeros(2), np.zeros(0), np.zeros(0), np.zeros(3),
                           np.array([8, 2], dtype=np.int64), np.zeros(18), np.ones(8), np.zeros(4),
                           np.zeros(1, dtype=np.int64))

"""rlorca.nudge: a pure function of (seed, id, tick), the same in every implementation, and
what it is for: an exactly symmetric ring no longer deadlocks as one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rlorca.decision import DecisionParams
from rlorca.nudge import _mix, nudge, nudger, nudges
from rlorca.policy import load_policy
from rlorca.recovery import RecoveryParams
from rlorca.scenarios import make_scenario
from rlorca.simulator import Simulator


def test_the_mixer_is_splitmix64():
    # SplitMix64 from state 0: its first two outputs (Steele, Lea, Flood 2014; Vigna's splitmix64.c).
    assert _mix(0) == 0xE220A8397B1DCDAF
    assert _mix(0x9E3779B97F4A7C15) == 0x6E789E6AA1B965F4


def test_the_vectorised_numbers_are_the_scalar_ones_to_the_bit():
    rng = np.random.default_rng(0)
    for _ in range(50):
        seed, tick = int(rng.integers(0, 2**62)), int(rng.integers(0, 10**7))
        ids = rng.integers(0, 10**6, size=40)
        assert np.array_equal(nudges(seed, ids, tick), [nudge(seed, int(i), tick) for i in ids])
        assert [nudger(seed, int(i))(tick) for i in ids] == [nudge(seed, int(i), tick) for i in ids]  # an agent's


def test_the_compiled_mixing_is_the_reference_to_the_bit():
    """An agent process's nudger runs the kernel's nudge_at (rlorca/_one_agent.h) where it is
    built: the same numbers as rlorca.nudge._at for agent parts over all 64 bits and ticks
    over all 64-bit integers, negative ones and the extremes too (taken modulo 2^64 alike)."""
    from rlorca import nudge as module

    compiled = module._at_compiled()
    if compiled is None:
        pytest.skip("the compiled kernel is not built (pip install -e .)")
    rng = np.random.default_rng(3)
    parts = [0, 1, 2**64 - 1, *(int(x) for x in rng.integers(0, 2**63, 300, dtype=np.uint64) * 2 + 1)]
    ticks = [0, 1, -1, 2**63 - 1, -(2**63), *(int(x) for x in rng.integers(-(2**63), 2**63 - 1, 300))]
    for part in parts:
        for tick in ticks[:: 1 if part < 3 else 37]:
            assert compiled(part, tick) == module._at(part, tick), (part, tick)
    assert module.nudger(7, 5).func is compiled


def test_numbers_are_in_range_and_differ_by_seed_id_and_tick():
    values = np.array([nudge(3, i, t) for i in range(40) for t in range(250)])
    assert values.min() >= -1.0 and values.max() < 1.0
    assert abs(values.mean()) < 0.03 and values.std() == pytest.approx(3 ** -0.5, abs=0.02)  # uniform
    assert len({nudge(0, 1, 2), nudge(1, 1, 2), nudge(0, 2, 2), nudge(0, 1, 3)}) == 4
    assert nudge(7, 5, 11) == nudge(7, 5, 11)  # no state anywhere


def test_a_symmetric_ring_deadlocks_without_and_is_broken_up_with_it():
    """Six agents on a ring two diameters apart, goals antipodal: exactly symmetric, so without
    the nudge all of them brake together and none gets home; with it the agents no longer
    act as one, and some get through. (How many is a matter of the whole decision, which
    the density sweep reports, not of the nudge.) The knots' detour is off here: it breaks
    this ring up by itself (all six home without the nudge), and the test is of the nudge
    alone."""
    policy = load_policy()
    outcomes = {}
    for amplitude in (0.0, DecisionParams().nudge):
        sim = Simulator(make_scenario("circle", 6, spacing=2.0), policy=policy,
                        params=replace(DecisionParams(), nudge=amplitude), recovery=RecoveryParams(knot_detour=False))
        while not sim.finished:
            sim.step()
        outcomes[amplitude] = sim.summary()
    assert outcomes[0.0]["arrived"] == 0 and outcomes[0.0]["stop_reason"] == "deadlock"
    clear = outcomes[DecisionParams().nudge]
    assert clear["arrived"] > 0 and clear["collisions"] == 0

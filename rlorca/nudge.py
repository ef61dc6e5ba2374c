"""Breaking symmetry: a small steering perturbation that differs from agent to agent.

An exactly symmetric crowd (a ring of agents with antipodal goals) stays exactly symmetric
under any rule that every agent applies alike, deadlocks included: all agents brake
together, each yielding to the others, for ever. RVO2's own examples perturb the preferred
velocities for this reason ("to avoid deadlocks due to perfect symmetry", Blocks.cpp).
Here every agent adds ``DecisionParams.nudge`` times a number in [-1, 1) to its combined
steering before the safety filter, so the safety layer is untouched.

The number is a pure function of the run's seed, the agent's id and the tick (SplitMix64's
mixing of the three), never of a random generator's state or of anything else in the
process: an agent process computes exactly what the in-process simulator computes for it,
so ``swarm launch --clock lockstep`` still ends where ``swarm eval`` ends, and a run is
reproduced by its seed. :func:`nudge` is the definition; an agent process's :func:`nudger`
runs the same mixing compiled where the kernel is built (``rlorca/_one_agent.h``'s
``nudge_at``: a tick's nudge in one call instead of Python's arithmetic on 64-bit
integers), which tests/test_nudge.py holds to it bit for bit.
"""

from __future__ import annotations

import functools
from typing import Callable

import numpy as np

try:  # the compiled mixing (rlorca/_one_agent.h in rlorca/_kernel.c), built on install
    from rlorca import _kernel
except ImportError:
    _kernel = None

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_M1, _M2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB


def _mix(z: int) -> int:
    """SplitMix64's step on a 64-bit integer (Steele, Lea, Flood 2014)."""
    z = (z + _GOLDEN) & _MASK
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


def nudge(seed: int, agent_id: int, tick: int) -> float:
    """The perturbation of agent ``agent_id`` at ``tick`` in a run of ``seed``: a number in
    [-1, 1), uniform over the 2^53 doubles there, the same wherever it is computed."""
    return _at(_agent_part(seed, agent_id), tick)


def nudger(seed: int, agent_id: int) -> Callable[[int], float]:
    """:func:`nudge` of agent ``agent_id`` in a run of ``seed`` as a function of the tick
    alone, the part of the seed and the id mixed once (an agent process, every tick); the
    tick's own mixing compiled where the kernel is built (the same bits)."""
    return functools.partial(_at_compiled() or _at, _agent_part(seed, agent_id))


def _at_compiled():
    """The kernel's twin of :func:`_at` (``nudge_at``), or None where it is not built."""
    return getattr(_kernel, "nudge_at", None)


def _agent_part(seed: int, agent_id: int) -> int:
    return _mix(_mix(int(seed) & _MASK) ^ (int(agent_id) & _MASK))


def _at(agent_part: int, tick: int) -> float:
    z = _mix(agent_part ^ (int(tick) & _MASK))
    return (z >> 11) * (2.0 / (1 << 53)) - 1.0


def _mix_array(z: np.ndarray) -> np.ndarray:
    z = z + np.uint64(_GOLDEN)  # uint64 arithmetic wraps modulo 2^64, as _mix's masks do
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_M1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_M2)
    return z ^ (z >> np.uint64(31))


def nudges(seed: int, ids: np.ndarray, tick: int) -> np.ndarray:
    """:func:`nudge` for the agents ``ids (N,)`` at once: ``(N,)``, equal to the last bit."""
    ids = np.asarray(ids, dtype=np.int64).astype(np.uint64)
    first = np.uint64(_mix(int(seed) & _MASK))
    z = _mix_array(_mix_array(first ^ ids) ^ np.uint64(int(tick) & _MASK))
    return (z >> np.uint64(11)).astype(np.float64) * (2.0 / (1 << 53)) - 1.0

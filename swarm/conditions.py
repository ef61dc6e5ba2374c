"""What each agent is doing at a tick, as one byte of flags per agent.

The one definition that the world's ``states`` message (docs/protocol.md), the log's
``/scene`` channel and the Foxglove viewer (:mod:`swarm.viewer`) share. Several flags may
hold at once (an agent backing off while in contact); :func:`condition_of` names the one a
viewer shows, the most urgent first.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable

import numpy as np


class Flag(enum.IntFlag):
    """One bit each; an agent with none of them set is driving."""

    ARRIVED = 1  #: at its goal (rlorca.metrics.RunMetrics.arrived)
    BACKING = 2  #: backing off to get free (rlorca.recovery)
    BRAKING = 4  #: the world brakes it: its actions stopped arriving (networked runs)
    DEAD = 8  #: its agent process is gone; the vehicle stands as an obstacle
    CONTACT = 16  #: its disc overlaps another's, or an obstacle, now
    STUCK = 32  #: no progress for a while (rlorca.metrics: the deadlock watch)
    WAITING = 64  #: its agent process has not joined yet


CONDITIONS = ("in contact", "dead", "braking", "backing off", "stuck", "arrived", "waiting",
              "driving")
"""The names a viewer shows, most urgent first: :func:`condition_of` picks the first whose
flag is set, "driving" when none is."""
_CONDITION_FLAGS = (Flag.CONTACT, Flag.DEAD, Flag.BRAKING, Flag.BACKING, Flag.STUCK,
                    Flag.ARRIVED, Flag.WAITING)


def condition_of(flags: int) -> str:
    """The one condition of an agent with ``flags`` (see :data:`CONDITIONS`)."""
    for name, flag in zip(CONDITIONS, _CONDITION_FLAGS):
        if flags & flag:
            return name
    return CONDITIONS[-1]


def agent_flags(
    n: int,
    *,
    arrived: np.ndarray | None = None,
    backing: np.ndarray | None = None,
    braking: np.ndarray | None = None,
    dead: np.ndarray | None = None,
    stuck: np.ndarray | None = None,
    waiting: np.ndarray | None = None,
    contacts: Iterable[tuple[int, ...]] = (),
) -> np.ndarray:
    """``(n,)`` uint8 flags from boolean ``(n,)`` masks (None: nobody) and the agents in
    contact now (pairs of agents, or one agent touching an obstacle)."""
    flags = np.zeros(n, dtype=np.uint8)
    for flag, mask in ((Flag.ARRIVED, arrived), (Flag.BACKING, backing), (Flag.BRAKING, braking),
                       (Flag.DEAD, dead), (Flag.STUCK, stuck), (Flag.WAITING, waiting)):
        if mask is not None:
            flags[np.asarray(mask, dtype=bool)] |= np.uint8(flag)
    for pair in contacts:
        flags[list(pair)] |= np.uint8(Flag.CONTACT)
    return flags


def simulator_flags(sim, backing: np.ndarray | None = None, **masks: np.ndarray | None) -> np.ndarray:
    """The flags of every agent of ``sim`` (:class:`rlorca.simulator.Simulator`) after its
    latest tick: arrived, stuck and in contact (with another agent or an obstacle) from its
    metrics, ``backing (N,)`` from the tick's record; ``masks`` (braking, dead, waiting) from
    the networked world."""
    m = sim.metrics
    contacts = list(m.contacts)
    if getattr(m, "obstacles", None) is not None:
        contacts += [(agent,) for agent, _ in m.obstacles.contacts]
    return agent_flags(len(sim.states), arrived=m.arrived, stuck=m.stuck, backing=backing,
                       contacts=contacts, **masks)

"""Backing off: the manoeuvre of a car that the others have boxed in.

A bicycle at rest cannot turn, and ORCA forbids it to drive into the neighbour in front of
it, so an agent that has come to a standstill nose to nose with another (often one that has
parked at its goal) can wait forever while its policy keeps asking to go forward. Drivers
back up and turn. :class:`Recovery` watches every agent and, when one that has not arrived
has moved less than ``stall_distance`` in ``stall_time``, has it *back off* for
``back_off_time``: the decision then aims at full reverse with the steering that turns the
heading towards the goal (reversing turns the other way: steer right to face a goal on the
left), down to ``-reverse_speed``. The safety filter stays in charge: backing off is only
the target the QP starts from, so it never backs into anyone.

The state is per agent (where and when it last moved), so the manoeuvre is the one stateful
part of a decision; the simulator keeps one :class:`Recovery` for all agents, an agent
process one for itself. The clock is the simulated time passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RecoveryParams:
    stall_time: float = 2.0
    """[s] an agent that has moved less than ``stall_distance`` for this long is stalled."""
    stall_distance: float = 0.2
    """[m] the displacement that counts as moving."""
    back_off_time: float = 1.5
    """[s] how long a stalled agent reverses before it drives on."""
    patience_spread: float = 0.5
    """Agents differ in patience: agent i waits ``stall_time (1 + spread f_i)`` with ``f_i``
    in [0, 1) the fractional part of ``i`` times the golden ratio. Without it, agents in
    a symmetric jam (a ring) all back off at once, and close in again at once."""
    enabled: bool = True
    """False: never back off (the paper's algorithm as it stands)."""

    def __post_init__(self) -> None:
        for name in ("stall_time", "stall_distance", "back_off_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RecoveryParams.{name} must be positive, got {getattr(self, name)!r}")


class Recovery:
    """Stall watch and back-off timers for N agents that start at ``positions (N, 2)``.

    ``ids (N,)`` are the agents' ids, which set their patience (default ``0 .. N-1``); an
    agent process watches itself alone, ``Recovery(position[None], ids=[agent_id])``, and
    behaves exactly as row ``agent_id`` of the simulator's watch of everyone."""

    def __init__(self, positions: np.ndarray, params: RecoveryParams = RecoveryParams(), time: float = 0.0,
                 ids: np.ndarray | None = None):
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        self.params = params
        n = len(positions)
        ids = np.arange(n) if ids is None else np.asarray(ids, dtype=np.int64).reshape(n)
        self.anchor = positions.copy()  #: (N, 2) [m] where each agent was when last seen moving
        self.anchor_time = np.full(n, float(time))  #: (N,) [s] when that was
        self.until = np.full(n, -np.inf)  #: (N,) [s] end of the current back-off
        spread = (ids * 0.6180339887498949) % 1.0
        self.patience = params.stall_time * (1.0 + params.patience_spread * spread)  #: (N,) [s]

    def update(self, time: float, positions: np.ndarray, arrived: np.ndarray | None = None) -> np.ndarray:
        """Take the agents' ``positions (N, 2)`` at ``time`` [s]; return which of them back
        off in the decision about to be taken, ``(N,)`` bool."""
        p = self.params
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        arrived = np.zeros(len(positions), dtype=bool) if arrived is None else np.asarray(arrived, dtype=bool)
        backing = time < self.until
        moved = np.linalg.norm(positions - self.anchor, axis=1) >= p.stall_distance
        reset = moved | backing | arrived
        self.anchor = np.where(reset[:, None], positions, self.anchor)
        self.anchor_time = np.where(reset, time, self.anchor_time)
        if p.enabled:
            stalled = ~reset & (time - self.anchor_time >= self.patience - 1e-9)
            self.until = np.where(stalled, time + p.back_off_time, self.until)
            # The stall watch restarts when the back-off ends.
            self.anchor_time = np.where(stalled, time + p.back_off_time, self.anchor_time)
            backing = backing | stalled
        return backing & ~arrived

    def update_one(self, time: float, x: float, y: float, arrived: bool = False) -> bool:
        """:meth:`update` for a watch of one agent (an agent process watching itself), in
        plain floats: numpy's per-call cost would be most of it. The same arithmetic, so
        the same answers to the last bit (a test holds the two together)."""
        if len(self.anchor) != 1:
            raise ValueError("update_one is for a Recovery of one agent")
        p = self.params
        dx, dy = x - float(self.anchor[0, 0]), y - float(self.anchor[0, 1])
        backing = time < float(self.until[0])
        reset = math.sqrt(dx * dx + dy * dy) >= p.stall_distance or backing or bool(arrived)
        if reset:
            self.anchor[0, 0], self.anchor[0, 1] = x, y
            self.anchor_time[0] = time
        if p.enabled and not reset and time - float(self.anchor_time[0]) >= float(self.patience[0]) - 1e-9:
            self.until[0] = time + p.back_off_time
            self.anchor_time[0] = time + p.back_off_time  # the watch restarts when it ends
            backing = True
        return backing and not arrived


def back_off_target(heading: np.ndarray, to_goal: np.ndarray) -> np.ndarray:
    """Normalised target actions ``(..., 2)`` of backing off: full reverse, steering against
    the goal's side (``heading (...)`` [rad], ``to_goal (..., 2)`` [m] in the world frame)."""
    c, s = np.cos(heading), np.sin(heading)
    side = -s * to_goal[..., 0] + c * to_goal[..., 1]  # > 0: the goal is on the left
    steer = np.where(side > 0.0, -1.0, 1.0)
    return np.stack([steer, -np.ones_like(steer)], axis=-1)

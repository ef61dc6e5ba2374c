"""Who takes part in the world's run: which agent processes are alive, which have ever
joined, and the runtime events (joins, deaths, brakes, faults) of the tick to come.

:class:`Roster` is fed the liveliness changes the Zenoh callback left in
:class:`swarm.runtime.inbox.Presence`; it knows nothing of Zenoh and is tested on its own.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np


class Roster:
    """The ``n`` agents' presence; ``hold_ticks`` only words the braking event."""

    def __init__(self, n: int, hold_ticks: int) -> None:
        self.n, self.hold_ticks = n, hold_ticks
        self.alive = np.zeros(n, dtype=bool)
        self.joined = np.zeros(n, dtype=bool)  #: has been alive at least once
        self.deaths = 0  #: tokens seen vanishing (agent_died events), restarted agents' too
        self._events: list[dict[str, Any]] = []  # runtime events of the tick to come

    def update(self, changes: Iterable[tuple[int | None, bool]], started: bool) -> None:
        """Take the liveliness ``changes`` (agent id or None, alive); ``started``: the run
        has begun stepping (joins before it are not events; deaths are, at the first tick)."""
        for agent, alive in changes:
            if agent is None or not 0 <= agent < self.n or bool(self.alive[agent]) == alive:
                continue
            self.alive[agent] = alive
            kind = "agent_joined" if alive else "agent_died"
            if alive and self.joined[agent]:
                detail = "rejoined"
            elif alive:
                detail = "joined"
            else:
                detail = "its process is gone; the vehicle brakes and stays as an obstacle"
            self.joined[agent] |= alive
            self.deaths += not alive
            if started or not alive:
                self.add_event(kind, [agent], detail)

    def add_event(self, kind: str, agents: list[int], detail: str) -> None:
        self._events.append({"kind": kind, "agents": agents, "value": None, "detail": detail})

    def take_events(self, tick: int, time: float, newly_braking: Iterable[int] = ()) -> list[dict[str, Any]]:
        """The runtime events of ``tick`` at simulated ``time`` [s], with a braking event for
        each of ``newly_braking``; the list starts empty again."""
        events = self._events
        for agent in newly_braking:
            events.append({"kind": "agent_braking", "agents": [int(agent)], "value": None,
                           "detail": f"no action for more than {self.hold_ticks} ticks"})
        self._events = []
        for e in events:
            e["tick"], e["time"] = tick, round(time, 6)
        return events

    @property
    def dead(self) -> np.ndarray:
        """(N,) bool: joined once and gone now."""
        return ~self.alive & self.joined

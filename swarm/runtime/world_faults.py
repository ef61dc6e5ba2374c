"""The faults the world injects into its own traffic (``FaultSetup`` of the run's setup):
latency, jitter and drops on both directions (:class:`swarm.net.faults.FaultyLink`), and
the network entries of a fault schedule: a ``link`` entry changes them, a ``cut`` entry
silences agents for a while. Process faults (kill, pause) are ``swarm launch``'s.
No Zenoh here: :class:`WorldFaults` is handed the callables that publish and deliver.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from swarm.net.faults import FaultyLink, LinkFaults
from swarm.runtime.schedule import Schedule


class WorldFaults:
    """The world's fault injection for ``n`` agents, seeded with the run's ``seed``."""

    def __init__(self, setup: Any, n: int, seed: int, clock: Callable[[], float]) -> None:
        self.faults: LinkFaults = setup.link  #: what the links inject now
        # Injected faults act on both directions: the views going out, the actions coming in.
        self.link = FaultyLink(self.faults, [seed, 0], clock=clock)  # views out
        self.link_in = FaultyLink(self.faults, [seed, 2], clock=clock)  # actions in
        self.schedule = Schedule(list(setup.schedule)) if setup.schedule else None
        self.cut_until = np.full(n, -np.inf)  #: [s] simulated: cut off until then
        self.cut_dropped = 0  #: views and actions a cut suppressed

    def is_cut(self, agent: int | None, time: float) -> bool:
        """Whether ``agent`` is cut off at simulated ``time`` [s]; counts the message it loses."""
        if agent is not None and 0 <= agent < len(self.cut_until) and time < self.cut_until[agent]:
            self.cut_dropped += 1
            return True
        return False

    def apply(self, time: float, event: Callable[[str, list[int], str], None]) -> None:
        """Carry out the network faults whose time has come by ``time``; ``event(kind,
        agents, detail)`` logs every entry of the schedule, process faults included."""
        if self.schedule is None:
            return
        for fault in self.schedule.due(time):
            if fault.kind == "link":
                self._set_link(fault)
            elif fault.kind == "cut":
                for i in fault.agents:
                    self.cut_until[i] = time + fault.duration
            event("fault", list(fault.agents), fault.describe())

    def skip_to(self, time: float) -> None:
        """After a resume at ``time``: the faults before it happened already; only the link
        they left behind is restored (silently)."""
        if self.schedule is None:
            return
        for fault in self.schedule.due(time - 1e-6):
            if fault.kind == "link":
                self._set_link(fault)

    def _set_link(self, fault: Any) -> None:
        """Both directions take the values a ``link`` fault sets and keep the others."""
        old = self.link.faults
        self.link.faults = self.link_in.faults = self.faults = LinkFaults(
            old.latency if fault.latency is None else fault.latency,
            old.jitter if fault.jitter is None else fault.jitter,
            old.drop if fault.drop is None else fault.drop)

    @property
    def dropped(self) -> int:
        """Messages the world's injection dropped: views, received actions, what cuts lost."""
        return self.link.dropped + self.link_in.dropped + self.cut_dropped

    def close(self) -> None:
        self.link.close()
        self.link_in.close()

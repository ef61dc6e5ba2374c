"""The agents' decision records, filed by the tick each decision was meant for, for the
world's ``/decisions`` log: with ``--diagnostics summary`` each action carries its
decision's summary (:meth:`DecisionBook.file_summary`), with ``full`` the records come on
``swarm/<run>/agents/<i>/why``.

The Zenoh callback only appends the raw sample (bounded: a flood pushes the oldest out);
the main loop decodes, checks (:func:`swarm.diagnostics.unpack_why`; a bad one counts as an
invalid message) and files them, and takes those of each tick it steps. A record is
diagnostics only: one lost leaves a null in the log, never a change in the run.
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np

from swarm.diagnostics import MAX_OBSTACLE_LINES, AgentWhy, unpack_why
from swarm.net import keys
from swarm.net.messages import InvalidMessage


HELD_BACK = 3  # [ticks] records kept for ticks before the one stepped: a held action's (hold_ticks 2)


class DecisionBook:
    """Records of ``n`` agents deciding over at most ``max_neighbours`` neighbours."""

    def __init__(self, n: int, max_neighbours: int, invalid: Any, capacity: int) -> None:
        self.n, self.max_neighbours, self.invalid = n, max_neighbours, invalid
        self._raw: collections.deque = collections.deque(maxlen=capacity)
        self._filed: list[dict[tuple[int, int], AgentWhy]] = [{} for _ in range(n)]  # (target, view tick)

    def __call__(self, sample: Any) -> None:  # the Zenoh callback: no Zenoh calls, no blocking
        self._raw.append((str(sample.key_expr), sample.payload.to_bytes()))

    def put(self, key: str, payload: bytes) -> None:
        """As the callback, for tests."""
        self._raw.append((key, payload))

    def file_summary(self, key: str, action: Any) -> None:
        """File the summary record an action carries (:class:`swarm.net.messages.Action`
        ``summary``), unless a full record of the same decision came on the why key; one that
        does not fit the run counts as invalid (the action itself stands)."""
        violation, used, binding = action.summary
        if used > self.max_neighbours or binding > used + MAX_OBSTACLE_LINES:
            self.invalid.reject(key, f"the action's summary: used {used} (at most {self.max_neighbours}), "
                                     f"binding {binding} (at most used + {MAX_OBSTACLE_LINES})")
            return
        self._filed[action.id].setdefault((action.tick + action.lead, action.tick),
                                          AgentWhy(action.tick, action.lead, violation, used, binding))

    def _file(self) -> None:
        while self._raw:
            key, payload = self._raw.popleft()
            try:
                agent, why = unpack_why(payload, keys.agent_of(key), self.n, self.max_neighbours)
            except InvalidMessage as exc:
                self.invalid.reject(key, str(exc))
                continue
            self._filed[agent][why.target, why.tick] = why

    def has(self, tick: int, agents: np.ndarray) -> bool:
        """Whether every agent of ``agents (N,)`` (bool) has a record meant for ``tick``."""
        self._file()
        return all(any(k[0] == tick for k in self._filed[i]) for i in np.flatnonzero(agents))

    def take(self, tick: int, applied: np.ndarray | None = None) -> list[AgentWhy | None]:
        """Each agent's record of the decision applied at ``tick``: with full records, the one
        whose action is the one applied, ``applied (N, 2)`` (a held action's, from a tick
        before, too); otherwise, or when none is, the newest view's meant for ``tick``. None
        where there is none. Records meant for ticks long before are forgotten."""
        self._file()
        out = []
        for i, filed in enumerate(self._filed):
            chosen = None
            if applied is not None:
                matching = [(k, w) for k, w in filed.items() if k[0] <= tick and w.detail is not None
                            and w.detail["action"] == [float(applied[i, 0]), float(applied[i, 1])]]
                chosen = max(matching, key=lambda kw: kw[0])[1] if matching else None
            if chosen is None:
                due = [(k, w) for k, w in filed.items() if k[0] == tick]
                chosen = max(due, key=lambda kw: kw[0])[1] if due else None
            out.append(chosen)
            for key in [k for k in filed if k[0] < tick - HELD_BACK]:
                del filed[key]
        return out

"""The agents' decision records (``swarm/<run>/agents/<i>/why``, with ``--diagnostics``),
filed by the tick each decision was meant for, for the world's ``/decisions`` log.

The Zenoh callback only appends the raw sample (bounded: a flood pushes the oldest out);
the main loop decodes, checks (:func:`swarm.diagnostics.unpack_why`; a bad one counts as an
invalid message) and files them, and takes those of each tick it steps. A record is
diagnostics only: one lost leaves a null in the log, never a change in the run.
"""

from __future__ import annotations

import collections
from typing import Any

from swarm.diagnostics import AgentWhy, unpack_why
from swarm.net import keys
from swarm.net.messages import InvalidMessage


class DecisionBook:
    """Records of ``n`` agents deciding over at most ``max_neighbours`` neighbours."""

    def __init__(self, n: int, max_neighbours: int, invalid: Any, capacity: int) -> None:
        self.n, self.max_neighbours, self.invalid = n, max_neighbours, invalid
        self._raw: collections.deque = collections.deque(maxlen=capacity)
        self._filed: list[dict[int, AgentWhy]] = [{} for _ in range(n)]

    def __call__(self, sample: Any) -> None:  # the Zenoh callback: no Zenoh calls, no blocking
        self._raw.append((str(sample.key_expr), sample.payload.to_bytes()))

    def put(self, key: str, payload: bytes) -> None:
        """As the callback, for tests."""
        self._raw.append((key, payload))

    def take(self, tick: int) -> list[AgentWhy | None]:
        """Each agent's record of the decision meant for ``tick`` (the newest view's), None
        where none came; records meant for earlier ticks are forgotten."""
        while self._raw:
            key, payload = self._raw.popleft()
            try:
                agent, why = unpack_why(payload, keys.agent_of(key), self.n, self.max_neighbours)
            except InvalidMessage as exc:
                self.invalid.reject(key, str(exc))
                continue
            known = self._filed[agent].get(why.target)
            if known is None or why.tick >= known.tick:
                self._filed[agent][why.target] = why
        out = []
        for filed in self._filed:
            out.append(filed.pop(tick, None))
            for target in [t for t in filed if t < tick]:
                del filed[target]
        return out

"""The snapshot's per-agent columns, read safely: ``agent_table`` holds one list per field
(``x``, ``y``, ``heading``, ``speed``, ``goal_x``, ``goal_y``, ``progress``, ``status``),
indexed by agent id. A missing column, a short one or a null entry reads as None (a status
as ``waiting``), so the sections never index past what the world sent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from swarm.dashboard.figures import number


class AgentTable:
    """Read access to the snapshot's ``agent_table`` (one list per field, indexed by agent
    id); a short list or a null entry reads as None. Each column is converted once."""

    def __init__(self, table: Mapping[str, Sequence[Any]] | None, agents: int | None) -> None:
        self.table = table or {}
        lengths = [len(column) for column in self.table.values()]
        self.size = int(agents) if agents is not None else max(lengths, default=0)
        self._numbers: dict[str, list[float | None]] = {}
        column = list(self.table.get("status") or ())[:self.size]
        self.statuses = [str(s or "waiting") for s in column] + ["waiting"] * (self.size - len(column))
        # [0..1] each agent's progress, 0 where unknown
        self.progresses = [min(max(p or 0.0, 0.0), 1.0) for p in self.numbers("progress")]

    def numbers(self, key: str) -> list[float | None]:
        """The column ``key`` as finite floats or None, one per agent."""
        if key not in self._numbers:
            column = [number(v) for v in list(self.table.get(key) or ())[:self.size]]
            self._numbers[key] = column + [None] * (self.size - len(column))
        return self._numbers[key]

    def number(self, key: str, agent: int) -> float | None:
        return self.numbers(key)[agent]

    def status(self, agent: int) -> str:
        return self.statuses[agent]

    def progress(self, agent: int) -> float:
        """[0..1], 0 where unknown."""
        return self.progresses[agent]

"""The key expressions of a run. Every key starts with ``swarm/<run-id>/`` (the contract);
docs/protocol.md says who publishes what on each of them.

    swarm/<run>/config                 queryable (world): the run's configuration
    swarm/<run>/agents/<i>/view        world -> agent i: its state, goal and neighbourhood
    swarm/<run>/agents/<i>/action      agent i -> world: its action for a tick
    swarm/<run>/world/states           world -> anyone: every agent's state, every tick
    swarm/<run>/world/metrics          world -> anyone: the live figures, a few times a second
    swarm/<run>/world/events           world -> anyone: contacts, arrivals, deaths, ...
    swarm/<run>/world/summary          world -> anyone: summary.json, once, at the end
    swarm/<run>/alive/world            liveliness token of the world
    swarm/<run>/alive/agents/<i>       liveliness token of agent i's process
"""

from __future__ import annotations

import re

PREFIX = "swarm"
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")
# An agent id: ASCII decimal, no leading zero, fewer than 10 digits. Written out as [0-9]
# (never \d, str.isdigit or int() alone, which take every Unicode digit: "٣", "３", "³").
_AGENT_ID = re.compile(r"(?:0|[1-9][0-9]{0,8})", re.ASCII)


def check_run_id(run_id: str) -> str:
    """``run_id`` if it is one clean key chunk (letters, digits, ``_ . -``); else ValueError."""
    if not isinstance(run_id, str) or not _CHUNK.match(run_id):
        raise ValueError(f"run id {run_id!r} must be letters, digits, '_', '.' or '-'")
    return run_id


def run_prefix(run_id: str) -> str:
    return f"{PREFIX}/{check_run_id(run_id)}"


def config(run_id: str) -> str:
    return f"{run_prefix(run_id)}/config"


def view(run_id: str, agent: int | str) -> str:
    return f"{run_prefix(run_id)}/agents/{agent}/view"


def action(run_id: str, agent: int | str) -> str:
    return f"{run_prefix(run_id)}/agents/{agent}/action"


def why(run_id: str, agent: int | str) -> str:
    """Agent ``agent``'s decision diagnostics (swarm.diagnostics), with ``--diagnostics``."""
    return f"{run_prefix(run_id)}/agents/{agent}/why"


def world(run_id: str, topic: str) -> str:
    """``topic``: states, metrics, events or summary."""
    return f"{run_prefix(run_id)}/world/{topic}"


def alive_world(run_id: str) -> str:
    return f"{run_prefix(run_id)}/alive/world"


def alive_agent(run_id: str, agent: int | str) -> str:
    return f"{run_prefix(run_id)}/alive/agents/{agent}"


ALL_ALIVE_WORLDS = f"{PREFIX}/*/alive/world"
"""Matches the world token of every run (how ``swarm agent`` and ``swarm watch`` find one)."""


def parse_agent_id(text: str) -> int | None:
    """The agent id that ``text`` spells, or None: the one place an id is read, from a key
    or from the command line. Only ASCII digits, no sign, no leading zero (``0``, ``7``,
    ``12``; not ``07``, ``-1``, ``+1``, ``٣``, ``３`` or ``³``), fewer than 10 digits.
    Never raises."""
    if isinstance(text, str) and _AGENT_ID.fullmatch(text):
        return int(text)
    return None


def agent_of(key: str) -> int | None:
    """The agent id in ``.../agents/<i>/...`` or ``.../alive/agents/<i>``; None if the key
    holds no well-formed id (:func:`parse_agent_id`)."""
    parts = str(key).split("/")
    for at, part in enumerate(parts[:-1]):
        if part == "agents":
            return parse_agent_id(parts[at + 1])
    return None


def sender_of(key: str, agents: int) -> str:
    """Whom to log a rejected message of ``key`` under (``InvalidLog``): the key itself when
    it names an agent of a run of ``agents``, else one shared name for every key that does
    not (``.../agents/<not an id>/...``), so that a flood of fresh malformed keys prints at
    most one line per period."""
    agent = agent_of(key)
    if agent is not None and 0 <= agent < agents:
        return str(key)
    parts = str(key).split("/")
    if "agents" in parts[:-1]:
        at = parts.index("agents")
        return "/".join(parts[: at + 1] + ["<not an agent id>"] + parts[at + 2:])
    return str(key)


def run_of(key: str) -> str | None:
    """The run id of any key of a run; None when ``key`` is not one."""
    parts = str(key).split("/")
    if len(parts) >= 3 and parts[0] == PREFIX and _CHUNK.match(parts[1]):
        return parts[1]
    return None

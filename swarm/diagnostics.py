"""Why each agent did what it did: the decisions channel of ``trajectory.mcap``.

``--diagnostics off|summary|full`` (``RunSetup.diagnostics``) sets how much of every
decision is kept, per agent and tick (docs/diagnostics.md has the bytes each costs):

* ``off``: nothing (no ``/decisions`` messages);
* ``summary`` (the default): the QP's ``violation`` (its slack: the largest amount [m/s] by
  which the chosen action misses a linearised constraint, 0 when all hold), how many
  neighbours the decision used and how many of their constraints bind at the chosen action;
* ``full``: also everything the decision saw and made: its own state, velocity and the goal
  its policy aimed at (an orbit's escape waypoint while escaping), arrived and backing off,
  the safety margin (larger while an agent predicts ahead under latency), the neighbours used
  (ids, positions, velocities), the ORCA half-planes in normalised action space (``rows u >=
  rhs``), the combined and the chosen action. ``swarm explain`` recomputes the decision from
  these inputs and draws it.

:class:`AgentWhy` is one agent's record; :func:`why_of` makes it from a decision
(:class:`rlorca.decision.Decision`, or one row of a :class:`~rlorca.decision.DecisionBatch`);
:func:`pack_why` / :func:`unpack_why` carry it from an agent process to the world on
``swarm/<run>/agents/<i>/why`` (docs/protocol.md); :func:`decisions_message` is the log's
message of a tick. Pure: numpy and msgpack only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

LEVELS = ("off", "summary", "full")
DEFAULT_LEVEL = "summary"
BINDING_TOL = 1e-6  # [m/s] a constraint whose slack at the chosen action is below this binds
MAX_WHY_BYTES = 64 * 1024  # [bytes] a full record with 100 neighbours is ~9 KB
TOPIC_DECISIONS = "/decisions"
MAX_OBSTACLE_LINES = 4096  # a map's edges a record may carry


def check_level(level: str) -> str:
    if level not in LEVELS:
        raise ValueError(f"diagnostics must be one of {', '.join(LEVELS)}, got {level!r}")
    return level


@dataclass(frozen=True)
class AgentWhy:
    """One agent's decision at view ``tick``, meant for tick ``tick + lead``."""

    tick: int
    lead: int
    violation: float  #: [m/s]
    used: int  #: neighbours the decision used
    binding: int  #: of its constraints (the neighbours' and the obstacles'), those binding at the chosen action
    detail: dict[str, Any] | None = None  #: ``full`` only: see the module docstring

    @property
    def target(self) -> int:
        return self.tick + self.lead


def why_of(level: str, tick: int, lead: int, *, state, velocity, goal, arrived: bool, backing: bool,
           safety_margin: float, neighbour_ids, nbr_positions, nbr_velocities, action, combined,
           violation: float, rows, rhs, action_scale, obstacle_lines: int = 0, nudge: float = 0.0,
           nbr_radii=None, nbr_margins=None) -> AgentWhy | None:
    """The record of one decision (None at level ``off``). ``neighbour_ids (c,)`` and
    ``nbr_positions, nbr_velocities (c, 2)``: the neighbours the decision used, in its order;
    ``rows (m + c, 2)``, ``rhs (m + c,)``: the half-planes in normalised action space, the
    ``obstacle_lines`` (m) static obstacles' first, then the neighbours' (none but for
    ``rl-orca``); ``action``, ``combined`` physical [rad, m/s^2]; ``action_scale`` (2,);
    ``nudge``: its symmetry breaker (rlorca.nudge); ``nbr_radii (c,)`` [m] the neighbours';
    ``nbr_margins (c,)`` [m] how much larger the decision took each of them for the age of its
    data (rlorca.decision.stale_margins; None: none)."""
    if level == "off":
        return None
    rows = np.asarray(rows, dtype=float).reshape(-1, 2)
    rhs = np.asarray(rhs, dtype=float).reshape(-1)
    used = len(np.asarray(neighbour_ids).reshape(-1))
    if level == "summary":
        return summary_of(tick, lead, violation, used, rows, rhs, action, action_scale)
    binding = binding_count(rows, rhs, action, action_scale)
    detail = None
    if level == "full":
        detail = {
            "state": _floats(state), "velocity": _floats(velocity), "goal": _floats(goal),
            "arrived": bool(arrived), "backing": bool(backing), "safety_margin": float(safety_margin),
            "neighbours": [int(i) for i in np.asarray(neighbour_ids).reshape(-1)],
            "nbr_positions": _pairs(nbr_positions), "nbr_velocities": _pairs(nbr_velocities),
            "rows": _pairs(rows), "rhs": _floats(rhs), "obstacle_lines": int(obstacle_lines) if len(rows) else 0,
            "nudge": float(nudge),
            "nbr_radii": [] if nbr_radii is None else _floats(nbr_radii),
            "nbr_margins": [] if nbr_margins is None or not np.any(nbr_margins) else _floats(nbr_margins),
            "action": _floats(action), "combined": _floats(combined),
        }
    return AgentWhy(int(tick), int(lead), float(violation), used, binding, detail)


def summary_of(tick: int, lead: int, violation: float, used: int, rows, rhs, action, action_scale) -> AgentWhy:
    """The ``summary`` record of a decision (what :func:`why_of` gives at that level), from
    the few figures it needs: an agent process makes one every tick."""
    return AgentWhy(int(tick), int(lead), float(violation), int(used), binding_count(rows, rhs, action, action_scale))


def binding_count(rows, rhs, action, action_scale) -> int:
    """How many of the half-planes ``rows (m, 2) u >= rhs (m,)`` in normalised action space
    bind at the physical ``action`` (its slack within BINDING_TOL), ``u = action / action_scale``."""
    if not len(rows):
        return 0
    u0, u1 = float(action[0]) / float(action_scale[0]), float(action[1]) / float(action_scale[1])
    # in Python floats: a handful of rows, where numpy's calls would cost more than the sums
    # (a decision's own arrays, (m, 2) and (m,), are read as they are: an agent counts every tick)
    if not (type(rows) is np.ndarray and rows.ndim == 2):
        rows = np.asarray(rows, dtype=float).reshape(-1, 2)
    if not (type(rhs) is np.ndarray and rhs.ndim == 1):
        rhs = np.asarray(rhs, dtype=float).reshape(-1)
    return sum(abs(r0 * u0 + r1 * u1 - b) <= BINDING_TOL for (r0, r1), b in zip(rows.tolist(), rhs.tolist()))


def _floats(values) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float).reshape(-1)]


def _pairs(values) -> list[list[float]]:
    return np.asarray(values, dtype=float).reshape(-1, 2).tolist()


# -- agent -> world --------------------------------------------------------------------------
def pack_why(agent: int, why: AgentWhy) -> bytes:
    """The ``why`` message of agent ``agent`` (msgpack; floats as float64, exact)."""
    from swarm.net.messages import SCHEMA_VERSION, pack

    message = {"v": SCHEMA_VERSION, "id": int(agent), "tick": why.tick, "lead": why.lead,
               "violation": why.violation, "used": why.used, "binding": why.binding}
    if why.detail is not None:
        message["detail"] = why.detail
    return pack(message)


_DETAIL_SHAPES = {"state": 4, "velocity": 2, "goal": 2, "action": 2, "combined": 2}
_DETAIL_KEYS = frozenset(("state", "velocity", "goal", "arrived", "backing", "safety_margin", "neighbours",
                          "nbr_positions", "nbr_velocities", "rows", "rhs", "obstacle_lines", "action", "combined",
                          "nudge", "nbr_radii", "nbr_margins"))


def unpack_why(payload: bytes, key_agent: int | None, agents: int, max_neighbours: int) -> tuple[int, AgentWhy]:
    """Decode and check a ``why`` message that came on agent ``key_agent``'s key; returns
    ``(agent, record)``. :class:`swarm.net.messages.InvalidMessage` says what is wrong."""
    from swarm.net.messages import SCHEMA_VERSION, InvalidMessage, unpack_map

    if len(payload) > MAX_WHY_BYTES:
        raise InvalidMessage(f"a why message of {len(payload)} bytes, over {MAX_WHY_BYTES}")
    m = unpack_map(payload, MAX_WHY_BYTES)
    if m.get("v") != SCHEMA_VERSION:
        raise InvalidMessage(f"v must be {SCHEMA_VERSION}")
    agent = m.get("id")
    if type(agent) is not int or agent != key_agent or not 0 <= agent < agents:
        raise InvalidMessage(f"id {agent!r} is not the key's agent {key_agent}")
    tick, lead, used, binding = (m.get(k) for k in ("tick", "lead", "used", "binding"))
    if not all(type(v) is int and v >= 0 for v in (tick, lead, used, binding)) or used > max_neighbours \
            or binding > used + MAX_OBSTACLE_LINES:
        raise InvalidMessage("tick, lead, used and binding must be counts, used <= max_neighbours, binding <= "
                             "used + the obstacle lines")
    violation = m.get("violation")
    if type(violation) is not float or not (violation >= 0.0 and math.isfinite(violation)):
        raise InvalidMessage("violation must be a finite float >= 0")
    detail = m.get("detail")
    if detail is not None:
        _check_detail(detail, used)
    return agent, AgentWhy(tick, lead, violation, used, binding, detail)


def _check_detail(detail: Any, used: int) -> None:
    from swarm.net.messages import InvalidMessage

    if type(detail) is not dict or set(detail) != _DETAIL_KEYS:
        raise InvalidMessage(f"detail must hold exactly {sorted(_DETAIL_KEYS)}")

    def numbers(value: Any, count: int, name: str) -> None:
        if type(value) is not list or len(value) != count or not all(
                type(v) is float and math.isfinite(v) for v in value):
            raise InvalidMessage(f"detail.{name} must be {count} finite floats")

    for name, count in _DETAIL_SHAPES.items():
        numbers(detail[name], count, name)
    if type(detail["arrived"]) is not bool or type(detail["backing"]) is not bool:
        raise InvalidMessage("detail.arrived and detail.backing must be booleans")
    numbers([detail["safety_margin"]], 1, "safety_margin")
    numbers([detail["nudge"]], 1, "nudge")
    if detail["nbr_radii"]:
        numbers(detail["nbr_radii"], used, "nbr_radii")
    if detail["nbr_margins"]:
        numbers(detail["nbr_margins"], used, "nbr_margins")
        if not detail["nbr_radii"] or min(detail["nbr_margins"]) < 0.0:
            raise InvalidMessage("detail.nbr_margins must be >= 0 and come with detail.nbr_radii")
    ids = detail["neighbours"]
    if type(ids) is not list or len(ids) != used or not all(type(i) is int and i >= 0 for i in ids):
        raise InvalidMessage(f"detail.neighbours must be {used} agent ids")
    for name in ("nbr_positions", "nbr_velocities"):
        if type(detail[name]) is not list or len(detail[name]) != used:
            raise InvalidMessage(f"detail.{name} must be {used} pairs")
        for pair in detail[name]:
            numbers(pair, 2, name)
    m = detail["obstacle_lines"]
    if type(m) is not int or not 0 <= m <= MAX_OBSTACLE_LINES:
        raise InvalidMessage(f"detail.obstacle_lines must be a count up to {MAX_OBSTACLE_LINES}")
    rows = detail["rows"]
    if type(rows) is not list or len(rows) not in (0, m + used):
        raise InvalidMessage(f"detail.rows must be 0 or {m + used} pairs (obstacle_lines + used)")
    for pair in rows:
        numbers(pair, 2, "rows")
    numbers(detail["rhs"], len(rows), "rhs")


# -- the log ---------------------------------------------------------------------------------
_PER_AGENT = {"type": "array", "items": {"type": ["number", "integer", "null"]}}
DECISIONS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "swarm.Decisions",
    "description": "Why every agent did what it did at a tick (swarm.diagnostics); arrays "
                   "indexed by agent id, null where the decision is not known (its record was "
                   "lost, or the world braked the vehicle)",
    "type": "object",
    "properties": {
        "tick": {"type": "integer", "minimum": 0,
                 "description": "as /actions: the tick during which the actions were applied (1 for the first)"},
        "time": {"type": "number", "description": "[s] simulated, at its end (as /actions)"},
        "level": {"type": "string", "enum": ["summary", "full"]},
        "violation": {**_PER_AGENT, "description": "[m/s] the QP's slack: the largest amount the chosen "
                                                   "action misses a linearised constraint by"},
        "used": {**_PER_AGENT, "description": "neighbours the decision used"},
        "binding": {**_PER_AGENT, "description": "their constraints binding at the chosen action"},
        "view_tick": {**_PER_AGENT, "description": "the tick of the view the agent decided on"},
        "lead": {**_PER_AGENT, "description": "ticks ahead of its view the decision was meant for (0 in lockstep)"},
        "detail": {"type": "array", "items": {"type": ["object", "null"]},
                   "description": "full only: the decision's inputs, half-planes and outputs per agent"},
    },
    "required": ["tick", "time", "level", "violation", "used", "binding", "view_tick", "lead"],
}


def decisions_message(tick: int, time: float, level: str, whys: list[AgentWhy | None]) -> dict[str, Any]:
    """The ``/decisions`` message of the actions applied during tick ``tick`` (ending at
    ``time`` [s], as the tick's ``/actions``), from each agent's record (None: unknown)."""
    message: dict[str, Any] = {
        "tick": int(tick), "time": float(time), "level": level,
        "violation": [None if w is None else w.violation for w in whys],
        "used": [None if w is None else w.used for w in whys],
        "binding": [None if w is None else w.binding for w in whys],
        "view_tick": [None if w is None else w.tick for w in whys],
        "lead": [None if w is None else w.lead for w in whys],
    }
    if level == "full":
        message["detail"] = [None if w is None else w.detail for w in whys]
    return message


def crowd_whys(level: str, tick: int, batch: Any, states, velocities, goals, arrived, safety_margin: float,
               action_scale, method: str, nudges=None, radii=None) -> list[AgentWhy | None]:
    """Every agent's record from a :class:`rlorca.decision.DecisionBatch` of ``decide_crowd``
    on ``states, velocities (N, ...)``, the policy's ``goals (N, 2)`` and ``arrived (N,)``;
    ``method``: only ``rl-orca`` has half-planes in action space; ``nudges (N,)`` (None: off)
    and ``radii (N,)`` [m] as the decision had them; ``action_scale`` one (2,) or (N, 2)."""
    if level == "off":
        return [None] * len(states)
    out = []
    for i in range(len(states)):
        ids = batch.neighbours[i]
        ids = ids[ids >= 0]
        m = 0 if batch.obstacle_lines is None else int(batch.obstacle_lines[i])
        count = m + len(ids) if method == "rl-orca" else 0
        out.append(why_of(
            level, tick, 0, state=states[i], velocity=velocities[i], goal=goals[i], arrived=bool(arrived[i]),
            backing=bool(batch.backing[i]), safety_margin=safety_margin, neighbour_ids=ids,
            nbr_positions=states[ids, :2], nbr_velocities=velocities[ids], action=batch.actions[i],
            combined=batch.combined[i], violation=float(batch.violation[i]),
            rows=batch.rows[i, :count], rhs=batch.rhs[i, :count],
            action_scale=np.asarray(action_scale).reshape(-1, 2)[i % len(np.asarray(action_scale).reshape(-1, 2))],
            obstacle_lines=m, nudge=0.0 if nudges is None else float(nudges[i]),
            nbr_radii=None if radii is None else np.asarray(radii)[ids]))
    return out

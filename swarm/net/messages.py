"""The messages of a run: msgpack maps with a schema version, validated field by field.

Every message is a msgpack map with string keys and ``"v": SCHEMA_VERSION``. Arrays that
scale with the number of agents travel as little-endian raw bytes (msgpack ``bin``), so a
float64 crosses the network bit for bit and any client decodes it with one
``numpy.frombuffer``. docs/protocol.md lists every field; the decoders here are the
definition. A decoder raises :class:`InvalidMessage` saying what is wrong; the receiver
counts it, logs it (:class:`InvalidLog`) and drops the message. Nothing in a message is
trusted before it is checked: types, shapes, finite numbers, known ids, sane ticks.
"""

from __future__ import annotations

import bisect
import functools
import math
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, TextIO

import msgpack
import numpy as np

SCHEMA_VERSION = 1
MAX_ACTION_BYTES = 1024  # [bytes] an action message is ~150
MAX_VIEW_BYTES = 1 << 20  # [bytes] a view with thousands of neighbours still fits
MAX_CONFIG_BYTES = 1 << 20


@functools.cache
def status_count() -> int:
    """How many codes :class:`rlorca.safety.Status` has (0 ..); imported on first use, so an
    agent looking for its run answers Ctrl-C before rlorca has loaded."""
    from rlorca.safety import Status

    assert [int(s) for s in Status] == list(range(len(Status)))
    return len(Status)


class InvalidMessage(ValueError):
    """A message that fails validation; the text says which field and why."""


def pack(message: dict[str, Any]) -> bytes:
    """``msgpack.packb(message, use_bin_type=True)``, with one reused packer per thread."""
    try:
        packer = _packers.packer
    except AttributeError:
        packer = _packers.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(message)


_packers = threading.local()


def _unpack_options(limit: int) -> dict[str, Any]:
    options = _UNPACK_OPTIONS.get(limit)
    if options is None:
        options = dict(raw=False, strict_map_key=True, use_list=True, max_str_len=limit,
                       max_bin_len=limit, max_array_len=limit, max_map_len=1024, max_ext_len=0)
        if len(_UNPACK_OPTIONS) < 64:
            _UNPACK_OPTIONS[limit] = options
    return options


_UNPACK_OPTIONS: dict[int, dict[str, Any]] = {}


def _unpack(payload: bytes, limit: int) -> dict[str, Any]:
    if len(payload) > limit:
        raise InvalidMessage(f"{len(payload)} bytes, more than the {limit} allowed")
    try:
        message = msgpack.unpackb(payload, **_unpack_options(limit))
    except Exception as exc:  # msgpack raises several types for bad bytes
        raise InvalidMessage(f"not msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(message, dict):
        raise InvalidMessage(f"a msgpack {type(message).__name__}, not a map")
    version = message.get("v")
    if isinstance(version, bool) or not isinstance(version, int) or version != SCHEMA_VERSION:
        raise InvalidMessage(f"schema version {version!r}, expected {SCHEMA_VERSION}")
    return message


def _fields(message: dict[str, Any], required: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    missing = [k for k in required if k not in message]
    if missing:
        raise InvalidMessage(f"missing field(s) {', '.join(missing)}")
    unknown = sorted(set(message) - set(required) - set(optional) - {"v"})
    if unknown:
        raise InvalidMessage(f"unknown field(s) {', '.join(map(str, unknown))}")


def _int(message: dict[str, Any], key: str, lo: int, hi: int) -> int:
    value = message[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise InvalidMessage(f"{key} is {type(value).__name__}, not an integer")
    if not lo <= value <= hi:
        raise InvalidMessage(f"{key} = {value} outside [{lo}, {hi}]")
    return value


def _bool(message: dict[str, Any], key: str) -> bool:
    value = message[key]
    if not isinstance(value, bool):
        raise InvalidMessage(f"{key} is {type(value).__name__}, not a boolean")
    return value


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InvalidMessage(f"{key} holds a {type(value).__name__}, not a number")
    value = float(value)
    if not math.isfinite(value):
        raise InvalidMessage(f"{key} holds {value}, not a finite number")
    return value


def _floats(message: dict[str, Any], key: str, n: int) -> list[float]:
    value = message[key]
    if not isinstance(value, list) or len(value) != n:
        raise InvalidMessage(f"{key} must be a list of {n} numbers")
    return [_number(x, key) for x in value]


def _numbers(message: dict[str, Any], *fields: tuple[str, int]) -> np.ndarray:
    """The numbers of several fixed-length list fields, checked and joined in one array
    (the fast path of :func:`_floats` for a view's own state)."""
    values: list = []
    for key, n in fields:
        value = message[key]
        if type(value) is not list or len(value) != n:
            raise InvalidMessage(f"{key} must be a list of {n} numbers")
        values += value
    for x in values:
        if type(x) is not float and type(x) is not int:  # bool is not a number here
            for key, n in fields:
                _floats(message, key, n)  # says which field and why
    out = np.array(values, dtype=float)
    if not np.isfinite(out).all():
        for key, n in fields:
            _floats(message, key, n)
    return out


def _array(message: dict[str, Any], key: str, dtype: str, shape: tuple[int, ...]) -> np.ndarray:
    value = message[key]
    if not isinstance(value, bytes):
        raise InvalidMessage(f"{key} is {type(value).__name__}, not raw bytes")
    dt = np.dtype(dtype)
    count = int(np.prod(shape)) if shape else 1
    if len(value) != count * dt.itemsize:
        raise InvalidMessage(f"{key} holds {len(value)} bytes, expected {count * dt.itemsize} "
                             f"for shape {shape} of {dt}")
    array = np.frombuffer(value, dtype=dt).reshape(shape)
    if dt.kind == "f" and not np.all(np.isfinite(array)):
        raise InvalidMessage(f"{key} holds a NaN or an infinity")
    return array


# -- view: world -> agent i -------------------------------------------------------------


@dataclass(frozen=True)
class View:
    """What agent ``id`` is told at ``tick``: its own full state and goal, and the public
    output (position, velocity) of the agents its decision can use, by id
    (:mod:`swarm.runtime.neighbourhood`)."""

    tick: int
    id: int
    state: np.ndarray  #: (4,) [m, m, rad, m/s]
    velocity: np.ndarray  #: (2,) [m/s] mean over the last step
    goal: np.ndarray  #: (2,) [m]
    arrived: bool
    nbr_ids: np.ndarray  #: (M,) int32, ascending, without ``id``
    nbr: np.ndarray  #: (M, 4) [x m, y m, vx m/s, vy m/s]
    sent: float  #: [s] the world's wall clock (time.time()) when it published the view


def _float_list(values) -> list[float]:
    """``[float(x) for x in values]``; a float64 array's ``tolist`` is the same list, sooner."""
    if type(values) is np.ndarray and values.dtype == _F8 and values.ndim == 1:
        return values.tolist()
    return [float(x) for x in values]


def pack_view(tick: int, agent: int, state: np.ndarray, velocity: np.ndarray, goal: np.ndarray,
              arrived: bool, nbr_ids: bytes, nbr: bytes, sent: float) -> bytes:
    """``nbr_ids`` (int32 LE) and ``nbr`` (float64 LE, 4 per neighbour) already packed
    (:meth:`swarm.runtime.neighbourhood.Neighbourhoods.views`)."""
    return pack({
        "v": SCHEMA_VERSION, "tick": int(tick), "id": int(agent),
        "state": _float_list(state), "vel": _float_list(velocity),
        "goal": _float_list(goal), "arrived": bool(arrived),
        "nbr_ids": nbr_ids, "nbr": nbr, "sent": float(sent),
    })


_unpack_options(MAX_VIEW_BYTES)
_VIEW_FIELDS = ("tick", "id", "state", "vel", "goal", "arrived", "nbr_ids", "nbr", "sent")


def unpack_view(payload: bytes, agent: int, agents: int) -> View:
    """Decode and check a view meant for ``agent`` of a run of ``agents``.

    A well-formed view passes a few cheap checks in one go (an agent decodes one every
    tick); anything they do not accept, or are not sure of, goes through the field by
    field checks of :func:`_unpack_view_checked`, which say what is wrong. Both give the
    same view for the same bytes."""
    if len(payload) <= MAX_VIEW_BYTES:
        try:
            m = msgpack.unpackb(payload, **_UNPACK_OPTIONS[MAX_VIEW_BYTES])
        except Exception:  # the checked path says why
            m = None
        if type(m) is dict and m.keys() == _VIEW_KEYS:
            view = _fast_view(m, agent, agents)
            if view is not None:
                return view
    return _unpack_view_checked(payload, agent, agents)


_VIEW_KEYS = frozenset(("v", "tick", "id", "state", "vel", "goal", "arrived", "nbr_ids", "nbr", "sent"))
_NUMBER_TYPES = frozenset((float, int))  # bool is not a number here


def _fast_view(m: dict[str, Any], agent: int, agents: int) -> View | None:
    """The view in the decoded map ``m`` (every field present, none unknown) if every check
    passes; None when any does not (or cannot tell), for the checked path to decide."""
    v, tick, ident, arrived, sent = m["v"], m["tick"], m["id"], m["arrived"], m["sent"]
    state, vel, goal, raw_ids, raw_nbr = m["state"], m["vel"], m["goal"], m["nbr_ids"], m["nbr"]
    if not (type(v) is int and v == SCHEMA_VERSION and type(tick) is int and 0 <= tick <= 2**31 - 1
            and type(ident) is int and ident == agent and 0 <= agent < agents
            and type(arrived) is bool and type(sent) is float
            and type(state) is list and len(state) == 4 and type(vel) is list and len(vel) == 2
            and type(goal) is list and len(goal) == 2
            and type(raw_ids) is bytes and type(raw_nbr) is bytes and not len(raw_ids) % 4
            and len(raw_nbr) == 8 * len(raw_ids)):
        return None
    own = state + vel + goal
    if not _NUMBER_TYPES.issuperset(map(type, own)):
        return None
    try:
        total = sum(own) + sent  # NaN or infinite if any is; overflow only sends it the slow way
    except OverflowError:  # an int too large for a float
        return None
    count = len(raw_ids) // 4
    if count:
        ids = memoryview(raw_ids).cast("i").tolist() if _NATIVE_LE else np.frombuffer(raw_ids, dtype=_I4).tolist()
        if not (ids[0] >= 0 and ids[-1] < agents and (count == 1 or ids == sorted(set(ids)))):
            return None
        # A float64 is NaN or infinite only if its exponent bits are all set, so its top
        # byte (the last, little-endian) is 0x7f or 0xff; so is that of a finite one above
        # about 1e306, which the checked path then accepts.
        tops = raw_nbr[7::8]
        if b"\x7f" in tops or b"\xff" in tops:
            return None
        at = bisect.bisect_left(ids, agent)
        if at < count and ids[at] == agent:  # the recipient itself is among them
            raw_ids = raw_ids[: 4 * at] + raw_ids[4 * at + 4:]
            raw_nbr = raw_nbr[: 32 * at] + raw_nbr[32 * at + 32:]
            count -= 1
    if not math.isfinite(total):
        return None
    own_array = np.array(own, dtype=float)
    view = _new_view(View)  # what View(...) makes, without its frozen __init__'s nine setattrs
    view.__dict__.update(tick=tick, id=agent, state=own_array[:4], velocity=own_array[4:6],
                         goal=own_array[6:], arrived=arrived, nbr_ids=np.frombuffer(raw_ids, dtype=_I4),
                         nbr=np.frombuffer(raw_nbr, dtype=_F8).reshape(count, 4), sent=sent)
    return view


_new_view = object.__new__
_NATIVE_LE = sys.byteorder == "little" and struct.calcsize("i") == 4


def _unpack_view_checked(payload: bytes, agent: int, agents: int) -> View:
    """:func:`unpack_view` field by field: the reason of the first check that fails."""
    m = _unpack(payload, MAX_VIEW_BYTES)
    _fields(m, _VIEW_FIELDS)
    tick = _int(m, "tick", 0, 2**31 - 1)
    if _int(m, "id", 0, agents - 1) != agent:
        raise InvalidMessage(f"id {m['id']} on agent {agent}'s key")
    own = _numbers(m, ("state", 4), ("vel", 2), ("goal", 2))
    state, velocity, goal = own[:4], own[4:6], own[6:]
    arrived = _bool(m, "arrived")
    raw_ids, raw_nbr = m["nbr_ids"], m["nbr"]
    if not isinstance(raw_ids, bytes) or len(raw_ids) % 4:
        raise InvalidMessage("nbr_ids must be raw int32 bytes")
    if not isinstance(raw_nbr, bytes):
        raise InvalidMessage(f"nbr is {type(raw_nbr).__name__}, not raw bytes")
    count = len(raw_ids) // 4
    if len(raw_nbr) != 32 * count:
        raise InvalidMessage(f"nbr holds {len(raw_nbr)} bytes, expected {32 * count} for shape "
                             f"({count}, 4) of float64")
    ids = np.frombuffer(raw_ids, dtype=_I4)
    nbr = np.frombuffer(raw_nbr, dtype=_F8).reshape(count, 4)
    if count:
        if count > 1 and not (ids[1:] > ids[:-1]).all():
            raise InvalidMessage("nbr_ids are not strictly ascending")
        if ids[0] < 0 or ids[-1] >= agents:  # ascending: the ends bound them all
            raise InvalidMessage(f"nbr_ids hold an id outside [0, {agents - 1}]")
        if not np.isfinite(nbr).all():
            raise InvalidMessage("nbr holds a NaN or an infinity")
    sent = _number(m["sent"], "sent")
    at = int(np.searchsorted(ids, agent))
    if at < count and ids[at] == agent:  # the recipient itself is among them
        ids, nbr = np.concatenate((ids[:at], ids[at + 1:])), np.concatenate((nbr[:at], nbr[at + 1:]))
    return View(tick, agent, state, velocity, goal, arrived, ids, nbr, sent)


_I4, _F8 = np.dtype("<i4"), np.dtype("<f8")


# -- action: agent i -> world -----------------------------------------------------------


@dataclass(frozen=True)
class Action:
    """Agent ``id``'s answer to the view of ``tick``."""

    id: int
    tick: int
    action: tuple[float, float]  #: [rad, m/s^2] to apply
    combined: tuple[float, float]  #: [rad, m/s^2] before the safety layer
    status: int  #: rlorca.safety.Status code
    backing: bool  #: backing off (rlorca.recovery)
    compute_us: float  #: [us] the agent's decision time
    rejected: int  #: views the agent has rejected as invalid so far
    dropped: int = 0  #: its actions dropped by fault injection so far (--drop)
    lead: int = 0  #: ticks ahead the agent predicted: the action is meant for tick + lead


MAX_LEAD = 64  # [ticks] the largest lead an action may claim


def pack_action(agent: int, tick: int, action, combined, status: int, backing: bool,
                compute_us: float, rejected: int, dropped: int = 0, lead: int = 0) -> bytes:
    return pack({
        "v": SCHEMA_VERSION, "id": int(agent), "tick": int(tick),
        "action": [float(action[0]), float(action[1])],
        "combined": [float(combined[0]), float(combined[1])],
        "status": int(status), "backing": bool(backing), "compute_us": float(compute_us),
        "rejected": int(rejected), "dropped": int(dropped), "lead": int(lead),
    })


_ACTION_FIELDS = ("id", "tick", "action", "combined", "status", "backing", "compute_us", "rejected",
                  "dropped", "lead")


def unpack_action(payload: bytes, key_agent: int | None, agents: int, max_tick: int,
                  bounds: tuple[float, float]) -> Action:
    """Decode and check an action that arrived on agent ``key_agent``'s key in a run of
    ``agents`` that has published views up to ``max_tick``. ``bounds`` = (max steer [rad],
    max acceleration [m/s^2]): an action outside them is invalid, never clipped."""
    if key_agent is not None and 0 <= key_agent < agents and len(payload) <= MAX_ACTION_BYTES:
        try:
            m = msgpack.unpackb(payload, **_UNPACK_OPTIONS[MAX_ACTION_BYTES])
        except Exception:  # the checked path says why
            m = None
        if type(m) is dict and m.keys() == _ACTION_KEYS:
            action = _fast_action(m, key_agent, max_tick, bounds)
            if action is not None:
                return action
    return _unpack_action_checked(payload, key_agent, agents, max_tick, bounds)


_ACTION_KEYS = frozenset(("v", *_ACTION_FIELDS))
_unpack_options(MAX_ACTION_BYTES)


def _fast_action(m: dict[str, Any], key_agent: int, max_tick: int,
                 bounds: tuple[float, float]) -> Action | None:
    """The action in the decoded map ``m`` (every field present, none unknown) if every
    check passes at once; None when any does not, for the checked path to say why."""
    v, ident, tick, action, combined = m["v"], m["id"], m["tick"], m["action"], m["combined"]
    status, backing, compute_us = m["status"], m["backing"], m["compute_us"]
    rejected, dropped, lead = m["rejected"], m["dropped"], m["lead"]
    if not (type(v) is int and v == SCHEMA_VERSION and type(ident) is int and ident == key_agent
            and type(tick) is int and 0 <= tick <= max_tick
            and type(action) is list and len(action) == 2 and type(combined) is list and len(combined) == 2
            and type(status) is int and 0 <= status < status_count()
            and type(backing) is bool and type(compute_us) is float
            and type(rejected) is int and 0 <= rejected <= 2**62 and type(dropped) is int
            and 0 <= dropped <= 2**62 and type(lead) is int and 0 <= lead <= MAX_LEAD):
        return None
    steer, accel = action
    c0, c1 = combined
    if not (type(steer) is float and type(accel) is float and type(c0) is float and type(c1) is float
            and math.isfinite(steer + accel + c0 + c1 + compute_us)):
        return None
    max_steer, max_accel = bounds
    tol = 1e-9
    if abs(steer) > max_steer * (1 + tol) or abs(accel) > max_accel * (1 + tol):
        return None
    return Action(key_agent, tick, (steer, accel), (c0, c1), status, backing, compute_us, rejected,
                  dropped, lead)


def _unpack_action_checked(payload: bytes, key_agent: int | None, agents: int, max_tick: int,
                           bounds: tuple[float, float]) -> Action:
    """:func:`unpack_action` field by field: the reason of the first check that fails."""
    if key_agent is None or not 0 <= key_agent < agents:
        raise InvalidMessage(f"no agent {key_agent} in a run of {agents}")
    m = _unpack(payload, MAX_ACTION_BYTES)
    _fields(m, _ACTION_FIELDS)
    if _int(m, "id", 0, agents - 1) != key_agent:
        raise InvalidMessage(f"id {m['id']} on agent {key_agent}'s key")
    tick = _int(m, "tick", 0, max_tick)
    steer, accel = _floats(m, "action", 2)
    max_steer, max_accel = bounds
    tol = 1e-9
    if abs(steer) > max_steer * (1 + tol) or abs(accel) > max_accel * (1 + tol):
        raise InvalidMessage(f"action ({steer}, {accel}) outside the vehicle's limits "
                             f"(|steer| <= {max_steer}, |accel| <= {max_accel})")
    combined = _floats(m, "combined", 2)
    status = _int(m, "status", 0, status_count() - 1)
    backing = _bool(m, "backing")
    compute_us = _number(m["compute_us"], "compute_us")
    rejected = _int(m, "rejected", 0, 2**62)
    dropped = _int(m, "dropped", 0, 2**62)
    lead = _int(m, "lead", 0, MAX_LEAD)
    return Action(key_agent, tick, (steer, accel), (combined[0], combined[1]), status, backing,
                  compute_us, rejected, dropped, lead)


# -- everything else: plain maps ----------------------------------------------------------


def unpack_map(payload: bytes, limit: int = MAX_CONFIG_BYTES) -> dict[str, Any]:
    """A versioned msgpack map (config, metrics, states, events, summary): the receiver
    checks the fields it uses."""
    return _unpack(payload, limit)


class InvalidLog:
    """Counts rejected messages and prints at most one line per sender per ``period``
    seconds of the injected ``clock``, with how many more there were meanwhile."""

    def __init__(self, who: str, stream: TextIO | None = None, period: float = 10.0,
                 clock: Callable[[], float] = time.monotonic, max_senders: int = 4096) -> None:
        self.who = who
        self.stream = stream
        self.period = period  # [s]
        self.clock = clock
        self.count = 0
        self._last: dict[str, tuple[float, int]] = {}  # sender -> (last logged, suppressed)
        self._max_senders = max_senders  # a flood of fresh keys keeps memory bounded

    def reject(self, sender: str, reason: str) -> None:
        self.count += 1
        now = self.clock()
        last = self._last.get(sender)
        if last is not None and now - last[0] < self.period:
            self._last[sender] = (last[0], last[1] + 1)
            return
        if last is None and len(self._last) >= self._max_senders:
            self._last.clear()
        more = f" ({last[1]} more since the last report)" if last and last[1] else ""
        self._last[sender] = (now, 0)
        stream = self.stream if self.stream is not None else sys.stderr
        print(f"{self.who}: dropped an invalid message on {sender[:200]}: {reason[:300]}{more}",
              file=stream, flush=True)

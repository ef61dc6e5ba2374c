"""The messages of a run: msgpack maps with a schema version, validated field by field.

Every message is a msgpack map with string keys and ``"v": SCHEMA_VERSION``. Arrays that
scale with the number of agents travel as little-endian raw bytes (msgpack ``bin``), so a
float64 crosses the network bit for bit and any client decodes it with one
``numpy.frombuffer``. docs/protocol.md lists every field; the decoders here are the
definition: the view and the action, decoded every tick, have a typed schema each (a
msgspec struct, checked while it decodes), the rarer messages are plain maps whose
receivers check the fields they use. A decoder raises :class:`InvalidMessage` saying what is wrong; the receiver
counts it, logs it (:class:`InvalidLog`) and drops the message. Nothing in a message is
trusted before it is checked: types, shapes, finite numbers, known ids, sane ticks.
"""

from __future__ import annotations

import bisect
import functools
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Annotated, Any, Callable, Literal, TextIO

import msgpack
import msgspec
import numpy as np

SCHEMA_VERSION = 3  # docs/protocol.md, "Versioning": 3 added the view's nbr_arrived, the recovery map's detour_round
# and the decision map's stopping_guard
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


# -- the typed schemas of the view and the action --------------------------------------
#
# One msgspec struct per message is its schema: msgspec decodes the msgpack map straight
# into it and refuses, in the same pass, anything that is not exactly it (a missing or an
# unknown field, a key that is not a string, a wrong type: a bool is not an int, an int is a
# float, an extension type is nothing, a list of the wrong length, a number out of its
# range, a NaN or an infinity where a number is expected). What no schema can say (the id
# is the recipient's, the neighbours' ids ascend, the action is within the vehicle's
# limits) is checked after it. msgspec encodes a struct as the map of its fields in their
# order, the bytes msgpack.packb gives the same dict (a test says so).

MAX_LEAD = 64  # [ticks] the largest lead an action may claim, and a view's reach
_MAX_FLOAT = sys.float_info.max
Finite = Annotated[float, msgspec.Meta(ge=-_MAX_FLOAT, le=_MAX_FLOAT)]  # NaN and +-inf fail both
Count = Annotated[int, msgspec.Meta(ge=0, le=2**62)]


class _ViewWire(msgspec.Struct, forbid_unknown_fields=True, omit_defaults=True):
    v: Literal[3]  # SCHEMA_VERSION
    tick: Annotated[int, msgspec.Meta(ge=0, le=2**31 - 1)]
    id: Annotated[int, msgspec.Meta(ge=0)]
    state: tuple[Finite, Finite, Finite, Finite]
    vel: tuple[Finite, Finite]
    goal: tuple[Finite, Finite]
    arrived: bool
    nbr_ids: bytes
    nbr: bytes
    nbr_arrived: bytes
    sent: Finite
    reach: Annotated[int, msgspec.Meta(ge=0, le=MAX_LEAD)]
    due: Finite | None = None  # realtime only


class _ActionWire(msgspec.Struct, forbid_unknown_fields=True, omit_defaults=True):
    v: Literal[3]  # SCHEMA_VERSION
    id: Annotated[int, msgspec.Meta(ge=0)]
    tick: Annotated[int, msgspec.Meta(ge=0)]
    action: tuple[Finite, Finite]
    combined: tuple[Finite, Finite]
    status: Annotated[int, msgspec.Meta(ge=0)]
    backing: bool
    compute_us: Finite
    rejected: Count
    dropped: Count
    lead: Annotated[int, msgspec.Meta(ge=0)]
    # the decision's summary record (with --diagnostics summary; swarm.diagnostics), all or none
    violation: Annotated[float, msgspec.Meta(ge=0.0, le=_MAX_FLOAT)] | None = None
    used: Count | None = None
    binding: Count | None = None


assert SCHEMA_VERSION == 3, "the schemas' Literal[3] say which version they decode"
_VIEW_DECODER = msgspec.msgpack.Decoder(_ViewWire)
_ACTION_DECODER = msgspec.msgpack.Decoder(_ActionWire)
_ENCODER = msgspec.msgpack.Encoder()


def _decode(decoder: msgspec.msgpack.Decoder, payload: bytes, limit: int):
    """``payload`` decoded into ``decoder``'s schema; :class:`InvalidMessage` saying why not."""
    if len(payload) > limit:
        raise InvalidMessage(f"{len(payload)} bytes, more than the {limit} allowed")
    try:
        return decoder.decode(payload)
    except msgspec.ValidationError as exc:
        reason = str(exc)
        if reason.endswith("`$.v`"):
            raise InvalidMessage(f"schema version: {reason}, expected {SCHEMA_VERSION}") from None
        # the bounds that keep out NaN and infinities say it plainly
        reason = reason.replace(f"`float` >= {-_MAX_FLOAT!r}", "a finite number")
        raise InvalidMessage(reason.replace(f"`float` <= {_MAX_FLOAT!r}", "a finite number")) from None
    except msgspec.DecodeError as exc:
        raise InvalidMessage(f"not msgpack ({exc})") from None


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
    #: (M,) bool: which of them have arrived at their goals (parked; rlorca.detour goes round them)
    nbr_arrived: np.ndarray
    sent: float  #: [s] the world's wall clock (time.time()) when it published the view
    #: [ticks] the longest roll-forward the view holds everyone for: whoever the agent's
    #: decision could pick after rolling the snapshot forward this many ticks is among ``nbr``
    reach: int
    #: [s] realtime: the world's wall clock when it stops taking actions for ``tick`` and
    #: steps (None in lockstep, or from a world older than it: ``sent`` + one period)
    due: float | None = None


def _floats(values) -> tuple[float, ...]:
    """``values`` as a tuple of Python floats (a float64 array's ``tolist`` is the same, sooner)."""
    if type(values) is np.ndarray and values.dtype == _F8 and values.ndim == 1:
        return tuple(values.tolist())
    return tuple(float(x) for x in values)


def pack_view(tick: int, agent: int, state: np.ndarray, velocity: np.ndarray, goal: np.ndarray,
              arrived: bool, nbr_ids: bytes, nbr: bytes, nbr_arrived: bytes, sent: float, reach: int,
              due: float | None = None) -> bytes:
    """``nbr_ids`` (int32 LE), ``nbr`` (float64 LE, 4 per neighbour) and ``nbr_arrived``
    (one byte, 0 or 1, per neighbour) already packed
    (:meth:`swarm.runtime.neighbourhood.Neighbourhoods.views`) for a roll-forward of up to
    ``reach`` ticks."""
    return _ENCODER.encode(_ViewWire(SCHEMA_VERSION, int(tick), int(agent), _floats(state), _floats(velocity),
                                     _floats(goal), bool(arrived), nbr_ids, nbr, nbr_arrived, float(sent),
                                     int(reach), None if due is None else float(due)))


def unpack_view(payload: bytes, agent: int, agents: int) -> View:
    """Decode and check a view meant for ``agent`` of a run of ``agents``; :class:`InvalidMessage`
    says what is wrong."""
    m = _decode(_VIEW_DECODER, payload, MAX_VIEW_BYTES)
    if not 0 <= agent < agents or m.id != agent:
        raise InvalidMessage(f"id {m.id} on agent {agent}'s key")
    raw_ids, raw_nbr, raw_arrived = m.nbr_ids, m.nbr, m.nbr_arrived
    if len(raw_ids) % 4:
        raise InvalidMessage(f"nbr_ids holds {len(raw_ids)} bytes, not raw int32 (a multiple of 4)")
    count = len(raw_ids) // 4
    if len(raw_nbr) != 32 * count:
        raise InvalidMessage(f"nbr holds {len(raw_nbr)} bytes, expected {32 * count} for shape "
                             f"({count}, 4) of float64")
    if len(raw_arrived) != count:
        raise InvalidMessage(f"nbr_arrived holds {len(raw_arrived)} bytes, expected {count} (one per neighbour)")
    if raw_arrived.strip(b"\x00\x01"):
        raise InvalidMessage("nbr_arrived holds a byte other than 0 or 1")
    if count:
        ids = memoryview(raw_ids).cast("i").tolist() if _NATIVE_LE else np.frombuffer(raw_ids, dtype=_I4).tolist()
        if count > 1 and ids != sorted(set(ids)):
            raise InvalidMessage("nbr_ids are not strictly ascending")
        if ids[0] < 0 or ids[-1] >= agents:  # ascending: the ends bound them all
            raise InvalidMessage(f"nbr_ids hold an id outside [0, {agents - 1}]")
        # A float64 is NaN or infinite only if its exponent bits are all set, so its top
        # byte (the last, little-endian) is 0x7f or 0xff; only then look closer (a finite
        # one above about 1e306 has it too).
        tops = raw_nbr[7::8]
        if (b"\x7f" in tops or b"\xff" in tops) and not np.isfinite(np.frombuffer(raw_nbr, dtype=_F8)).all():
            raise InvalidMessage("nbr holds a NaN or an infinity")
        at = bisect.bisect_left(ids, agent)
        if at < count and ids[at] == agent:  # the recipient itself is among them
            raw_ids = raw_ids[: 4 * at] + raw_ids[4 * at + 4:]
            raw_nbr = raw_nbr[: 32 * at] + raw_nbr[32 * at + 32:]
            raw_arrived = raw_arrived[:at] + raw_arrived[at + 1:]
            count -= 1
    own = np.array(m.state + m.vel + m.goal)
    view = _new_view(View)  # what View(...) makes, without its frozen __init__'s nine setattrs
    view.__dict__.update(tick=m.tick, id=agent, state=own[:4], velocity=own[4:6], goal=own[6:],
                         arrived=m.arrived, nbr_ids=np.frombuffer(raw_ids, dtype=_I4),
                         nbr=np.frombuffer(raw_nbr, dtype=_F8).reshape(count, 4),
                         nbr_arrived=np.frombuffer(raw_arrived, dtype=np.bool_), sent=m.sent, reach=m.reach, due=m.due)
    return view


_new_view = object.__new__
_NATIVE_LE = sys.byteorder == "little" and struct.calcsize("i") == 4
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
    #: with ``--diagnostics summary``, the decision's summary record (swarm.diagnostics.AgentWhy's
    #: figures): ``(violation [m/s], neighbours used, constraints binding)``; None without
    summary: tuple[float, int, int] | None = None




def pack_action(agent: int, tick: int, action, combined, status: int, backing: bool,
                compute_us: float, rejected: int, dropped: int = 0, lead: int = 0,
                summary: tuple[float, int, int] | None = None) -> bytes:
    """``summary``: the decision's summary record, ``(violation, used, binding)``, or None
    (the fields are left out)."""
    violation, used, binding = (None, None, None) if summary is None else summary
    return _ENCODER.encode(_ActionWire(
        SCHEMA_VERSION, int(agent), int(tick), (float(action[0]), float(action[1])),
        (float(combined[0]), float(combined[1])), int(status), bool(backing), float(compute_us),
        int(rejected), int(dropped), int(lead), violation, used, binding))


def unpack_action(payload: bytes, key_agent: int | None, agents: int, max_tick: int,
                  bounds: tuple[float, float]) -> Action:
    """Decode and check an action that arrived on agent ``key_agent``'s key in a run of
    ``agents`` that has published views up to ``max_tick``. ``bounds`` = (max steer [rad],
    max acceleration [m/s^2]): an action outside them is invalid, never clipped."""
    if key_agent is None or not 0 <= key_agent < agents:
        raise InvalidMessage(f"no agent {key_agent} in a run of {agents}")
    m = _decode(_ACTION_DECODER, payload, MAX_ACTION_BYTES)
    if m.id != key_agent:
        raise InvalidMessage(f"id {m.id} on agent {key_agent}'s key")
    if m.tick > max_tick:
        raise InvalidMessage(f"tick = {m.tick} outside [0, {max_tick}]")
    steer, accel = m.action
    max_steer, max_accel = bounds
    tol = 1e-9
    if abs(steer) > max_steer * (1 + tol) or abs(accel) > max_accel * (1 + tol):
        raise InvalidMessage(f"action ({steer}, {accel}) outside the vehicle's limits "
                             f"(|steer| <= {max_steer}, |accel| <= {max_accel})")
    if m.status >= status_count():
        raise InvalidMessage(f"status = {m.status} outside [0, {status_count() - 1}]")
    if m.lead > MAX_LEAD:
        raise InvalidMessage(f"lead = {m.lead} outside [0, {MAX_LEAD}]")
    summary = (m.violation, m.used, m.binding)
    given = sum(x is not None for x in summary)
    if given not in (0, 3):
        raise InvalidMessage("violation, used and binding come together or not at all")
    return Action(key_agent, m.tick, m.action, m.combined, m.status, m.backing, m.compute_us, m.rejected,
                  m.dropped, m.lead, summary if given else None)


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

"""The wire format: every field of a view and an action is checked on receipt."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from rlorca.safety import Status
from swarm.net import keys
from swarm.net.messages import (
    SCHEMA_VERSION,
    InvalidLog,
    InvalidMessage,
    pack,
    pack_action,
    pack_view,
    unpack_action,
    unpack_view,
)

BOUNDS = (0.5, 2.0)  # [rad], [m/s^2]


def _view(**changes):
    message = msgpack.unpackb(pack_view(
        7, 1, np.array([1.0, 2.0, 0.5, 0.3]), np.array([0.2, 0.1]), np.array([5.0, 5.0]), False,
        np.array([0, 1, 3], dtype="<i4").tobytes(),
        np.arange(12, dtype="<f8").tobytes(), b"\x00\x01\x00", 1234.5, 4), raw=False)
    message.update(changes)
    return msgpack.packb(message, use_bin_type=True)


def _action(**changes):
    message = msgpack.unpackb(pack_action(2, 7, (0.1, -1.0), (0.2, -1.5), 1, False, 55.0, 0), raw=False)
    message.update(changes)
    return msgpack.packb(message, use_bin_type=True)


def test_a_view_round_trips_bit_for_bit_and_drops_the_recipient_itself():
    state = np.array([1.0 / 3.0, -2.0 / 7.0, math.pi, 0.1 + 0.2])
    nbr = np.array([[1.0, 2.0, 3.0, 4.0], [np.nextafter(1.0, 2.0), -0.0, 1e-300, 5.0]])
    payload = pack_view(3, 1, state, np.array([0.1, 0.2]), np.array([9.0, 8.0]), True,
                        np.array([1, 4], dtype="<i4").tobytes(), nbr.tobytes(), b"\x00\x01", 10.0, 3)
    view = unpack_view(payload, agent=1, agents=5)
    assert view.tick == 3 and view.arrived is True and view.reach == 3
    assert np.array_equal(view.state, state)
    assert view.nbr_ids.tolist() == [4]
    assert np.array_equal(view.nbr, nbr[1:])
    assert view.nbr_arrived.tolist() == [True]
    assert view.sent == 10.0 and view.due is None  # lockstep: no deadline on the wire
    timed = unpack_view(pack_view(3, 1, state, np.array([0.1, 0.2]), np.array([9.0, 8.0]), True,
                                  np.array([1, 4], dtype="<i4").tobytes(), nbr.tobytes(), b"\x00\x01", 10.0, 3,
                                  10.043), agent=1, agents=5)
    assert timed.due == 10.043 and "due" not in msgpack.unpackb(payload, raw=False)


@pytest.mark.parametrize("changes, reason", [
    ({"v": 1}, "schema version"),  # the version before reach and the summary fields
    ({"v": 2}, "schema version.*expected 3"),  # the version before nbr_arrived
    ({"v": SCHEMA_VERSION + 1}, "schema version"),
    ({"v": float(SCHEMA_VERSION)}, "schema version"),
    ({"tick": -1}, "tick"),
    ({"tick": 1.5}, "tick"),
    ({"tick": True}, "tick"),
    ({"id": 2}, "id"),
    ({"state": [1.0, 2.0, float("nan"), 0.0]}, "finite"),
    ({"state": [1.0, 2.0]}, "length 4.*state"),
    ({"state": "abcd"}, "array.*state"),
    ({"state": [1.0, 2.0, True, 0.0]}, "bool.*state"),
    ({"goal": [float("inf"), 0.0]}, "finite.*goal"),
    ({"sent": -float("inf")}, "finite.*sent"),
    ({"sent": "now"}, "sent"),
    ({"arrived": 1}, "bool.*arrived"),
    ({"nbr_ids": b"\x00\x00\x00"}, "multiple of 4"),
    ({"nbr_ids": "abcd"}, "bytes.*nbr_ids"),
    ({"nbr_ids": np.array([0, 9], dtype="<i4").tobytes(), "nbr": np.zeros(8).tobytes(), "nbr_arrived": b"\0\0"},
     "outside"),
    ({"nbr_ids": np.array([3, 1], dtype="<i4").tobytes(), "nbr": np.zeros(8).tobytes(), "nbr_arrived": b"\0\0"},
     "ascending"),
    ({"nbr": np.zeros(11).tobytes()}, "bytes"),
    ({"nbr": np.full(12, np.nan).tobytes()}, "NaN"),
    ({"nbr": [1.0] * 12}, "bytes.*nbr"),
    ({"nbr": msgpack.ExtType(1, b"x")}, "ext.*nbr"),
    ({"extra": 1}, "unknown"),
    ({"nbr_arrived": b"\x00\x01"}, "nbr_arrived holds 2 bytes, expected 3"),
    ({"nbr_arrived": b"\x00\x02\x00"}, "nbr_arrived holds a byte other than 0 or 1"),
    ({"nbr_arrived": [0, 1, 0]}, "bytes.*nbr_arrived"),
    ({"reach": 65}, "reach"),
    ({"reach": -1}, "reach"),
    ({"reach": 2.0}, "reach"),
])
def test_a_bad_view_is_rejected_with_the_reason(changes, reason):
    with pytest.raises(InvalidMessage, match=reason):
        unpack_view(_view(**changes), agent=1, agents=5)


def test_a_view_missing_a_field_is_rejected():
    message = msgpack.unpackb(_view(), raw=False)
    del message["goal"]
    with pytest.raises(InvalidMessage, match="missing"):
        unpack_view(msgpack.packb(message), agent=1, agents=5)


@pytest.mark.parametrize("payload", [
    b"", b"\xc1", b"garbage that is not msgpack \xff\xfe", msgpack.packb([1, 2, 3]),
    msgpack.packb({1: 2}), msgpack.packb("a string"), b"\x00" * 5000,
    msgpack.packb({"v": SCHEMA_VERSION, "x": "y" * 4000}),
])
def test_garbage_is_an_invalid_message_not_a_crash(payload):
    with pytest.raises(InvalidMessage):
        unpack_action(payload, 2, 5, 10, BOUNDS)
    with pytest.raises(InvalidMessage):
        unpack_view(payload, 1, 5)


def test_an_action_round_trips():
    action = unpack_action(_action(), key_agent=2, agents=5, max_tick=7, bounds=BOUNDS)
    assert action.action == (0.1, -1.0) and action.combined == (0.2, -1.5)
    assert action.tick == 7 and action.status == 1 and action.compute_us == 55.0


@pytest.mark.parametrize("changes, key_agent, reason", [
    ({}, 3, "id 2 on agent 3's key"),  # agent 3 speaking for agent 2
    ({}, None, "no agent"),
    ({}, 9, "no agent"),
    ({"tick": 8}, 2, "tick"),  # a tick the world has not published yet
    ({"action": [0.6, 0.0]}, 2, "limits"),
    ({"action": [0.0, -2.5]}, 2, "limits"),
    ({"action": [float("nan"), 0.0]}, 2, "finite"),
    ({"action": [0.0]}, 2, "length 2.*action"),
    ({"status": len(Status)}, 2, "status"),
    ({"status": -1}, 2, "status"),
    ({"backing": "no"}, 2, "bool.*backing"),
    ({"lead": 65}, 2, "lead"),
    ({"lead": True}, 2, "lead"),
    ({"dropped": 2**62 + 1}, 2, "dropped"),
    ({"v": True}, 2, "schema version"),
    ({"v": 1}, 2, "schema version"),
    ({"v": float(SCHEMA_VERSION)}, 2, "schema version"),
    ({"extra": 1}, 2, "unknown"),
    ({"compute_us": float("inf")}, 2, "finite"),
    ({"rejected": -1}, 2, "rejected"),
])
def test_a_bad_action_is_rejected_and_never_clipped(changes, key_agent, reason):
    with pytest.raises(InvalidMessage, match=reason):
        unpack_action(_action(**changes), key_agent, agents=5, max_tick=7, bounds=BOUNDS)


def test_the_agent_id_comes_from_a_well_formed_key_only():
    assert keys.agent_of("swarm/r/agents/12/action") == 12
    assert keys.agent_of("swarm/r/alive/agents/0") == 0
    for bad in ("swarm/r/agents/012/action", "swarm/r/agents/-1/action", "swarm/r/agents/x/action",
                "swarm/r/agents/99999999999/action"):
        assert keys.agent_of(bad) is None
    assert keys.run_of("swarm/abc-1/alive/world") == "abc-1"
    with pytest.raises(ValueError):
        keys.check_run_id("a/b")


def test_invalid_messages_are_logged_once_per_sender_and_period():
    class Stream:
        lines: list[str] = []

        def write(self, text):
            if text.strip():
                self.lines.append(text)

        def flush(self):
            pass

    now = [0.0]
    log = InvalidLog("w", Stream(), period=10.0, clock=lambda: now[0])
    for _ in range(5):
        log.reject("k1", "bad")
    log.reject("k2", "bad")
    now[0] = 11.0
    log.reject("k1", "bad")
    assert log.count == 7
    assert len(Stream.lines) == 3
    assert "4 more" in Stream.lines[-1]


def test_pack_refuses_nothing_it_is_given_but_unpack_checks_the_version():
    with pytest.raises(InvalidMessage, match="version"):
        unpack_action(pack({"v": 0}), 2, 5, 7, BOUNDS)


def _same_view(a, b):
    assert (a.tick, a.id, a.arrived, a.sent) == (b.tick, b.id, b.arrived, b.sent)
    for name in ("state", "velocity", "goal", "nbr_ids", "nbr"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), name


def test_the_schemas_write_the_bytes_msgpack_writes_for_the_same_map():
    """A view and an action packed from their structs are the msgpack maps of
    docs/protocol.md, byte for byte what msgpack.packb gives the same fields in the same
    order (so any msgpack client reads them, and the decoders read what such a client writes)."""
    view = pack_view(300, 1, np.array([1.0, -2.5, 0.5, 0.3]), np.array([0.2, 0.1]), np.array([5.0, 5.0]), True,
                     np.array([0, 3], dtype="<i4").tobytes(), np.arange(8, dtype="<f8").tobytes(), b"\x01\x00",
                     1234.5, 10)
    assert view == msgpack.packb(msgpack.unpackb(view, raw=False), use_bin_type=True)
    assert list(msgpack.unpackb(view, raw=False)) == ["v", "tick", "id", "state", "vel", "goal", "arrived",
                                                      "nbr_ids", "nbr", "nbr_arrived", "sent", "reach"]
    action = pack_action(2, 7, (0.1, -1.0), (0.2, -1.5), 1, False, 55.0, 3, 4, 5)
    assert action == msgpack.packb({"v": SCHEMA_VERSION, "id": 2, "tick": 7, "action": [0.1, -1.0],
                                    "combined": [0.2, -1.5], "status": 1, "backing": False, "compute_us": 55.0,
                                    "rejected": 3, "dropped": 4, "lead": 5}, use_bin_type=True)


@pytest.mark.parametrize("changes", [
    {"sent": 7},  # an integer time
    {"state": [1, 2, 0, 0]},  # integer numbers
    {"state": [2**64 - 1, -(2**63), 0, 0]},  # the largest msgpack integers are numbers too
    {"nbr": np.full(12, 1e307).tobytes()},  # huge but finite
    {"nbr": np.full(12, -1.7976931348623157e308).tobytes()},  # the most negative float64
    {"arrived": True, "tick": 0},
])
def test_what_a_foreign_world_may_write_is_accepted(changes):
    payload = _view(**changes)
    message = msgpack.unpackb(payload, raw=False)
    view = unpack_view(payload, 1, 5)
    assert view.state.tolist() == [float(x) for x in message["state"]] and view.sent == float(message["sent"])
    assert view.nbr_ids.tolist() == [0, 3]  # the recipient's own row dropped
    assert np.array_equal(view.nbr, np.frombuffer(message["nbr"]).reshape(3, 4)[[0, 2]])
    assert view.nbr_arrived.tolist() == [False, False]  # agent 1's own flag dropped with its row


def test_an_infinity_among_the_neighbours_is_found_wherever_it_is():
    for row in range(3):
        for col in range(4):
            for bad in (np.inf, -np.inf, np.nan):
                nbr = np.ones((3, 4))
                nbr[row, col] = bad
                with pytest.raises(InvalidMessage, match="NaN or an infinity"):
                    unpack_view(_view(nbr=nbr.tobytes()), 1, 5)


def test_cut_or_corrupted_bytes_are_refused_never_a_crash():
    """Every prefix of a real view and of a real action, and each with one byte changed at
    every position to random values: a valid message or InvalidMessage, nothing else."""
    rng = np.random.default_rng(5)
    for payload, decode in ((_view(), lambda b: unpack_view(b, 1, 5)),
                            (_action(), lambda b: unpack_action(b, 2, 5, 7, BOUNDS))):
        decode(payload)
        for cut in range(len(payload)):
            with pytest.raises(InvalidMessage):
                decode(payload[:cut])
        refused = 0
        for at in range(len(payload)):
            for value in rng.integers(0, 256, 4):
                corrupted = bytearray(payload)
                corrupted[at] = int(value)
                try:
                    decode(bytes(corrupted))
                except InvalidMessage:
                    refused += 1
        assert refused > len(payload)  # most changes break it (a changed number may still be valid)


def test_an_action_may_carry_its_decisions_summary_all_three_figures_or_none():
    payload = pack_action(2, 7, (0.1, -1.0), (0.2, -1.5), 1, False, 55.0, 0, 0, 1, (0.25, 3, 2))
    assert msgpack.unpackb(payload)["used"] == 3
    assert unpack_action(payload, 2, 5, 7, BOUNDS).summary == (0.25, 3, 2)
    assert unpack_action(_action(), 2, 5, 7, BOUNDS).summary is None
    assert "used" not in msgpack.unpackb(_action())  # left out, not sent as nil
    for changes, reason in (({"used": 3}, "together"), ({"violation": 0.1, "used": 2}, "together"),
                            ({"violation": -0.1, "used": 2, "binding": 1}, "violation"),
                            ({"violation": float("nan"), "used": 2, "binding": 1}, "violation"),
                            ({"violation": 0.0, "used": -1, "binding": 0}, "used"),
                            ({"violation": 0.0, "used": 1, "binding": True}, "binding")):
        with pytest.raises(InvalidMessage, match=reason):
            unpack_action(_action(**changes), 2, 5, 7, BOUNDS)

"""An agent id in a key is ASCII decimal, read in one place (swarm.net.keys.parse_agent_id).

Python's ``str.isdigit`` and ``int`` accept every Unicode digit ("٣" and "３" are 3, "³"
passes isdigit and then makes int raise), so a key spelled with one must neither be taken
as another agent's nor raise anywhere; the world counts it as invalid and logs the lot at
most once per period."""

from __future__ import annotations

import io
import sys
import unicodedata

import pytest

from rlorca.scenarios import make_scenario
from swarm.evaluation import Run
from swarm.net import keys
from swarm.net.messages import pack_action
from swarm.options import PolicyChoice
from swarm.runsetup import RunSetup, ScenarioSetup, Timing
from swarm.runtime.world import Presence, World


def _numeric_characters() -> list[str]:
    """Every non-ASCII code point that Python or Unicode counts as a number of any kind:
    the categories Nd (decimal digits of every script, full-width ones), No (superscripts,
    circled and fraction digits), Nl (roman numerals...), and anything isdigit,
    isdecimal or isnumeric accepts."""
    found = []
    for code in range(0x80, sys.maxunicode + 1):
        ch = chr(code)
        if (unicodedata.category(ch) in ("Nd", "No", "Nl")
                or ch.isdigit() or ch.isdecimal() or ch.isnumeric()):
            found.append(ch)
    return found


NUMERIC = _numeric_characters()


def test_the_search_covers_every_class_of_unicode_digit():
    categories = {unicodedata.category(ch) for ch in NUMERIC}
    assert {"Nd", "No", "Nl"} <= categories
    for ch in ("٣", "３", "³", "①", "Ⅲ", "߃", "𝟛", "໓"):  # Arabic-Indic, full-width, superscript, ...
        assert ch in NUMERIC
    assert len(NUMERIC) > 1000


def test_only_ascii_digits_spell_an_agent_id():
    assert keys.parse_agent_id("0") == 0 and keys.parse_agent_id("12") == 12
    assert keys.parse_agent_id("999999999") == 999_999_999
    for bad in ("", "07", "-1", "+1", " 1", "1 ", "1\n", "1_0", "1e3", "0x1", "1000000000", "3.0"):
        assert keys.parse_agent_id(bad) is None, bad
    assert keys.parse_agent_id(None) is None and keys.parse_agent_id(3) is None


def test_no_unicode_digit_is_taken_for_an_agent_id_and_none_raises():
    for ch in NUMERIC:
        for chunk in (ch, "1" + ch, ch + "1", ch * 3):
            assert keys.parse_agent_id(chunk) is None, repr(chunk)
            for key in (keys.action("r", chunk), keys.view("r", chunk), keys.alive_agent("r", chunk)):
                assert keys.agent_of(key) is None, repr(key)


@pytest.fixture
def world(tmp_path):
    setup = RunSetup("r1", "now", ScenarioSetup.from_scenario(make_scenario("swap", 4)), "orca",
                     timing=Timing(clock="lockstep"))
    clock = [100.0]
    log = io.StringIO()
    w = World(None, Run(setup, tmp_path, PolicyChoice(None, None, None)), clock=lambda: clock[0], log_stream=log)
    w.roster.alive[:] = True
    return w, clock, log


def test_the_world_counts_every_unicode_spelled_action_as_invalid_and_logs_the_lot_once(world):
    w, clock, log = world
    for ch in NUMERIC:
        key = keys.action("r1", ch)
        w._on_action(_Sample(key, pack_action(3, 0, (0.0, 0.0), (0.0, 0.0), 1, False, 1.0, 0, 0, 0)))
    taken = w.inbox.drain()
    assert len(taken) == len(NUMERIC)
    for key, payload, _ in taken:
        assert w.book.accept(key, payload, 0) is None  # never agent 3's action
    assert w.invalid.count == len(NUMERIC)
    assert not any(w.book.pending[i] for i in range(w.n))
    lines = log.getvalue().splitlines()
    assert len(lines) == 1 and "agents/<not an agent id>/action" in lines[0]
    clock[0] += 10.0  # a period later: one more line, saying how many were not printed
    w.book.accept(keys.action("r1", "٣"), b"x", 0)
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and f"({len(NUMERIC) - 1} more since the last report)" in lines[1]


def test_a_unicode_spelled_token_is_nobody_s_presence(world):
    presence = Presence()
    for ch in NUMERIC:
        presence(_Sample(keys.alive_agent("r1", ch), b"", kind="SampleKind.DELETE"))
    assert {agent for agent, _ in presence.drain()} == {None}
    w, _, _ = world
    for ch in ("٣", "３", "³"):  # the withdrawn token of "agent ٣" does not kill agent 3
        w.presence(_Sample(keys.alive_agent("r1", ch), b"", kind="SampleKind.DELETE"))
    w._update_presence()
    assert w.roster.alive.all()


class _Sample:
    def __init__(self, key, payload, kind="SampleKind.PUT"):
        self.key_expr, self._payload, self.kind = key, payload, kind

    @property
    def payload(self):
        return _Bytes(self._payload)


class _Bytes:
    def __init__(self, data):
        self.data = data

    def to_bytes(self):
        return self.data

"""Why each agent did what it did: the /decisions channel at --diagnostics summary and full,
its records carried from agent to world, and ``swarm explain``. For eval and lockstep runs,
deciding again from the logged inputs gives the logged action to the bit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from cli_support import run_swarm
from swarm.diagnostics import (
    LEVELS, TOPIC_DECISIONS, AgentWhy, decisions_message, pack_why, unpack_why, why_of,
)
from swarm.explain import recompute, setting_of
from swarm.net.messages import InvalidMessage
from swarm.runlog import LOG_FILE, read_run_log

SWAP = ("--scenario", "swap", "--agents", "4")


def _decisions(run_dir):
    with open(run_dir / LOG_FILE, "rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[TOPIC_DECISIONS])]


def test_the_levels_are_the_options():
    from swarm.options import DIAGNOSTICS_LEVELS

    assert DIAGNOSTICS_LEVELS == LEVELS


def _record(level="full", used=2):
    return why_of(level, 7, 1, state=[0.0, 0.0, 0.0, 1.0], velocity=[1.0, 0.0], goal=[5.0, 0.0], arrived=False,
                  backing=False, safety_margin=0.05, neighbour_ids=np.arange(used) + 3,
                  nbr_positions=np.ones((used, 2)), nbr_velocities=np.zeros((used, 2)), action=[0.25, -1.0],
                  combined=[0.1, 2.0], violation=0.0, rows=np.tile([[1.0, 0.0]], (used, 1)),
                  rhs=np.array([0.5, 0.0])[:used], action_scale=np.array([0.5, 2.0]))


def test_a_record_counts_its_binding_constraints_and_travels_exactly():
    why = _record()
    assert (why.used, why.binding, why.target) == (2, 1, 8)  # u = (0.5, -0.5): row 0 binds at 0.5
    agent, back = unpack_why(pack_why(4, why), 4, 10, 10)
    assert agent == 4 and back == why
    summary = _record("summary")
    assert summary.detail is None and unpack_why(pack_why(4, summary), 4, 10, 10)[1] == summary
    assert _record("off") is None


@pytest.mark.parametrize("change, match", [
    (dict(id=5), "key's agent"), (dict(used=11), "max_neighbours"), (dict(violation=-1.0), "violation"),
    (dict(violation=float("nan")), "violation"), (dict(tick="7"), "counts"), (dict(v=1), "schema version"),
])
def test_a_bad_record_is_refused(change, match):
    import msgpack

    message = msgpack.unpackb(pack_why(4, _record()))
    message.update(change)
    with pytest.raises(InvalidMessage, match=match):
        unpack_why(msgpack.packb(message), 4, 10, 10)


def test_a_record_with_a_broken_detail_is_refused():
    import msgpack

    for key, value in (("state", [0.0] * 3), ("neighbours", [1]), ("rows", [[1.0, 0.0]]), ("arrived", 1)):
        message = msgpack.unpackb(pack_why(4, _record()))
        message["detail"][key] = value
        with pytest.raises(InvalidMessage, match="detail"):
            unpack_why(msgpack.packb(message), 4, 10, 10)


def test_a_tick_message_has_a_column_per_figure_and_nulls_for_the_unknown():
    message = decisions_message(3, 0.15, "summary", [AgentWhy(2, 0, 0.1, 2, 1), None])
    assert message == {"tick": 3, "time": 0.15, "level": "summary", "violation": [0.1, None],
                       "used": [2, None], "binding": [1, None], "view_tick": [2, None], "lead": [0, None]}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """An eval and a lockstep launch of the same swap with full diagnostics, and both with
    the default (summary)."""
    tmp = tmp_path_factory.mktemp("why")
    out = {}
    for name, command, extra in (("eval", "eval", ("--diagnostics", "full")),
                                 ("launch", "launch", ("--diagnostics", "full", "--clock", "lockstep")),
                                 ("default", "eval", ()),
                                 ("launch-default", "launch", ("--clock", "lockstep"))):
        ran = run_swarm(command, *SWAP, *extra, "--headless", "--out", tmp / name, cwd=tmp)
        assert ran.returncode == 0, ran.stderr
        out[name] = tmp / name
    return out


def test_the_default_is_a_summary_per_tick(runs):
    log = read_run_log(runs["default"])
    decisions = _decisions(runs["default"])
    assert [d["tick"] for d in decisions] == log.ticks.tolist()
    assert {d["level"] for d in decisions} == {"summary"} and "detail" not in decisions[0]
    assert all(len(d["violation"]) == 4 and None not in d["used"] for d in decisions)
    assert json.loads((runs["default"] / "setup.json").read_text())["diagnostics"] == "summary"


@pytest.mark.parametrize("name", ["eval", "launch"])
def test_deciding_again_from_the_logged_inputs_gives_the_logged_action(runs, name):
    run_dir = runs[name]
    log = read_run_log(run_dir)
    setting = setting_of(run_dir)
    decisions = _decisions(run_dir)
    assert [d["tick"] for d in decisions] == log.ticks.tolist()
    checked = 0
    for row, message in enumerate(decisions):
        assert message["view_tick"] == [message["tick"] - 1] * 4  # lockstep: every answer in time
        for agent, detail in enumerate(message["detail"]):
            assert np.array_equal(detail["action"], log.actions[row, agent])  # the world applied it
            if row % 7 == 0 or message["binding"][agent]:
                again = recompute(detail, setting, agent)
                assert np.array_equal(again.action, detail["action"]), (name, message["tick"], agent)
                assert np.array_equal(again.combined, detail["combined"])
                checked += 1
    assert checked > 20 and any(max(d["binding"]) > 0 for d in decisions)  # constraints did bind


def test_lockstep_logs_the_summaries_eval_logs_from_the_actions_alone(runs):
    """With the default diagnostics an agent sends no why message: each action carries its
    decision's summary record, and the log holds what eval's does."""
    summaries = _decisions(runs["launch-default"])
    assert summaries == _decisions(runs["default"]) and len(summaries) > 20
    assert any(max(d["binding"]) > 0 for d in summaries)


def test_lockstep_with_full_diagnostics_is_eval_and_logs_the_same_decisions(runs):
    eval_summary, net = (json.loads((runs[n] / "summary.json").read_text()) for n in ("eval", "launch"))
    np.testing.assert_allclose(net["final_states"], eval_summary["final_states"], rtol=0, atol=1e-9)
    for a, b in zip(_decisions(runs["eval"]), _decisions(runs["launch"])):
        assert a == b


def test_explain_prints_and_draws_a_decision(runs, tmp_path):
    png = tmp_path / "why.png"
    ran = run_swarm("explain", runs["eval"], "--agent", "1", "--at", "1.0", "-o", png, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    assert "agent 1, tick 21" in ran.stdout and "recomputed from these inputs: the same action" in ran.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = run_swarm("explain", runs["default"], "--agent", "1", "--at", "1.0", cwd=tmp_path)
    assert summary.returncode == 0 and "rerun with --diagnostics full" in summary.stdout


@pytest.mark.parametrize("args, status, message", [
    (("--agent", "9", "--at", "1"), 2, "agents 0 to 3"),
    (("--agent", "1", "--at", "999"), 2, "covers 0 to"),
    (("--agent", "1", "--at", "1", "-o", "x.jpg"), 2, "PNG"),
])
def test_explain_refuses_what_it_cannot_show(runs, tmp_path, args, status, message):
    ran = run_swarm("explain", runs["eval"], *args, cwd=tmp_path)
    assert ran.returncode == status and message in ran.stderr and "Traceback" not in ran.stderr


def test_explain_needs_full_records_to_draw(runs, tmp_path):
    ran = run_swarm("explain", runs["default"], "--agent", "1", "--at", "1", "-o", tmp_path / "x.png", cwd=tmp_path)
    assert ran.returncode == 1 and "--diagnostics full" in ran.stderr


def test_diagnostics_off_logs_no_decisions(tmp_path):
    ran = run_swarm("eval", *SWAP, "--diagnostics", "off", "--headless", "--out", tmp_path / "off", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    assert _decisions(tmp_path / "off") == []
    ran = run_swarm("explain", tmp_path / "off", "--agent", "1", "--at", "1", cwd=tmp_path)
    assert ran.returncode == 1 and "--diagnostics off" in ran.stderr


def test_with_obstacles_the_records_carry_their_lines_and_still_recompute(tmp_path):
    from cli_support import REPO

    out = tmp_path / "door"
    ran = run_swarm("eval", "--scenario", REPO / "scenarios" / "doorway.toml", "--diagnostics", "full",
                    "--max-time", "6", "--headless", "--out", out, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    setting = setting_of(out)
    decisions = _decisions(out)
    with_edges = 0
    for message in decisions[::10]:
        for agent, detail in enumerate(message["detail"]):
            assert len(detail["rows"]) == detail["obstacle_lines"] + len(detail["neighbours"])
            with_edges += detail["obstacle_lines"] > 0
            assert np.array_equal(recompute(detail, setting, agent).action, detail["action"])
    assert with_edges > 0


def test_a_mixed_fleet_recomputes_with_each_agents_own_model_and_radius(tmp_path):
    out = tmp_path / "mix"
    ran = run_swarm("eval", "--scenario", "swap", "--agents", "6", "--dynamics", "mix", "--radius", "0.2:0.3",
                    "--diagnostics", "full", "--headless", "--out", out, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    setting = setting_of(out)
    for message in _decisions(out)[::9]:
        for agent, detail in enumerate(message["detail"]):
            assert np.array_equal(recompute(detail, setting, agent).action, detail["action"])
    with open(out / LOG_FILE, "rb") as f:  # and the scene draws each agent its own size
        _, _, first = next(make_reader(f).iter_messages(topics=["/scene"]))
    radii = json.loads((out / "summary.json").read_text())["radii"]
    sizes = [e["cylinders"][0]["size"]["x"] for e in json.loads(first.data)["entities"]]
    np.testing.assert_allclose(sizes, 2 * np.array(radii), atol=1e-3)

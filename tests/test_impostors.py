"""Messages that end or change a run are believed only from the world's own session
(swarm.net.world_session, docs/protocol.md "Who speaks for the world"): a fake summary or
a fake world token changes nothing; an impostor answering the configuration is refused;
a run that ends with every agent gone says so and exits 1."""

from __future__ import annotations

import json

import msgpack
import numpy as np
import pytest

from cli_support import run_swarm
from runtime_support import free_port, launched, processes_with, zenoh_client
from swarm.net import world_session
from swarm.net.messages import SCHEMA_VERSION
from swarm.net.world_session import END_CHECK_PERIOD, END_GRACE, EndWatch, Impostor


def _config(run_id: str, session: str | None) -> bytes:
    return msgpack.packb({"v": SCHEMA_VERSION, "run_id": run_id, "agents": 3, "world_session": session})


def test_a_configuration_is_the_world_s_only_from_the_session_it_names():
    real, fake = _config("r", "aa"), _config("r", "aa")
    assert world_session.the_world([("aa", real)], "r") == ("aa", real)
    # a replayed copy of the world's reply from another session is nobody's
    assert world_session.the_world([("bb", fake)], "r") is None
    assert world_session.the_world([("aa", real), ("bb", fake), (None, real)], "r") == ("aa", real)
    assert world_session.the_world([("aa", _config("other", "aa"))], "r") is None
    assert world_session.the_world([("aa", b"\xc1garbage")], "r") is None
    with pytest.raises(Impostor, match="2 sessions answer as the world of run r"):
        world_session.the_world([("aa", real), ("bb", _config("r", "bb"))], "r")


def test_a_summary_ends_the_run_once_the_world_has_gone_and_a_forged_one_never():
    now, answers = [0.0], [True]
    end = EndWatch(None, "r", lambda: now[0], world_answers=lambda session, run: answers[0])
    assert end.check() is None
    assert end.summary_came({"run_id": "r", "final_states": "garbage"})
    assert end.check() == "waiting"  # the world still answers
    now[0] += END_CHECK_PERIOD / 2
    assert end.check() == "waiting"
    now[0] = END_GRACE + 1.0
    assert end.check() == "forged" and end.pending is None  # it outlived the summary
    assert end.summary_came({"run_id": "r", "ticks": 10})
    assert not end.summary_came({"run_id": "r", "ticks": 11})  # one waits already
    answers[0] = False  # the world withdrew its queryable after its summary
    now[0] += END_CHECK_PERIOD
    assert end.check() == "ended" and end.pending == {"run_id": "r", "ticks": 10}


def _summary(run_dir):
    return json.loads((run_dir / "summary.json").read_text())


def test_a_fake_summary_and_a_fake_world_token_change_nothing(tmp_path):
    """Into a live lockstep run: a fake world token (kept to the end) and summaries of the
    run, garbage and a faithful copy of a real one. The agents drive on and the run ends
    exactly as `swarm eval` ends it; the agents then end by themselves."""
    scenario = ("--scenario", "flower", "--agents", "6")
    ran = run_swarm("eval", *scenario, "--headless", "--out", tmp_path / "eval", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    ref = _summary(tmp_path / "eval")
    port = free_port()
    out = tmp_path / "spoofed"
    # --max-rate: the run lasts a few seconds, so the fakes land well inside it.
    with launched("launch", *scenario, "--clock", "lockstep", "--max-rate", "40", "--port", str(port),
                  "--headless", "--out", out, cwd=tmp_path) as (proc, lines), zenoh_client(port) as session:
        run_id = lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 5)["run_id"]
        token = session.liveliness().declare_token(f"swarm/{run_id}/alive/world")
        copy = {**ref, "v": SCHEMA_VERSION, "run_id": run_id, "stop_reason": "arrived"}
        for fake in ({"v": SCHEMA_VERSION, "run_id": run_id, "final_states": "garbage"}, copy):
            session.put(f"swarm/{run_id}/world/summary", msgpack.packb(fake))
        lines.wait_for(lambda m: m.get("type") == "metrics" and m["tick"] >= 40)
        session.put(f"swarm/{run_id}/world/summary", msgpack.packb(copy))
        end = lines.wait_for(lambda m: m.get("type") == "summary", timeout=120)
        assert proc.wait(timeout=30) == 0
        token.undeclare()
    net = _summary(out)
    assert net["ticks"] == ref["ticks"] and net["arrived"] == ref["arrived"] == 6
    np.testing.assert_allclose(net["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert net["arrival_times"] == ref["arrival_times"]
    assert end["deadline_misses"] == 0 and net["runtime"]["agents_died"] == 0
    for i in range(6):
        log = (out / "logs" / f"agent-{i}.log").read_text()
        assert "Traceback" not in log and "gone" not in log, log
    assert not processes_with(str(out))


def test_an_agent_refuses_a_run_whose_configuration_two_sessions_answer(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with launched("router", "--listen", endpoint, cwd=tmp_path), \
            launched("world", "--scenario", "swap", "--agents", "2", "--clock", "lockstep", "--run", "twins",
                     "--out", tmp_path / "twins", "--connect", endpoint, "--headless", cwd=tmp_path) as (_, lines), \
            zenoh_client(port) as session:
        lines.wait_for(lambda m: m.get("type") == "metrics")
        zid = str(session.zid())
        impostor = session.declare_queryable(
            "swarm/twins/config", lambda q: q.reply(q.key_expr, _config("twins", zid)))
        ran = run_swarm("agent", "--id", "0", "--run", "twins", "--connect", endpoint, "--wait", "5",
                        cwd=tmp_path, timeout=60)
        impostor.undeclare()
    assert ran.returncode == 1, ran.stderr
    assert "2 sessions answer as the world of run twins" in ran.stderr and "--secure" in ran.stderr
    assert "Traceback" not in ran.stderr


def test_a_run_that_ends_with_every_agent_gone_says_so_and_exits_1(tmp_path):
    faults = tmp_path / "faults.toml"
    faults.write_text("[[fault]]\nat = 0.5\nkill = [0, 1, 2]\n")
    out = tmp_path / "gone"
    ran = run_swarm("launch", "--scenario", "swap", "--agents", "3", "--clock", "lockstep", "--max-rate", "40", "--max-time", "3",
                    "--faults", faults, "--headless", "--out", out, cwd=tmp_path, timeout=120)
    assert ran.returncode == 1, ran.stderr
    assert "the run ended with every agent gone (3 of 3)" in ran.stderr
    summary = json.loads(ran.stdout.strip().splitlines()[-1])  # the summary is still shown
    assert summary["type"] == "summary"
    assert summary["runtime"]["agents_died"] == 3 and summary["runtime"]["agents_gone_at_end"] == 3
    assert "Traceback" not in ran.stderr
    assert not processes_with(str(out))

"""trajectory.mcap: what the writer puts in, what the reader gets back, and that a log
whose writer died (or was cut at any byte) still reads up to where it ends."""

from __future__ import annotations

import json
import shutil
import signal

import numpy as np
import pytest
from mcap.reader import make_reader

from cli_support import read_line, run_swarm, started_swarm
from swarm.rundir import SUMMARY_FILE
from swarm.runlog import (
    LOG_FILE, MESSAGE_ENCODING, SCHEMA_ENCODING, SCHEMAS, STATUS_NAMES, TOPIC_ACTIONS,
    TOPIC_EVENTS, TOPIC_SCENARIO, TOPIC_STATES, FlushPolicy, RunLogWriter, read_run_log,
)

N, T, DT = 3, 50, 0.05


def scenario_message(n=N):
    return {"run_id": "test", "scenario": "swap", "method": "orca", "agents": n, "seed": 0,
            "dt": DT, "radius": 0.25, "max_time": 10.0,
            "starts": [[float(i), 0.0, 0.0, 0.0] for i in range(n)],
            "goals": [[float(i), 5.0] for i in range(n)], "params": {}}


def fake_ticks(n=N, t=T):
    """Hand-made per-tick arrays: agent i moves up at i/10 m per tick."""
    rng = np.random.default_rng(1)
    for k in range(1, t + 1):
        states = np.array([[i, 0.1 * i * k, np.pi / 2, 1.0] for i in range(n)], dtype=float)
        velocities = np.column_stack([np.zeros(n), np.full(n, 2.0)])
        actions = rng.uniform(-1, 1, size=(n, 2))
        events = [{"kind": "arrival", "agents": [k % n], "value": k * DT}] if k % 10 == 0 else []
        yield k, k * DT, states, velocities, actions, 0.5 * actions, np.full(n, k % 6), events


def write_log(path, ticks, flush=FlushPolicy(), close=True):
    writer = RunLogWriter(path, scenario_message(), flush)
    for tick in ticks:
        writer.write_tick(*tick)
    if close:
        writer.close()
    return writer


def test_round_trip_of_hand_made_ticks(tmp_path):
    path = tmp_path / LOG_FILE
    ticks = list(fake_ticks())
    write_log(path, ticks)
    log = read_run_log(path)
    assert log.complete
    assert log.ticks.tolist() == list(range(1, T + 1))
    assert np.allclose(log.times, DT * log.ticks)
    assert np.array_equal(log.states, np.array([t[2] for t in ticks]))
    assert np.array_equal(log.velocities, np.array([t[3] for t in ticks]))
    assert np.array_equal(log.actions, np.array([t[4] for t in ticks]))
    assert np.array_equal(log.combined, np.array([t[5] for t in ticks]))
    assert np.array_equal(log.status, np.array([t[6] for t in ticks]))
    assert [(e["tick"], e["agents"]) for e in log.events] == [(k, [k % N]) for k in (10, 20, 30, 40, 50)]
    assert log.agents == N and log.radius == 0.25 and log.goals.shape == (N, 2)


def test_backing_flags_round_trip_and_default_to_none_backing(tmp_path):
    path = tmp_path / LOG_FILE
    ticks = [(*t, np.arange(N) == t[0] % N) for t in fake_ticks(t=6)]
    write_log(path, ticks)
    log = read_run_log(path)
    assert np.array_equal(log.backing, np.array([np.arange(N) == k % N for k in range(1, 7)]))
    plain = tmp_path / "plain.mcap"
    write_log(plain, fake_ticks(t=3))  # no backing given: nobody backed off
    assert not read_run_log(plain).backing.any()


def test_non_finite_numbers_are_logged_as_null(tmp_path):
    path = tmp_path / LOG_FILE
    k, t, states, velocities, actions, combined, status, _ = next(fake_ticks())
    states[1, 3] = np.nan
    write_log(path, [(k, t, states, velocities, actions, combined, status, [])])
    log = read_run_log(path)
    assert np.isnan(log.states[0, 1, 3]) and np.isfinite(log.states[0, 0]).all()


def test_status_names_follow_rlorca():
    from rlorca.safety import Status

    assert STATUS_NAMES == tuple(s.name.lower() for s in sorted(Status))


@pytest.fixture(scope="module")
def eval_run(tmp_path_factory):
    """One finished ``swarm eval`` run with events (swap of 3 with rl-orca would need a
    policy; orca on a small circle arrives)."""
    tmp = tmp_path_factory.mktemp("eval")
    out = tmp / "run"
    result = run_swarm("eval", "--scenario", "circle", "--agents", "6", "--method", "orca",
                       "--max-time", "12", "--out", out, cwd=tmp)
    assert result.returncode == 0, result.stderr
    return out


def test_eval_log_opens_with_make_reader_with_its_channels_and_schemas(eval_run):
    summary = json.loads((eval_run / SUMMARY_FILE).read_text())
    with open(eval_run / LOG_FILE, "rb") as f:
        reader = make_reader(f)
        info = reader.get_summary()
        channels = {c.topic: c for c in info.channels.values()}
        assert set(SCHEMAS) == set(channels) == {TOPIC_STATES, TOPIC_ACTIONS, TOPIC_EVENTS,
                                                 TOPIC_SCENARIO, "/scene", "/log", "/metrics", "/decisions"}
        for topic, channel in channels.items():
            schema = info.schemas[channel.schema_id]
            assert channel.message_encoding == MESSAGE_ENCODING
            assert schema.encoding == SCHEMA_ENCODING
            assert json.loads(schema.data) == SCHEMAS[topic]
        counts = {info.channels[cid].topic: n
                  for cid, n in info.statistics.channel_message_counts.items()}
        assert counts[TOPIC_STATES] == counts[TOPIC_ACTIONS] == summary["ticks"]
        assert counts[TOPIC_SCENARIO] == 1
        times = {}
        messages = []
        for _, channel, message in reader.iter_messages():
            times.setdefault(channel.topic, []).append(message.log_time)
            messages.append((channel.topic, json.loads(message.data)))
    assert times[TOPIC_STATES][0] == 50_000_000  # first tick ends at 0.05 s simulated, in ns
    assert times[TOPIC_STATES][-1] == round(summary["sim_time"] * 1e9)
    arrivals = [m for topic, m in messages if topic == TOPIC_EVENTS and m["kind"] == "arrival"]
    assert len(arrivals) == summary["arrived"] > 0
    contacts = [m for topic, m in messages if topic == TOPIC_EVENTS and m["kind"] == "contact"]
    assert len(contacts) == summary["collisions"]
    for topic, message in messages:  # each message has its schema's fields, arrays per agent
        assert set(SCHEMAS[topic]["required"]) <= set(message) <= set(SCHEMAS[topic]["properties"])
        if topic in (TOPIC_STATES, TOPIC_ACTIONS):
            assert {len(v) for v in message.values() if isinstance(v, list)} == {6}


def test_eval_log_messages_validate_against_their_schemas(eval_run):
    jsonschema = pytest.importorskip("jsonschema")
    for schema in SCHEMAS.values():
        jsonschema.Draft202012Validator.check_schema(schema)
    with open(eval_run / LOG_FILE, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages():
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))


def test_eval_log_agrees_with_the_summary(eval_run):
    summary = json.loads((eval_run / SUMMARY_FILE).read_text())
    log = read_run_log(eval_run)
    assert log.complete and len(log.ticks) == summary["ticks"]
    assert np.allclose(log.states[-1], summary["final_states"], atol=1e-6)
    assert log.scenario["agents"] == summary["agents"] == 6


def test_a_log_whose_writer_never_finished_reads_up_to_its_last_flush(tmp_path):
    path = tmp_path / LOG_FILE
    ticks = list(fake_ticks(t=45))
    writer = write_log(path, ticks, FlushPolicy(flush_interval=0.5), close=False)
    crashed = tmp_path / "crashed.mcap"
    shutil.copyfile(path, crashed)  # what a SIGKILL would leave: no index, no footer
    writer.close()
    log = read_run_log(crashed)
    assert not log.complete
    assert log.ticks.tolist() == list(range(1, 41))  # flushed every 0.5 s = 10 ticks
    assert np.array_equal(log.states, np.array([t[2] for t in ticks[:40]]))


def test_a_log_cut_at_any_byte_reads_a_prefix(tmp_path):
    path = tmp_path / LOG_FILE
    ticks = list(fake_ticks(t=60))
    write_log(path, ticks, FlushPolicy(flush_interval=0.25))
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    seen = []
    for size in np.linspace(len(data) // 5, len(data) - 1, 23).astype(int):
        cut.write_bytes(data[:size])
        log = read_run_log(cut)
        assert not log.complete
        n = len(log.ticks)
        assert log.ticks.tolist() == list(range(1, n + 1))
        assert np.array_equal(log.states, np.array([t[2] for t in ticks[:n]]).reshape(n, N, 4))
        seen.append(n)
    assert seen == sorted(seen) and seen[-1] >= 55


def test_a_file_without_a_scenario_is_rejected(tmp_path):
    path = tmp_path / LOG_FILE
    path.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(ValueError, match="/scenario"):
        read_run_log(path)


def test_a_run_killed_with_sigkill_leaves_a_readable_log(tmp_path):
    out = tmp_path / "run"
    with started_swarm("eval", "--scenario", "circle", "--method", "orca", "--max-time", "900",
                       "--headless", "--out", out, cwd=tmp_path) as proc:
        for _ in range(3):  # three simulated seconds written and flushed
            assert json.loads(read_line(proc))["type"] == "metrics"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / SUMMARY_FILE).exists()
    log = read_run_log(out)
    assert not log.complete
    assert len(log.ticks) >= 60 and log.ticks.tolist() == list(range(1, len(log.ticks) + 1))
    assert log.states.shape == (len(log.ticks), 42, 4) and np.isfinite(log.states).all()


def test_every_summary_field_and_log_field_is_documented(eval_run):
    from cli_support import REPO

    doc = (REPO / "docs" / "run-directory.md").read_text()
    summary = json.loads((eval_run / SUMMARY_FILE).read_text())
    fields = set(summary) | {k for schema in SCHEMAS.values() for k in schema["properties"]}
    fields |= {schema["title"] for schema in SCHEMAS.values()} | set(SCHEMAS)
    assert sorted(f for f in fields if f"`{f}`" not in doc) == []

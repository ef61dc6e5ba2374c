"""Foxglove: the scene, log and metrics messages (swarm.viewer.scene), the /scene channel of
trajectory.mcap read back with the mcap package (whole and truncated), and a real
WebSocket client attached to a live lockstep ``swarm launch --foxglove``."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from cli_support import REPO, run_swarm, started_swarm
from runtime_support import free_port, processes_with
from swarm.conditions import CONDITIONS, Flag, agent_flags, condition_of
from swarm.runlog import LOG_FILE, read_run_log
from swarm.viewer.live import Address, foxglove_address
from swarm.viewer.scene import (
    COLOURS, LOG_SCHEMA, METRICS_SCHEMA, SCENE_SCHEMA, SceneBuilder, Trails, log_message,
    metrics_message,
)

jsonschema = pytest.importorskip("jsonschema")


# -- the messages ---------------------------------------------------------------------------
def _scene(n=3, **kwargs):
    goals = np.array([[float(i), 10.0] for i in range(n)])
    return SceneBuilder(goals, **kwargs)


def _states(n=3, t=0.0):
    return np.array([[float(i), t, np.pi / 2, 0.5] for i in range(n)])


def test_a_scene_has_one_entity_per_agent_at_its_place_and_heading():
    builder = _scene(3, radii=[0.2, 0.3, 0.4])
    update = json.loads(builder.update(1, 0.05, _states()))
    jsonschema.validate(update, SCENE_SCHEMA)
    assert [e["id"] for e in update["entities"]] == ["agent-0", "agent-1", "agent-2"]
    for i, entity in enumerate(update["entities"]):
        body, goal = entity["cylinders"]
        assert body["pose"]["position"]["x"] == i and body["pose"]["position"]["y"] == 0
        assert body["size"]["x"] == body["size"]["y"] == pytest.approx(2 * [0.2, 0.3, 0.4][i])
        assert goal["pose"]["position"]["x"] == i and goal["pose"]["position"]["y"] == 10
        q = entity["arrows"][0]["pose"]["orientation"]  # heading pi/2: a quarter turn about z
        assert (q["z"], q["w"]) == pytest.approx((np.sqrt(0.5), np.sqrt(0.5)), abs=1e-5)
        assert entity["timestamp"] == {"sec": 0, "nsec": 50_000_000}
        assert entity["texts"][0]["text"] == str(i)


def test_conditions_pick_the_most_urgent_and_colour_the_footprint():
    assert condition_of(0) == "driving"
    assert condition_of(Flag.ARRIVED) == "arrived"
    assert condition_of(Flag.ARRIVED | Flag.CONTACT) == "in contact"
    assert condition_of(Flag.BACKING | Flag.BRAKING) == "braking"
    assert condition_of(Flag.DEAD | Flag.BRAKING) == "dead"
    flags = agent_flags(6, arrived=np.array([1, 0, 0, 0, 0, 0], bool),
                        backing=np.array([0, 1, 0, 0, 0, 0], bool),
                        braking=np.array([0, 0, 1, 0, 0, 0], bool),
                        dead=np.array([0, 0, 0, 1, 0, 0], bool), contacts=[(4, 5)])
    update = json.loads(_scene(6).update(1, 0.05, _states(6), flags, np.zeros(6, int)))
    seen = []
    for entity in update["entities"]:
        meta = {m["key"]: m["value"] for m in entity["metadata"]}
        colour = entity["cylinders"][0]["color"]
        assert (colour["r"], colour["g"], colour["b"]) == pytest.approx(COLOURS[meta["condition"]], abs=1e-3)
        seen.append(meta["condition"])
    assert seen == ["arrived", "backing off", "braking", "dead", "in contact", "in contact"]
    assert set(COLOURS) == set(CONDITIONS)


def test_a_trail_keeps_the_sampled_ticks_whenever_a_viewer_joined():
    full, late = Trails(2, length=3, every=5), Trails(2, length=3, every=5)
    for tick in range(1, 41):
        positions = np.array([[tick, 0.0], [0.0, tick]], dtype=float)
        full.add(tick, positions)
        if tick >= 12:
            late.add(tick, positions)
    assert full.points()[:, 0, 0].tolist() == [30, 35, 40]
    assert np.array_equal(full.points(), late.points())


def test_the_trail_ends_at_the_agent():
    builder = _scene(1)
    for tick in range(1, 12):
        update = json.loads(builder.update(tick, tick * 0.05, _states(1, t=float(tick))))
    points = update["entities"][0]["lines"][0]["points"]
    assert [p["y"] for p in points] == [5.0, 10.0, 11.0]  # ticks 5 and 10, then now


def test_obstacles_are_drawn_as_closed_lines_and_a_vehicle_without_a_position_is_not():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    states = _states(2)
    states[1, 0] = np.nan
    update = json.loads(_scene(2, obstacles=[square]).update(1, 0.05, states))
    jsonschema.validate(update, SCENE_SCHEMA)
    assert [e["id"] for e in update["entities"]] == ["agent-0", "obstacles"]
    line = update["entities"][1]["lines"][0]
    assert line["type"] == 1 and [[p["x"], p["y"]] for p in line["points"]] == square.tolist()


def test_events_become_log_lines_and_snapshots_plottable_numbers():
    line = log_message({"kind": "contact", "agents": [3, 7], "value": -0.012}, 2.5)
    jsonschema.validate(line, LOG_SCHEMA)
    assert line["message"] == "contact: agents 3 and 7 touch (clearance -0.012 m)"
    assert line["level"] == 3 and line["timestamp"] == {"sec": 2, "nsec": 500_000_000}
    died = log_message({"kind": "agent_died", "agents": [2], "value": None, "detail": "gone"}, 1.0)
    assert died["level"] == 4 and died["message"] == "agent died: agent 2: gone"
    numbers = metrics_message({"tick": 40, "sim_time": 2.0, "arrived": 1, "collisions": 0,
                               "latency_ms": {"p50": 3.5, "p99": 9.0}, "min_clearance": 0.1})
    jsonschema.validate(numbers, METRICS_SCHEMA)
    assert numbers["latency_p99_ms"] == 9.0 and numbers["deadline_misses"] is None


def _as_sdk(kind, value):
    """``value`` (Foxglove's JSON encoding) built as the SDK's message type ``kind``: any
    field name or type that Foxglove's schema lacks fails here."""
    messages = pytest.importorskip("foxglove.messages")
    nested = {
        "timestamp": "Timestamp", "lifetime": "Duration", "metadata": "KeyValuePair",
        "arrows": "ArrowPrimitive", "cubes": "CubePrimitive", "spheres": "SpherePrimitive",
        "cylinders": "CylinderPrimitive", "lines": "LinePrimitive", "texts": "TextPrimitive",
        "triangles": "TriangleListPrimitive", "models": "ModelPrimitive", "pose": "Pose",
        "position": "Vector3", "orientation": "Quaternion", "size": "Vector3", "scale": "Vector3",
        "color": "Color", "colors": "Color", "points": "Point3", "entities": "SceneEntity",
        "deletions": "SceneEntityDeletion",
    }
    enums = {("LinePrimitive", "type"): "LinePrimitiveLineType", ("Log", "level"): "LogLevel"}
    kwargs = {}
    for key, item in value.items():
        if (kind, key) in enums:
            enum = getattr(messages, enums[kind, key])
            item = next(getattr(enum, name) for name in dir(enum)
                        if not name.startswith("_") and getattr(getattr(enum, name), "value", None) == item)
        elif key in nested and isinstance(item, list):
            item = [_as_sdk(nested[key], v) for v in item]
        elif key in nested:
            item = _as_sdk(nested[key], item)
        kwargs[key] = item
    if kind in ("Timestamp", "Duration"):
        return getattr(messages, kind)(kwargs["sec"], kwargs["nsec"])
    return getattr(messages, kind)(**kwargs)


def test_the_messages_are_foxgloves_own_types():
    square = np.array([[0, 0], [1, 0], [1, 1]], dtype=float)
    flags = agent_flags(2, arrived=np.array([True, False]))
    update = json.loads(_scene(2, obstacles=[square]).update(1, 0.05, _states(2), flags, np.array([4, 1])))
    assert len(_as_sdk("SceneUpdate", update).encode()) > 0
    assert len(_as_sdk("Log", log_message({"kind": "arrival", "agents": [1], "value": 3.0}, 3.0)).encode())


def test_foxglove_addresses():
    assert foxglove_address("8765") == Address("127.0.0.1", 8765)
    assert foxglove_address("0.0.0.0:9000") == Address("0.0.0.0", 9000)
    assert foxglove_address("[::1]:0") == Address("::1", 0)
    for bad in ("", "x", "70000", ":80", "host:"):
        with pytest.raises(Exception, match=r"\[HOST:\]PORT"):
            foxglove_address(bad)


def test_a_bad_foxglove_address_exits_2(tmp_path):
    ran = run_swarm("launch", "--scenario", "swap", "--foxglove", "nope", cwd=tmp_path)
    assert ran.returncode == 2 and "--foxglove" in ran.stderr and "Traceback" not in ran.stderr


def test_swarm_without_foxglove_never_imports_the_sdk():
    probe = ("import sys, swarm.cli, swarm.runlog, swarm.runtime.observer, swarm.viewer.live\n"
             "import swarm.commands.launch, swarm.commands.watch, swarm.evaluation\n"
             "swarm.cli.build_parser().parse_args(['watch', '--foxglove', '8765'])\n"
             "print('foxglove' in sys.modules)")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


# -- the log --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def eval_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fox")
    out = tmp / "run"
    ran = run_swarm("eval", "--scenario", "circle", "--agents", "6", "--method", "orca",
                    "--max-time", "12", "--out", out, cwd=tmp)
    assert ran.returncode == 0, ran.stderr
    return out


def _scene_messages(f):
    reader = make_reader(f)
    summary = reader.get_summary()
    scene = [c for c in summary.channels.values() if c.topic == "/scene"]
    assert len(scene) == 1
    schema = summary.schemas[scene[0].schema_id]
    assert (schema.name, schema.encoding, scene[0].message_encoding) == (
        "foxglove.SceneUpdate", "jsonschema", "json")
    assert json.loads(schema.data) == SCENE_SCHEMA
    return [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=["/scene"])]


def test_the_log_has_one_scene_update_per_tick(eval_run):
    summary = json.loads((eval_run / "summary.json").read_text())
    log = read_run_log(eval_run)
    with open(eval_run / LOG_FILE, "rb") as f:
        scenes = _scene_messages(f)
    assert len(scenes) == summary["ticks"] == len(log.ticks)
    arrived = set()
    for (log_time, update), tick, states in zip(scenes, log.ticks, log.states):
        assert log_time == round(tick * 0.05 * 1e9)
        assert len(update["entities"]) == 6
        xy = [(e["cylinders"][0]["pose"]["position"]["x"], e["cylinders"][0]["pose"]["position"]["y"])
              for e in update["entities"]]
        np.testing.assert_allclose(xy, states[:, :2], atol=6e-4)
        arrived |= {i for i, e in enumerate(update["entities"])
                    if {m["key"]: m["value"] for m in e["metadata"]}["condition"] == "arrived"}
    assert len(arrived) == summary["arrived"] > 0
    jsonschema.validate(scenes[-1][1], SCENE_SCHEMA)


def test_a_truncated_log_still_gives_its_scenes_record_by_record(eval_run, tmp_path):
    data = (eval_run / LOG_FILE).read_bytes()
    cut = data[: len(data) * 2 // 3]
    with pytest.raises(Exception):
        make_reader(io.BytesIO(cut)).get_summary().channels  # no index, no footer
    topics, scenes = {}, []
    records = StreamReader(io.BytesIO(cut)).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except Exception:  # noqa: BLE001 - the cut lands inside a record
            break
        if type(record).__name__ == "Channel":
            topics[record.id] = record.topic
        elif type(record).__name__ == "Message" and topics.get(record.channel_id) == "/scene":
            scenes.append(json.loads(record.data))
    log = read_run_log(_copy(cut, tmp_path))
    assert not log.complete and len(scenes) >= len(log.ticks) > 10
    assert all(len(s["entities"]) == 6 for s in scenes)


def _copy(data, tmp_path):
    path = tmp_path / LOG_FILE
    path.write_bytes(data)
    return path


# -- live -----------------------------------------------------------------------------------
def _follow(port, proc):
    """Attach a Foxglove WebSocket client to ``port`` (retrying while the server starts),
    subscribe to every channel, and collect the messages until the server goes away."""
    import struct

    from websockets.exceptions import ConnectionClosed, InvalidHandshake
    from websockets.sync.client import connect

    for _ in range(600):
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                         max_size=None, open_timeout=5)
            break
        except (OSError, InvalidHandshake, TimeoutError):
            assert proc.poll() is None, proc.stderr.read()
            import time

            time.sleep(0.1)
    else:
        pytest.fail("the Foxglove server never accepted a connection")
    text, channels, received = [], {}, []
    with ws:
        try:
            for frame in ws:
                if isinstance(frame, str):
                    message = json.loads(frame)
                    text.append(message["op"])
                    if message["op"] == "advertise":
                        channels.update({c["id"]: c for c in message["channels"]})
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in message["channels"]]}))
                    continue
                assert frame[0] == 1  # message data: opcode, subscription id, log time, payload
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                received.append((channels[subscription], log_time, json.loads(frame[13:])))
        except ConnectionClosed:
            pass
    return text, received


def test_a_live_lockstep_launch_serves_its_scene_to_a_foxglove_client(tmp_path):
    websockets = pytest.importorskip("websockets")
    pytest.importorskip("foxglove")
    del websockets
    scenario = ("--scenario", "swap", "--agents", "4", "--max-time", "12")
    eval_dir, launch_dir = tmp_path / "eval", tmp_path / "launch"
    ran = run_swarm("eval", *scenario, "--headless", "--out", eval_dir, cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    port = free_port()
    # 20 ticks a second: long enough for the client to attach (the run lasts some 3 s),
    # still exact.
    with started_swarm("launch", *scenario, "--clock", "lockstep", "--max-rate", "20", "--headless",
                       "--foxglove", f"127.0.0.1:{port}", "--out", launch_dir, cwd=tmp_path) as proc:
        text, received = _follow(port, proc)
        assert proc.wait(timeout=120) == 0, proc.stderr.read()
    assert text[:2] == ["serverInfo", "advertise"]
    schemas = {c["topic"]: (c["schemaName"], c["encoding"]) for c, _, _ in received}
    assert schemas == {"/scene": ("foxglove.SceneUpdate", "json"), "/metrics": ("swarm.Metrics", "json"),
                       "/log": ("foxglove.Log", "json")}
    # One scene per tick, in step with the world: tick k at k dt, each agent where the log has it.
    ref, net = (json.loads((d / "summary.json").read_text()) for d in (eval_dir, launch_dir))
    log = read_run_log(launch_dir)
    scenes = [(t, m) for c, t, m in received if c["topic"] == "/scene"]
    ticks = [round(t / 50_000_000) for t, _ in scenes]
    assert ticks == list(range(ticks[0], net["ticks"] + 1)) and len(ticks) > 20
    for tick, (_, update) in zip(ticks, scenes):
        jsonschema.validate(update, SCENE_SCHEMA)
        assert [e["id"] for e in update["entities"]] == [f"agent-{i}" for i in range(4)]
        xy = [(e["cylinders"][0]["pose"]["position"]["x"], e["cylinders"][0]["pose"]["position"]["y"])
              for e in update["entities"]]
        np.testing.assert_allclose(xy, log.states[tick - 1, :, :2], atol=6e-4)
    arrivals = [m for c, _, m in received if c["topic"] == "/log" and m["name"] == "swarm.arrival"]
    assert len(arrivals) == net["arrived"]
    # The viewer changes nothing: lockstep with it attached is eval to the bit.
    assert net["ticks"] == ref["ticks"] and net["deadline_misses"] == 0
    np.testing.assert_allclose(net["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert net["collisions"] == ref["collisions"] and net["arrived"] == ref["arrived"]
    assert not processes_with(str(launch_dir))


def test_the_foxglove_port_taken_is_a_clear_error(tmp_path):
    import socket

    pytest.importorskip("foxglove")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        ran = run_swarm("watch", "--foxglove", str(port), "--connect-wait", "1", cwd=tmp_path)
    assert ran.returncode == 1 and f"--foxglove 127.0.0.1:{port}: cannot serve there" in ran.stderr
    assert "Traceback" not in ran.stderr


def test_the_layout_shows_channels_and_fields_the_log_has():
    from swarm.runlog import SCHEMAS

    layout = json.loads((REPO / "docs" / "foxglove-layout.json").read_text())
    panels = set(layout["configById"])

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    for panel, config in layout["configById"].items():
        if panel.startswith("3D!"):
            assert set(config["topics"]) == {"/scene"}
        elif panel.startswith("Plot!"):
            for path in config["paths"]:
                topic, field = path["value"].split(".", 1)
                assert field in SCHEMAS[topic]["properties"], path["value"]
        else:
            assert panel.startswith("RosOut!") and config["topicToRender"] == "/log"

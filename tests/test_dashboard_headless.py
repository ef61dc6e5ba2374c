"""The headless twin of the dashboard: JSON lines paced by a fake clock, the per-agent
arrays left out unless asked, valid JSON whatever the numbers, a flush per line."""

from __future__ import annotations

import io
import json

from swarm.dashboard import JsonLines
from swarm.net.messages import SCHEMA_VERSION

SNAPSHOT = {
    "v": SCHEMA_VERSION, "type": "metrics", "run_id": "r1", "scenario": "swap", "method": "orca",
    "agents": 2, "tick": 10, "sim_time": 0.5, "collisions": 0, "min_clearance": None,
    "latency_ms": {"p50": 1.5, "p99": None}, "stop_reason": None,
    "agent_table": {"x": [0.0, 1.0], "status": ["driving", "driving"]},
    "events": [{"tick": 3, "time": 0.15, "kind": "agent_joined", "agents": [1], "value": None,
                "detail": None}],
}


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class CountingStream(io.StringIO):
    def __init__(self) -> None:
        super().__init__()
        self.flushes = 0

    def flush(self) -> None:
        self.flushes += 1
        super().flush()


def lines_of(stream: io.StringIO) -> list[dict]:
    return [json.loads(line) for line in stream.getvalue().splitlines()]


def test_at_most_one_metrics_line_per_interval_but_always_the_last():
    clock = FakeClock()
    stream = io.StringIO()
    lines = JsonLines(stream, clock=clock, interval=1.0)
    wrote = []
    for tick, now in enumerate([0.0, 0.5, 0.99, 1.0, 1.2, 2.5, 2.6]):
        clock.now = now
        wrote.append(lines.update(dict(SNAPSHOT, tick=tick)))
    clock.now = 2.7
    wrote.append(lines.update(dict(SNAPSHOT, tick=7, stop_reason="arrived")))
    assert wrote == [True, False, False, True, False, True, False, True]
    assert [(line["type"], line["tick"]) for line in lines_of(stream)] == [
        ("metrics", 0), ("metrics", 3), ("metrics", 5), ("metrics", 7)]


def test_scalars_in_per_agent_arrays_out_unless_asked():
    stream = io.StringIO()
    JsonLines(stream, clock=FakeClock()).update(SNAPSHOT)
    (line,) = lines_of(stream)
    assert line == {"type": "metrics", "v": SCHEMA_VERSION, "run_id": "r1", "scenario": "swap",
                    "method": "orca", "agents": 2, "tick": 10, "sim_time": 0.5, "collisions": 0,
                    "min_clearance": None, "latency_ms": {"p50": 1.5, "p99": None},
                    "stop_reason": None}
    assert next(iter(line)) == "type"
    stream = io.StringIO()
    JsonLines(stream, clock=FakeClock(), full=True).update(SNAPSHOT)
    (line,) = lines_of(stream)
    assert line["agent_table"] == SNAPSHOT["agent_table"] and line["events"] == SNAPSHOT["events"]


def test_non_finite_numbers_are_null_so_every_line_is_json():
    stream = io.StringIO()
    JsonLines(stream, clock=FakeClock()).update(dict(SNAPSHOT, min_clearance=float("inf"),
                                                     real_time_factor=float("nan")))
    text = stream.getvalue()
    assert "Infinity" not in text and "NaN" not in text
    (line,) = lines_of(stream)
    assert line["min_clearance"] is None and line["real_time_factor"] is None


def test_summary_line_and_a_flush_after_every_line():
    stream = CountingStream()
    lines = JsonLines(stream, clock=FakeClock())
    lines.update(SNAPSHOT)
    lines.summary({"scenario": "swap", "arrived": 2, "agents": 2, "stop_reason": "arrived"})
    assert lines_of(stream)[-1] == {"type": "summary", "scenario": "swap", "arrived": 2,
                                    "agents": 2, "stop_reason": "arrived"}
    assert stream.flushes == 2

"""The live dashboard redraws at most every ``interval`` of its injected clock, draws the
run's last snapshot at once, and measures the snapshot's age on that same clock."""

from __future__ import annotations

import io

from rich.console import Console

from swarm.dashboard import Dashboard

SNAPSHOT = {
    "run_id": "20261213-041500-swap-orca-s0", "scenario": "swap", "method": "orca",
    "clock": "realtime", "agents": 2, "tick": 40, "sim_time": 2.0, "max_time": 40.0,
    "live": 2, "arrived": 0, "braking": 0, "dead": 0, "stuck": 0, "collisions": 0,
    "in_contact": 0, "stop_reason": None,
}


class FakeClock:
    def __init__(self, now: float = 100.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def terminal() -> Console:
    return Console(width=100, color_system=None, force_terminal=True, file=io.StringIO())


def test_redraws_at_most_every_interval_of_its_clock():
    clock = FakeClock()
    with Dashboard(terminal(), clock=clock, interval=0.25) as dashboard:
        drawn = []
        for now, call in [(100.0, "update"), (100.1, "update"), (100.2, "refresh"),
                          (100.25, "refresh"), (100.3, "update"), (100.4, "force"),
                          (100.45, "update"), (100.65, "update")]:
            clock.now = now
            if call == "update":
                drawn.append(dashboard.update(dict(SNAPSHOT, sim_time=now - 98.0)))
            else:
                drawn.append(dashboard.refresh(force=call == "force"))
    assert drawn == [True, False, False, True, False, True, False, True]


def test_the_last_snapshot_is_drawn_at_once_and_stays():
    clock = FakeClock()
    console = terminal()
    with Dashboard(console, clock=clock, interval=1.0) as dashboard:
        assert dashboard.update(SNAPSHOT)
        clock.now += 0.1
        assert dashboard.update(dict(SNAPSHOT, stop_reason="arrived"))
    assert "finished: arrived" in console.file.getvalue()
    assert not dashboard.refresh(force=True), "closed: no more redraws"


def test_waiting_screen_until_the_first_snapshot():
    console = terminal()
    with Dashboard(console, clock=FakeClock()):
        pass
    assert "waiting for the run ..." in console.file.getvalue()


def test_the_age_of_the_snapshot_counts_on_the_injected_clock():
    clock = FakeClock()
    console = terminal()
    with Dashboard(console, clock=clock, interval=0.25) as dashboard:
        dashboard.update(dict(SNAPSHOT, received_at=clock()))
        clock.now += 3.0
        assert dashboard.refresh()
        assert "last update 3.0 s ago (stale)" in console.file.getvalue()


def test_width_follows_the_console_unless_given():
    console = Console(width=70, color_system=None, record=True, file=io.StringIO())
    with Dashboard(console, clock=FakeClock()) as dashboard:
        dashboard.update(SNAPSHOT)
    assert max(len(line) for line in console.export_text().splitlines()) == 70
    console = Console(width=120, color_system=None, record=True, file=io.StringIO())
    with Dashboard(console, clock=FakeClock(), width=90) as dashboard:
        dashboard.update(SNAPSHOT)
    assert max(len(line) for line in console.export_text().splitlines()) == 90

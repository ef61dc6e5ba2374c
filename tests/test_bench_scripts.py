"""The benchmark scripts run, on a tiny size (their figures live in docs/benchmarks.md;
nothing here is timed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_script(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / argv[0]), *argv[1:]], capture_output=True,
                          text=True, cwd=ROOT, timeout=300, check=False)


def test_the_simulator_benchmark_runs_beside_rvo2_on_a_tiny_crowd():
    ran = run_script("bench_simulator.py", "--agents", "5", "--ticks", "3", "--warmup", "1", "--no-write")
    assert ran.returncode == 0, ran.stderr
    row = next(line for line in ran.stdout.splitlines() if line.startswith("| 5 |"))
    assert len(row.split("|")) == 17  # agents, parked, our times, RVO2's, the ratios, the QP shares, real time
    assert "Targets:" in ran.stdout
    assert "(ticks 1 to 4)" in ran.stdout


def test_the_simulator_benchmark_times_a_late_window_with_agents_parked():
    """A later window (here ticks 200 to 202 of 3 agents, all of them home by then): the
    parked column counts them."""
    ran = run_script("bench_simulator.py", "--agents", "3", "--ticks", "2", "--warmup", "200", "--no-rvo2",
                     "--no-write")
    assert ran.returncode == 0, ran.stderr
    row = next(line for line in ran.stdout.splitlines() if line.startswith("| 3 |"))
    assert row.split("|")[2].strip() == "3", row
    assert "(ticks 200 to 202)" in ran.stdout


def test_the_simulator_benchmark_rejects_a_bad_size():
    ran = run_script("bench_simulator.py", "--agents", "0", "--no-write")
    assert ran.returncode == 2 and "--agents" in ran.stderr


def test_the_fleet_latency_benchmark_alternates_the_fleets_and_writes_its_page(tmp_path):
    out = tmp_path / "fleets.md"
    ran = run_script("bench_fleets.py", "--agents", "3", "--reps", "1", "--seconds", "1", "--out", str(out))
    assert ran.returncode == 0, ran.stderr
    page = out.read_text()
    runs = [line for line in page.splitlines() if line.startswith(("| 1 |", "| 2 |"))]
    assert [line.split(" | ")[1] for line in runs] == ["bicycle", "mix"], page
    assert "failed" not in page, page
    assert "| mix | 1 |" in page and "p50 against bicycle" in page


def test_the_fleet_latency_benchmark_rejects_a_bad_size(tmp_path):
    ran = run_script("bench_fleets.py", "--reps", "0", "--out", str(tmp_path / "x.md"))
    assert ran.returncode == 2 and "--reps" in ran.stderr

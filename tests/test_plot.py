"""``swarm plot``: a PNG for a finished run and for one whose log was cut short."""

from __future__ import annotations

import shutil

import pytest

from cli_support import run_swarm
from swarm.runlog import LOG_FILE

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plot")
    out = tmp / "run"
    result = run_swarm("eval", "--scenario", "flower", "--agents", "6", "--method", "orca",
                       "--max-time", "8", "--out", out, cwd=tmp)
    assert result.returncode == 0, result.stderr
    return out


def test_plot_writes_a_png_beside_the_run(finished_run):
    result = run_swarm("plot", finished_run, cwd=finished_run.parent)
    assert result.returncode == 0, result.stderr
    png = finished_run / "trajectories.png"
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 20_000
    assert str(png) in result.stdout


def test_plot_writes_where_o_says(finished_run, tmp_path):
    target = tmp_path / "figure.png"
    result = run_swarm("plot", finished_run, "-o", target, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert target.read_bytes()[:8] == PNG_MAGIC


def test_plot_draws_a_truncated_log_without_summary(finished_run, tmp_path):
    cut = tmp_path / "killed"
    cut.mkdir()
    data = (finished_run / LOG_FILE).read_bytes()
    (cut / LOG_FILE).write_bytes(data[: int(len(data) * 0.6)])
    result = run_swarm("plot", cut, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "truncated" in result.stdout
    assert (cut / "trajectories.png").read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize("case, hint", [
    ("missing", "does not exist"),
    ("empty", "holds no trajectory.mcap"),
    ("jpeg", "only PNG"),
    ("no-dir", "does not exist"),
])
def test_plot_bad_arguments_exit_2(finished_run, tmp_path, case, hint):
    args = {
        "missing": (tmp_path / "nope",),
        "empty": (tmp_path,),
        "jpeg": (finished_run, "-o", tmp_path / "x.jpg"),
        "no-dir": (finished_run, "-o", tmp_path / "sub" / "x.png"),
    }[case]
    result = run_swarm("plot", *args, cwd=tmp_path)
    assert result.returncode == 2
    assert hint in result.stderr and "Traceback" not in result.stderr


def test_plot_of_a_log_cut_before_any_tick_exits_1(finished_run, tmp_path):
    shutil.copy(finished_run / LOG_FILE, tmp_path / LOG_FILE)
    data = (tmp_path / LOG_FILE).read_bytes()
    (tmp_path / LOG_FILE).write_bytes(data[:40])
    result = run_swarm("plot", tmp_path, cwd=tmp_path)
    assert result.returncode == 1
    assert "cannot read" in result.stderr and "Traceback" not in result.stderr

"""`swarm train`, driven through `register` and `run` as swarm.cli drives it."""

import argparse
import json

import numpy as np
import pytest

pytest.importorskip("torch")

from rlorca.policy import Policy  # noqa: E402
from swarm.commands import train  # noqa: E402

TINY = ["--population", "2", "--episodes", "2", "--episode-time", "2", "--validation-episodes", "4",
        "--validate-every", "1", "--seed", "3"]


def parse(argv):
    parser = argparse.ArgumentParser(prog="swarm")
    train.register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def json_lines(text):
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def test_headless_training_writes_a_loadable_policy(tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert train.run(parse(["train", "--iterations", "2", "--out", str(out), "--headless", *TINY])) == 0
    lines = json_lines(capsys.readouterr().out)
    assert [line["event"] for line in lines] == ["iteration", "iteration", "done"]
    assert lines[0]["iteration"] == 1 and "reward" in lines[0] and lines[0]["validation"] is not None
    policy = Policy.load(out)
    meta = policy.metadata
    assert meta["seed"] == 3 and meta["iterations"] == 2 and meta["wall_time"] > 0
    assert meta["command"].startswith("swarm train --iterations 2 --population 2 --episodes 2")
    assert "success_rate" in meta["validation"]
    assert (tmp_path / "p.ckpt" / "checkpoint.npz").exists()
    assert policy(np.zeros(8)).shape == (2,)


def test_progress_bar_run_and_resume(tmp_path, capsys):
    out, ckpt = tmp_path / "p.npz", tmp_path / "ck"
    args = ["--out", str(out), "--checkpoint-dir", str(ckpt)]
    assert train.run(parse(["train", "--iterations", "1", *args, *TINY])) == 0
    assert "validation success" in capsys.readouterr().err
    # a resumed run keeps its settings: changing one is a usage error ...
    assert train.run(parse(["train", "--resume", str(ckpt), "--iterations", "2", "--sigma", "0.5", *args])) == 2
    assert "--sigma 0.5 differs from the checkpoint" in capsys.readouterr().err
    # ... nothing left to do is one too ...
    assert train.run(parse(["train", "--resume", str(ckpt), *args])) == 2
    # ... while raising --iterations continues the run
    assert train.run(parse(["train", "--resume", str(ckpt), "--iterations", "2", *args])) == 0
    assert Policy.load(out).metadata["iterations"] == 2


def test_ctrl_c_saves_checkpoint_and_best_policy(tmp_path, capsys, monkeypatch):
    from rlorca.training.trainer import Trainer

    real_step, calls = Trainer.step, []

    def step(self):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(Trainer, "step", step)
    out = tmp_path / "p.npz"
    assert train.run(parse(["train", "--iterations", "5", "--out", str(out), "--headless", *TINY])) == 130
    assert json_lines(capsys.readouterr().out)[-1]["event"] == "interrupted"
    assert Policy.load(out).metadata["iterations"] == 1
    assert Trainer.resume(tmp_path / "p.ckpt" / "checkpoint.npz").iteration == 1


@pytest.mark.parametrize("argv", [
    ["--iterations", "0"], ["--population", "-3"], ["--sigma", "0"], ["--lr", "abc"], ["--seed", "-1"],
    ["--episode-time", "nan"], ["--bogus"], ["--dynamics", "tank"],
])
def test_bad_options_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        parse(["train", *argv])
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_bad_values_found_at_run_time_exit_2(tmp_path, capsys):
    assert train.run(parse(["train", "--out", str(tmp_path / "p.txt")])) == 2
    assert "--out must name a .npz file" in capsys.readouterr().err
    assert train.run(parse(["train", "--resume", str(tmp_path / "nothing"), "--out", str(tmp_path / "p.npz")])) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert train.run(parse(["train", "--episode-time", "0.01", "--out", str(tmp_path / "p.npz")])) == 2
    assert "episode_time" in capsys.readouterr().err
    assert train.run(parse(["train", "--lr-final", "2", "--out", str(tmp_path / "p.npz")])) == 2
    assert "lr_final must be in (0, 1]" in capsys.readouterr().err


def test_torch_is_imported_only_to_train():
    import subprocess
    import sys

    code = (
        "import sys, rlorca, rlorca.training.episodes, rlorca.training.problem, rlorca.training.es, "
        "rlorca.training.env, rlorca.training.trainer, swarm.commands.train, argparse\n"
        "p = argparse.ArgumentParser(); swarm.commands.train.register(p.add_subparsers())\n"
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=str(__import__("pathlib").Path(__file__).parents[1]))


def test_sigint_in_a_real_process_saves_and_exits_130(tmp_path):
    """The same as ctrl-C on a terminal: a separate process, a real SIGINT."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "p.npz"
    root = Path(__file__).parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm", "train", "--iterations", "1000", "--out", str(out), "--headless", *TINY],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=str(tmp_path),
    )
    try:
        first = proc.stdout.readline()  # training is under way once the first iteration is reported
        assert json.loads(first)["event"] == "iteration"
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert json_lines(rest)[-1]["event"] == "interrupted"
    assert "continue with --resume" in err
    assert Policy.load(out).metadata["iterations"] >= 1
    assert (tmp_path / "p.ckpt" / "checkpoint.npz").exists()


@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
def test_the_same_train_command_writes_the_same_parameters_for_every_robot_model(tmp_path, capsys, dynamics):
    """`swarm train --dynamics NAME`, run twice with the same options: the same parameters to
    the last byte (only the provenance that records when and how long differs), recorded as
    made for that model."""
    written = []
    for run in ("a", "b"):
        (tmp_path / run).mkdir()
        out = tmp_path / run / "p.npz"  # the command names its --out: the same name in each
        argv = ["train", "--dynamics", dynamics, "--iterations", "2", "--out", str(out), "--headless", *TINY]
        assert train.run(parse(argv)) == 0
        written.append(Policy.load(out))
    capsys.readouterr()
    a, b = written
    assert [layer.tobytes() for layer in a.layers] == [layer.tobytes() for layer in b.layers]
    assert a.obs_scale.tobytes() == b.obs_scale.tobytes() and a.goal_clip == b.goal_clip
    assert a.metadata["dynamics"] == dynamics and "--dynamics " + dynamics in a.metadata["command"]
    assert a.metadata["command"].replace("/a/", "/b/") == b.metadata["command"]

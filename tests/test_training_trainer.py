"""The ES loop: deterministic per seed, resumable exactly, interruptible, exportable."""

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # two cores shared with other jobs: OpenMP threads would spin

from rlorca.policy import Policy  # noqa: E402
from rlorca.training.problem import ProblemParams  # noqa: E402
from rlorca.training.trainer import TrainConfig, Trainer  # noqa: E402

SMALL = TrainConfig(
    iterations=4, pairs=3, episodes=3, validation_episodes=4, validate_every=2, seed=5,
    problem=ProblemParams(episode_time=2.0),
)


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        self.now += 0.5
        return self.now


def strip_times(history):
    return [{k: v for k, v in h.items() if k not in ("step_time", "elapsed")} for h in history]


def run(trainer, iterations):
    for _ in range(iterations):
        trainer.step()
    return trainer


def test_same_seed_same_parameters():
    a = run(Trainer(dataclasses.replace(SMALL, iterations=3)), 3)
    b = run(Trainer(dataclasses.replace(SMALL, iterations=3)), 3)
    np.testing.assert_array_equal(a.theta, b.theta)
    c = run(Trainer(dataclasses.replace(SMALL, iterations=3, seed=6)), 3)
    assert not np.array_equal(a.theta, c.theta)


def test_training_another_robot_model_is_deterministic_and_the_policy_records_it():
    config = dataclasses.replace(SMALL, iterations=2, problem=ProblemParams(episode_time=2.0, dynamics="unicycle"))
    a, b = run(Trainer(config), 2), run(Trainer(config), 2)
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.array_equal(a.theta, run(Trainer(SMALL), 2).theta)  # the bicycle's differs
    assert a.metadata()["dynamics"] == "unicycle"
    assert TrainConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="hovercraft"):
        ProblemParams(dynamics="hovercraft")


def test_resumed_run_continues_identically(tmp_path):
    straight = run(Trainer(SMALL), 4)
    first = run(Trainer(SMALL), 2)
    path = first.checkpoint(tmp_path / "checkpoint.npz")
    resumed = Trainer.resume(path)
    assert resumed.iteration == 2 and not resumed.done
    run(resumed, 2)
    assert resumed.done
    np.testing.assert_array_equal(resumed.theta, straight.theta)
    np.testing.assert_array_equal(resumed.adam.m_d, straight.adam.m_d)
    np.testing.assert_array_equal(resumed.best_theta, straight.best_theta)
    assert resumed.best == straight.best
    assert strip_times(resumed.history) == strip_times(straight.history)


def test_resume_can_extend_the_run(tmp_path):
    trainer = run(Trainer(SMALL), 4)
    resumed = Trainer.resume(trainer.checkpoint(tmp_path / "c.npz"), iterations=6)
    assert resumed.config.iterations == 6 and resumed.iteration == 4 and not resumed.done


def test_an_interrupted_iteration_leaves_no_trace():
    reference = run(Trainer(SMALL), 2)
    trainer = run(Trainer(SMALL), 1)
    real = trainer._rollout
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:  # the validation of iteration 2: after the Adam step
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    trainer._rollout = interrupted
    with pytest.raises(KeyboardInterrupt):
        trainer.step()
    assert trainer.iteration == 1 and trainer.best is None
    trainer._rollout = real
    trainer.step()
    np.testing.assert_array_equal(trainer.theta, reference.theta)
    assert trainer.best == reference.best


def test_validation_and_export(tmp_path):
    clock = FakeClock()
    trainer = Trainer(SMALL, clock=clock)
    reports = [trainer.step() for _ in range(4)]
    assert [r.validation is not None for r in reports] == [False, True, False, True]
    assert reports[-1].elapsed == pytest.approx(trainer.elapsed - 0.5)
    v = trainer.best
    assert 0 <= v.success_rate <= 1 and 0 <= v.collision_rate <= 1
    assert set(v.success_by_kind) <= {"crossing", "head_on", "overtaking", "free"}
    path = tmp_path / "policy.npz"
    trainer.policy(trainer.metadata("swarm train --iterations 4")).save(path)
    policy = Policy.load(path)
    np.testing.assert_array_equal(policy.flat(), trainer.best_theta)
    np.testing.assert_array_equal(policy.obs_scale, SMALL.problem.obs_scale)
    meta = policy.metadata
    assert meta["command"] == "swarm train --iterations 4" and meta["seed"] == 5 and meta["iterations"] == 4
    assert meta["validation"]["success_rate"] == v.success_rate
    assert {"host", "cpus", "torch"} <= set(meta["machine"])
    assert TrainConfig.from_dict(meta["config"]) == SMALL


def test_schedule_by_hand():
    config = TrainConfig(iterations=5, sigma=0.1, lr=0.04, sigma_final=0.5, lr_final=0.25)
    assert config.schedule(0) == pytest.approx((0.1, 0.04))
    assert config.schedule(2) == pytest.approx((0.075, 0.025))
    assert config.schedule(4) == pytest.approx((0.05, 0.01))
    assert TrainConfig(iterations=3).schedule(2) == (TrainConfig().sigma, TrainConfig().lr)


def test_bad_config_is_rejected():
    for bad in ({"pairs": 0}, {"sigma": 0.0}, {"lr": -1.0}, {"dtype": "float16"}, {"lr_final": 1.5}):
        with pytest.raises(ValueError):
            TrainConfig(**bad)


def test_a_damaged_checkpoint_is_reported(tmp_path):
    path = tmp_path / "bad.npz"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a training checkpoint"):
        Trainer.resume(path)

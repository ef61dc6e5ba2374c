"""The ES training loop: iterations, validation, checkpoints, resume, export.

One iteration (every random draw from the trainer's own numpy generator, in this order):

1. draw ``episodes`` fresh episodes (:mod:`rlorca.training.episodes`);
2. draw ``pairs`` noise vectors ``eps_n``; the population is ``theta +- sigma eps_n`` plus
   ``theta`` itself (whose return is the reported reward);
3. play every member on the same episodes (common random numbers) with
   :func:`rlorca.training.rollout.rollout`; a member's fitness is its mean return over
   both agents and all episodes;
4. centred ranks, search gradient, Adam step (:mod:`rlorca.training.es`).

Every ``validate_every`` iterations, and after the last, ``theta`` is played on the fixed
held-out validation set, in float64 (what the numpy agents compute, to rounding); the best validated parameters (success rate, then mean return)
are what :meth:`Trainer.policy` exports. A checkpoint holds the parameters, Adam's moments,
the generator state, the iteration, the best so far and the history, so a resumed run
continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from rlorca.dynamics.bicycle import BicycleParams
from rlorca.policy import HIDDEN, Policy, layer_shapes, num_params
from rlorca.training.episodes import EpisodeParams, Episodes, Kind, Sampler, sample_episodes, validation_episodes
from rlorca.training.es import Adam, es_gradient
from rlorca.training.problem import ProblemParams, RewardParams

CHECKPOINT_FORMAT = 1
CHECKPOINT_NAME = "checkpoint.npz"


@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run (with the seed, the run itself)."""

    iterations: int = 150
    """ES iterations to run."""
    pairs: int = 24
    """Antithetic noise pairs per iteration; the population is twice this (plus the centre)."""
    episodes: int = 48
    """Two-agent episodes per iteration, shared by the whole population."""
    sigma: float = 0.03
    """Standard deviation of the parameter noise (parameters are dimensionless)."""
    lr: float = 0.03
    """Adam's step size at the first iteration."""
    lr_final: float = 1.0
    """Adam's step size at the last iteration, as a fraction of ``lr``; in between it goes
    linearly (1: constant)."""
    sigma_final: float = 1.0
    """``sigma`` at the last iteration, as a fraction of ``sigma``; linear in between."""
    weight_decay: float = 0.0
    """L2 coefficient added to the gradient; 0 turns it off."""
    seed: int = 0
    """Seeds the initial parameters, the episodes and the noise."""
    validation_episodes: int = 200
    """Size of the fixed held-out validation set."""
    validate_every: int = 5
    """Iterations between validations (and the last iteration is always validated)."""
    dtype: str = "float32"
    """Torch dtype of the population's rollouts: ``float32`` (faster) or ``float64``.
    Validation always runs in float64, the numpy agents' function to rounding."""
    problem: ProblemParams = field(default_factory=ProblemParams)
    episode_params: EpisodeParams = field(default_factory=EpisodeParams)

    def __post_init__(self) -> None:
        for name in ("iterations", "pairs", "episodes", "validation_episodes", "validate_every"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not self.sigma > 0:
            raise ValueError(f"sigma must be positive, got {self.sigma!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr!r}")
        for name in ("lr_final", "sigma_final"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        if not self.weight_decay >= 0:
            raise ValueError(f"weight_decay must be >= 0, got {self.weight_decay!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def schedule(self, iteration: int) -> tuple[float, float]:
        """``(sigma, lr)`` for the iteration that starts after ``iteration`` done."""
        progress = iteration / max(self.iterations - 1, 1)
        sigma = self.sigma * (1.0 - (1.0 - self.sigma_final) * progress)
        lr = self.lr * (1.0 - (1.0 - self.lr_final) * progress)
        return sigma, lr

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "TrainConfig":
        values = dict(values)
        problem = dict(values.pop("problem"))
        problem["bike"] = BicycleParams(**problem["bike"])
        problem["reward"] = RewardParams(**problem["reward"])
        episode = dict(values.pop("episode_params"))
        episode["bike"] = BicycleParams(**episode["bike"])
        for key, value in episode.items():
            if isinstance(value, list):
                episode[key] = tuple(value)
        return cls(problem=ProblemParams(**problem), episode_params=EpisodeParams(**episode), **values)


@dataclass
class Validation:
    """How one parameter vector did on the validation set."""

    iteration: int
    success_rate: float  #: episodes where both arrived without collision
    collision_rate: float  #: episodes with a collision
    mean_time: float | None  #: [s] mean over successful episodes of the later arrival
    mean_return: float  #: per agent
    success_by_kind: dict[str, float]  #: success rate per episode kind

    def key(self) -> tuple[float, float]:
        """Larger is better: success first, then return (which rewards arriving sooner)."""
        return (self.success_rate, self.mean_return)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class IterationReport:
    """What one iteration did; what the progress bar and ``--headless`` show."""

    iteration: int  #: iterations done, counting this one
    reward: float  #: mean return per agent of theta (before the step) on this batch
    population_mean: float  #: mean fitness of the perturbed members
    population_best: float
    train_success: float  #: theta's success rate on this batch
    step_time: float  #: [s] wall time of this iteration
    elapsed: float  #: [s] wall time of the whole run so far (over resumes)
    validation: Validation | None = None

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["validation"] = None if self.validation is None else self.validation.to_dict()
        return out


def initial_theta(rng: np.random.Generator, hidden: tuple[int, ...] = HIDDEN) -> np.ndarray:
    """Weights ``N(0, 1 / fan_in)``, biases 0, in :meth:`Policy.flat` layout."""
    parts = []
    for shape in layer_shapes(hidden):
        if len(shape) == 2:
            parts.append(rng.standard_normal(shape).ravel() / np.sqrt(shape[0]))
        else:
            parts.append(np.zeros(shape))
    return np.concatenate(parts)


def summarise(outcome, episodes: Episodes, dt: float, iteration: int) -> Validation:
    """The :class:`Validation` of member 0 of ``outcome`` on ``episodes``."""
    success = outcome.success[0]
    done_time = outcome.arrival_step[0].max(axis=-1) * dt
    by_kind = {}
    for kind in Kind:
        mask = episodes.kinds == kind
        if mask.any():
            by_kind[kind.name.lower()] = float(success[mask].mean())
    return Validation(
        iteration=iteration,
        success_rate=float(success.mean()),
        collision_rate=float(outcome.collided[0].mean()),
        mean_time=float(done_time[success].mean()) if success.any() else None,
        mean_return=float(outcome.returns[0].mean()),
        success_by_kind=by_kind,
    )


def machine() -> dict[str, Any]:
    """Where the training ran, for the policy's metadata."""
    import torch

    return {
        "host": platform.node(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
    }


class Trainer:
    """An ES run from ``config``; :meth:`step` one iteration at a time, or :meth:`checkpoint`
    and :meth:`resume` in between. ``clock`` [s] is injected so tests control time."""

    def __init__(
        self,
        config: TrainConfig = TrainConfig(),
        *,
        sampler: Sampler = sample_episodes,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.sampler = sampler
        self.clock = clock
        self.rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(0,)))
        self.theta = initial_theta(self.rng)
        self.adam = Adam(num_params(), lr=config.lr, weight_decay=config.weight_decay)
        self.iteration = 0
        self.best_theta: np.ndarray | None = None
        self.best: Validation | None = None
        self.last_validation: Validation | None = None
        self.history: list[dict[str, Any]] = []
        self._elapsed_before = 0.0
        self._started = clock()
        self._validation_set: Episodes | None = None

    # -- running ------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.iteration >= self.config.iterations

    @property
    def elapsed(self) -> float:
        """[s] wall time spent training, summed over this session and the resumed ones."""
        return self._elapsed_before + (self.clock() - self._started)

    @property
    def validation_set(self) -> Episodes:
        if self._validation_set is None:
            self._validation_set = validation_episodes(
                self.config.validation_episodes, self.config.episode_params, self.sampler
            )
        return self._validation_set

    def _rollout(self, thetas: np.ndarray, episodes: Episodes, exact: bool = False):
        import torch

        from rlorca.training.rollout import rollout

        dtype = torch.float32 if self.config.dtype == "float32" and not exact else torch.float64
        return rollout(thetas, episodes, self.config.problem, dtype=dtype)

    def step(self) -> IterationReport:
        """Run one ES iteration (and the validation that falls due). All or nothing: if it
        is interrupted (ctrl-C), the trainer is left as it was before, so a checkpoint then
        resumes exactly."""
        saved = (self.rng.bit_generator.state, self.theta, self.adam.state(), self.iteration,
                 self.best, self.best_theta, self.last_validation)
        try:
            return self._step()
        except BaseException:
            (rng_state, self.theta, adam_state, self.iteration,
             self.best, self.best_theta, self.last_validation) = saved
            self.rng.bit_generator.state = rng_state
            self.adam.load_state(adam_state)
            raise

    def _step(self) -> IterationReport:
        cfg = self.config
        began = self.clock()
        episodes = self.sampler(self.rng, cfg.episodes, cfg.episode_params)
        noise_nd = self.rng.standard_normal((cfg.pairs, self.theta.size))
        sigma, self.adam.lr = cfg.schedule(self.iteration)
        thetas = np.concatenate([self.theta + sigma * noise_nd, self.theta - sigma * noise_nd, self.theta[None]])
        outcome = self._rollout(thetas, episodes)
        fitness_p = outcome.fitness
        returns_n2 = np.stack([fitness_p[: cfg.pairs], fitness_p[cfg.pairs : 2 * cfg.pairs]], axis=1)
        gradient_d = es_gradient(returns_n2, noise_nd)
        self.theta = self.adam.step(self.theta, -gradient_d)
        self.iteration += 1

        validation = None
        if self.iteration % cfg.validate_every == 0 or self.iteration == cfg.iterations:
            validation = self.validate()
        report = IterationReport(
            iteration=self.iteration,
            reward=float(fitness_p[-1]),
            population_mean=float(returns_n2.mean()),
            population_best=float(returns_n2.max()),
            train_success=float(outcome.success[-1].mean()),
            step_time=self.clock() - began,
            elapsed=self.elapsed,
            validation=validation,
        )
        self.history.append(report.to_dict())
        return report

    def validate(self) -> Validation:
        """Play the current parameters on the validation set; keep them if they are the best."""
        outcome = self._rollout(self.theta[None], self.validation_set, exact=True)
        result = summarise(outcome, self.validation_set, self.config.problem.dt, self.iteration)
        self.last_validation = result
        if self.best is None or result.key() >= self.best.key():
            self.best, self.best_theta = result, self.theta.copy()
        return result

    # -- results ------------------------------------------------------------------------
    def policy(self, metadata: dict[str, Any] | None = None, *, best: bool = True) -> Policy:
        """The best validated parameters (or the current ones) as an agent's policy."""
        theta = self.best_theta if best and self.best_theta is not None else self.theta
        p = self.config.problem
        return Policy.from_flat(theta, p.obs_scale, p.goal_clip, metadata=metadata or {})

    def metadata(self, command: str | None = None) -> dict[str, Any]:
        """Provenance for the exported policy: command, seed, iterations, time, machine, results."""
        return {
            "command": command,
            "dynamics": self.config.problem.dynamics,
            "seed": self.config.seed,
            "iterations": self.iteration,
            "wall_time": round(self.elapsed, 3),
            "machine": machine(),
            "config": self.config.to_dict(),
            "validation": None if self.best is None else self.best.to_dict(),
            "trained": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }

    # -- checkpoints --------------------------------------------------------------------
    def checkpoint(self, path: str | Path) -> Path:
        """Write everything needed to continue to ``path`` (.npz), atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {
            "format": CHECKPOINT_FORMAT,
            "iteration": self.iteration,
            "config": self.config.to_dict(),
            "rng": self.rng.bit_generator.state,
            "elapsed": self.elapsed,
            "best": None if self.best is None else self.best.to_dict(),
            "last_validation": None if self.last_validation is None else self.last_validation.to_dict(),
            "history": self.history,
        }
        arrays = {"theta": self.theta, **self.adam.state()}
        if self.best_theta is not None:
            arrays["best_theta"] = self.best_theta
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, state=np.array(json.dumps(state)), **arrays)
        os.replace(tmp, path)
        return path

    @classmethod
    def resume(
        cls,
        path: str | Path,
        *,
        iterations: int | None = None,
        sampler: Sampler = sample_episodes,
        clock: Callable[[], float] = time.monotonic,
    ) -> "Trainer":
        """The trainer saved at ``path``; ``iterations`` may raise the planned total."""
        try:
            with np.load(path, allow_pickle=False) as data:
                state = json.loads(str(data["state"]))
                arrays = {k: np.array(data[k]) for k in data.files if k != "state"}
        except (KeyError, ValueError, OSError) as exc:
            raise ValueError(f"{path} is not a training checkpoint written by swarm train ({exc})") from exc
        if state.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} has checkpoint format {state.get('format')!r}, expected {CHECKPOINT_FORMAT}")
        config = TrainConfig.from_dict(state["config"])
        if iterations is not None:
            config = dataclasses.replace(config, iterations=iterations)
        trainer = cls(config, sampler=sampler, clock=clock)
        trainer.rng.bit_generator.state = state["rng"]
        trainer.theta = arrays["theta"].astype(float)
        trainer.adam.load_state(arrays)
        trainer.iteration = int(state["iteration"])
        trainer.history = list(state["history"])
        trainer._elapsed_before = float(state["elapsed"])
        if state["best"] is not None:
            trainer.best = Validation(**state["best"])
            trainer.best_theta = arrays["best_theta"].astype(float)
        if state["last_validation"] is not None:
            trainer.last_validation = Validation(**state["last_validation"])
        return trainer

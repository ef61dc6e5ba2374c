"""The two-agent episode logic of :mod:`rlorca.training.problem`, batched in torch.

One call plays E episodes for each of P policies (``thetas (P, 450)``): P x E x 2 agents in
one batch, every member on the same episodes (common random numbers). The logic is that of
:class:`rlorca.training.problem.PairEpisode`, vectorised; a test proves that the returns
agree. An episode leaves the batch as soon as it cannot change any more for any member (every
agent frozen, or parked at rest); its frozen agents are then charged the progress term they
would still have paid, so the returns are those of the full episodes.

Tensors carry shape suffixes in the comments: P members, E episodes, 2 agents.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from rlorca.training import torch_bicycle, torch_observation
from rlorca.training.episodes import Episodes
from rlorca.training.problem import SETTLED_SPEED, ProblemParams
from rlorca.training.torch_policy import PolicyBatch

SETTLE_CHECK_EVERY = 10  # steps between checks whether the whole batch has settled


class Outcome(NamedTuple):
    """What P policies did on E episodes (numpy arrays)."""

    returns: np.ndarray  #: (P, E, 2) sum of rewards per agent
    arrived: np.ndarray  #: (P, E, 2) reached the goal
    arrival_step: np.ndarray  #: (P, E, 2) step of arrival, -1 if none
    collided: np.ndarray  #: (P, E) the two discs overlapped
    min_gap: np.ndarray  #: (P, E) [m] smallest centre distance
    trajectory: np.ndarray | None  #: (T + 1, P, E, 2, 4) states, when recorded

    @property
    def fitness(self) -> np.ndarray:
        """(P,) mean return over both agents and all episodes."""
        return self.returns.mean(axis=(1, 2))

    @property
    def success(self) -> np.ndarray:
        """(P, E) both arrived, no collision."""
        return self.arrived.all(axis=2) & ~self.collided


def pair_observations(states, velocities, goals, sensing_range: float) -> torch.Tensor:
    """Twin of :func:`rlorca.training.problem.pair_observations`: ``(..., 2, 8)``."""
    other_pos = states[..., :2].flip(-2)
    other_vel = velocities.flip(-2)
    rel = other_pos - states[..., :2]
    seen = ((rel * rel).sum(-1) < sensing_range**2)[..., None]
    ghost_pos, ghost_vel = torch_observation.absent_neighbour(states, sensing_range)
    nbr_pos = torch.where(seen, other_pos, ghost_pos)
    nbr_vel = torch.where(seen, other_vel, ghost_vel)
    obs = torch_observation.observe(states, velocities, goals, nbr_pos[..., None, :], nbr_vel[..., None, :])
    return obs[..., 0, :]


@torch.inference_mode()
def rollout(
    thetas: torch.Tensor | np.ndarray,
    episodes: Episodes,
    problem: ProblemParams = ProblemParams(),
    *,
    dtype: torch.dtype = torch.float64,
    record: bool = False,
) -> Outcome:
    """Play ``episodes`` with each of the policies ``thetas (P, 450)`` driving both agents.

    ``record`` keeps every step's states (and plays every episode to its end, where without
    it an episode that has settled for every member leaves the batch early)."""
    thetas_pn = torch.as_tensor(thetas, dtype=dtype)
    if thetas_pn.ndim == 1:
        thetas_pn = thetas_pn[None]
    policy = PolicyBatch(thetas_pn, problem.obs_scale, problem.goal_clip)
    bike, dt, reward = problem.bike, problem.dt, problem.reward
    n_p, n_e = thetas_pn.shape[0], len(episodes)

    s_pe24 = torch.as_tensor(episodes.starts, dtype=dtype).expand(n_p, n_e, 2, 4).clone()
    g_pe22 = torch.as_tensor(episodes.goals, dtype=dtype).expand(n_p, n_e, 2, 2)
    v_pe22 = torch_bicycle.heading_velocity(s_pe24)
    d0_pe2 = torch.linalg.vector_norm(g_pe22 - s_pe24[..., :2], dim=-1)
    assert bool((d0_pe2 > 0).all()), "an agent starts on its goal"
    arrived_pe2 = torch.zeros(n_p, n_e, 2, dtype=torch.bool)
    frozen_pe2 = torch.zeros_like(arrived_pe2)
    arrival_step_pe2 = torch.full((n_p, n_e, 2), -1, dtype=torch.int64)
    returns_pe2 = torch.zeros(n_p, n_e, 2, dtype=dtype)
    min_gap_pe = torch.linalg.vector_norm(s_pe24[..., 0, :2] - s_pe24[..., 1, :2], dim=-1)
    zero = torch.zeros((), dtype=dtype)
    frames = [s_pe24.clone()] if record else []
    # Episodes leave the batch when settled; ``alive_e`` maps columns to episode numbers and
    # the results of departed episodes wait in ``final``.
    alive_e = torch.arange(n_e)
    final = {
        "returns": torch.zeros(n_p, n_e, 2, dtype=dtype),
        "arrived": torch.zeros(n_p, n_e, 2, dtype=torch.bool),
        "arrival_step": torch.zeros(n_p, n_e, 2, dtype=torch.int64),
        "frozen": torch.zeros(n_p, n_e, 2, dtype=torch.bool),
        "min_gap": torch.zeros(n_p, n_e, dtype=dtype),
    }

    def retire(columns: torch.Tensor) -> None:
        index = alive_e[columns]
        final["returns"][:, index] = returns_pe2[:, columns]
        final["arrived"][:, index] = arrived_pe2[:, columns]
        final["arrival_step"][:, index] = arrival_step_pe2[:, columns]
        final["frozen"][:, index] = frozen_pe2[:, columns]
        final["min_gap"][:, index] = min_gap_pe[:, columns]

    steps = problem.steps
    for k in range(steps):
        obs_pe28 = pair_observations(s_pe24, v_pe22, g_pe22, problem.sensing_range)
        u_pe22 = policy(obs_pe28.reshape(n_p, -1, 8)).reshape(obs_pe28.shape[:-1] + (2,))
        lo_pe2, hi_pe2 = torch_bicycle.accel_bounds(s_pe24, bike, dt)
        accel = torch.minimum(torch.maximum(u_pe22[..., 1], lo_pe2 / bike.max_accel), hi_pe2 / bike.max_accel)
        steer = torch.where(arrived_pe2, zero, u_pe22[..., 0] * bike.max_steer)
        accel = torch.where(arrived_pe2, lo_pe2, accel * bike.max_accel)
        moved_pe24, vel_pe22 = torch_bicycle.step(s_pe24, torch.stack([steer, accel], dim=-1), bike, dt)
        s_pe24 = torch.where(frozen_pe2[..., None], s_pe24, moved_pe24)
        v_pe22 = torch.where(frozen_pe2[..., None], zero, vel_pe22)

        dist_pe2 = torch.linalg.vector_norm(g_pe22 - s_pe24[..., :2], dim=-1)
        arriving_pe2 = ~arrived_pe2 & ~frozen_pe2 & (dist_pe2 < problem.arrival_radius)
        returns_pe2 += torch.where(arrived_pe2, zero, -dist_pe2 / d0_pe2) + reward.arrival * arriving_pe2
        arrival_step_pe2 = torch.where(arriving_pe2, k + 1, arrival_step_pe2)
        arrived_pe2 = arrived_pe2 | arriving_pe2

        gap_pe = torch.linalg.vector_norm(s_pe24[..., 0, :2] - s_pe24[..., 1, :2], dim=-1)
        min_gap_pe = torch.minimum(min_gap_pe, gap_pe)
        hit_pe1 = ((gap_pe < problem.contact_distance) & ~frozen_pe2[..., 0])[..., None]
        returns_pe2 += reward.collision * hit_pe1
        frozen_pe2 = frozen_pe2 | hit_pe1
        s_pe24[..., 3] = torch.where(frozen_pe2, zero, s_pe24[..., 3])
        v_pe22 = torch.where(frozen_pe2[..., None], zero, v_pe22)
        if record:
            frames.append(s_pe24.clone())
        elif (k + 1) % SETTLE_CHECK_EVERY == 0 and k + 1 < steps:
            parked_pe2 = arrived_pe2 & (s_pe24[..., 3] < SETTLED_SPEED)
            settled_e = (frozen_pe2 | parked_pe2).all(dim=2).all(dim=0)
            if bool(settled_e.any()):
                # Nothing moves any more: charge the progress term still to pay, and retire.
                left = steps - (k + 1)
                returns_pe2 += torch.where(arrived_pe2 | ~settled_e[None, :, None], zero, -dist_pe2 / d0_pe2 * left)
                retire(settled_e)
                keep = ~settled_e
                if not bool(keep.any()):
                    break
                alive_e = alive_e[keep]
                s_pe24, g_pe22, v_pe22, d0_pe2 = s_pe24[:, keep], g_pe22[:, keep], v_pe22[:, keep], d0_pe2[:, keep]
                arrived_pe2, frozen_pe2, arrival_step_pe2 = arrived_pe2[:, keep], frozen_pe2[:, keep], arrival_step_pe2[:, keep]
                returns_pe2, min_gap_pe = returns_pe2[:, keep], min_gap_pe[:, keep]
    else:
        retire(torch.ones(len(alive_e), dtype=torch.bool))

    return Outcome(
        returns=final["returns"].double().numpy(),
        arrived=final["arrived"].numpy(),
        arrival_step=final["arrival_step"].numpy(),
        collided=final["frozen"][..., 0].numpy(),
        min_gap=final["min_gap"].double().numpy(),
        trajectory=torch.stack(frames).double().numpy() if record else None,
    )

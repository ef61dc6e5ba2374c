"""The two-agent episode logic of :mod:`rlorca.training.problem`, batched in torch.

One call plays E episodes for each of P policies (``thetas (P, 450)``): P x E x 2 agents in
one batch, every member on the same episodes (common random numbers). The logic is that of
:class:`rlorca.training.problem.PairEpisode`, vectorised; a test proves that the returns
agree. An episode leaves the batch as soon as it cannot change any more for any member (every
agent frozen, or parked at rest); its frozen agents are then charged the progress term they
would still have paid, so the returns are those of the full episodes.

"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from rlorca.policy import Policy
from rlorca.training import torch_bicycle, torch_observation
from rlorca.training.episodes import Episodes
from rlorca.training.problem import SETTLED_SPEED, ProblemParams, robot_actions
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


def pair_observation_parts(x, y, psi, vx, vy, gx, gy, sensing_range: float, dim: int) -> list[torch.Tensor]:
    """The 8 observation entries of both agents of each pair on each other, from components
    whose axis ``dim`` (size 2) is the agent; the other agent beyond ``sensing_range`` is
    replaced by the absent neighbour."""
    ox, oy, ovx, ovy = (torch.roll(t, 1, dim) for t in (x, y, vx, vy))
    seen = (ox - x) ** 2 + (oy - y) ** 2 < sensing_range**2
    ax, ay = torch_observation.absent_neighbour_parts(x, y, psi, sensing_range)
    zero = torch.zeros((), dtype=x.dtype)
    return torch_observation.observe_parts(
        x, y, psi, vx, vy, gx, gy,
        torch.where(seen, ox, ax), torch.where(seen, oy, ay),
        torch.where(seen, ovx, zero), torch.where(seen, ovy, zero),
    )


def pair_observations(states, velocities, goals, sensing_range: float) -> torch.Tensor:
    """Twin of :func:`rlorca.training.problem.pair_observations`: ``(..., 2, 8)`` from
    ``states (..., 2, 4)``, ``velocities (..., 2, 2)``, ``goals (..., 2, 2)``."""
    parts = pair_observation_parts(
        *states[..., :3].unbind(-1), *velocities.unbind(-1), *goals.unbind(-1), sensing_range, dim=-1
    )
    return torch.stack(parts, dim=-1)


def _parts(array: np.ndarray, members: int, dtype) -> list[torch.Tensor]:
    """Components ``(P, 2, E)`` of an ``(E, 2, C)`` array, one contiguous tensor each."""
    t = torch.as_tensor(np.ascontiguousarray(np.transpose(array, (2, 1, 0))), dtype=dtype)  # (C, 2, E)
    return [c.expand(members, *c.shape).contiguous() for c in t]


@torch.inference_mode()
def _model_step(robot, x, y, psi, v, u, arrived, dt: float):
    """Any robot model's step on the rollout's tensors, by the model's own numpy functions
    (:func:`rlorca.training.problem.robot_actions`, ``robot.step``), on the same memory
    (float64 tensors are shared with numpy, not copied): no twin to keep in line with it."""
    dtype = x.dtype
    states = torch.stack([x, y, psi, v], dim=-1).double().numpy()
    actions = robot_actions(robot, states, u.double().numpy(), arrived.numpy(), dt)
    nxt, vel = robot.step(states, actions, dt)
    parts = [torch.from_numpy(np.ascontiguousarray(a)).to(dtype) for a in
             (nxt[..., 0], nxt[..., 1], nxt[..., 2], nxt[..., 3], vel[..., 0], vel[..., 1])]
    return tuple(parts)


def rollout(
    thetas: torch.Tensor | np.ndarray,
    episodes: Episodes,
    problem: ProblemParams = ProblemParams(),
    *,
    dtype: torch.dtype = torch.float64,
    record: bool = False,
    policy_input: tuple[np.ndarray, float] | None = None,
) -> Outcome:
    """Play ``episodes`` with each of the policies ``thetas (P, 450)`` driving both agents.

    The network input is scaled by ``problem.obs_scale`` and ``problem.goal_clip``, or by
    ``policy_input = (obs_scale, goal_clip)`` (a stored policy's own: see :func:`evaluate`).

    ``record`` keeps every step's states (and plays every episode to its end, where without
    it an episode that has settled for every member leaves the batch early).

    Inside, the state is kept as components of shape ``(P, 2, E)`` (member, agent, episode):
    elementwise torch work is several times cheaper on whole contiguous tensors.
    """
    thetas_pn = torch.as_tensor(thetas, dtype=dtype)
    if thetas_pn.ndim == 1:
        thetas_pn = thetas_pn[None]
    obs_scale, goal_clip = policy_input or (problem.obs_scale, problem.goal_clip)
    policy = PolicyBatch(thetas_pn, obs_scale, goal_clip)
    bike, dt, reward, reach = problem.bike, problem.dt, problem.reward, problem.sensing_range
    n_p, n_e = thetas_pn.shape[0], len(episodes)

    x, y, psi, v = _parts(episodes.starts, n_p, dtype)  # (P, 2, E) each
    gx, gy = _parts(episodes.goals, n_p, dtype)
    vx, vy = v * torch.cos(psi), v * torch.sin(psi)  # torch_bicycle.heading_velocity
    d0 = torch.sqrt((gx - x) ** 2 + (gy - y) ** 2)
    assert bool((d0 > 0).all()), "an agent starts on its goal"
    arrived = torch.zeros(n_p, 2, n_e, dtype=torch.bool)
    frozen = torch.zeros_like(arrived)
    arrival_step = torch.full((n_p, 2, n_e), -1, dtype=torch.int64)
    returns = torch.zeros(n_p, 2, n_e, dtype=dtype)
    min_gap = torch.sqrt((x[:, 0] - x[:, 1]) ** 2 + (y[:, 0] - y[:, 1]) ** 2)  # (P, E)
    zero = torch.zeros((), dtype=dtype)
    frames = [torch.stack([x, y, psi, v], dim=-1)] if record else []
    # Episodes leave the batch when settled; ``alive`` maps columns to episode numbers and
    # the results of departed episodes wait in ``final``.
    alive = torch.arange(n_e)
    final = {
        "returns": torch.zeros(n_p, 2, n_e, dtype=dtype),
        "arrived": torch.zeros(n_p, 2, n_e, dtype=torch.bool),
        "arrival_step": torch.zeros(n_p, 2, n_e, dtype=torch.int64),
        "frozen": torch.zeros(n_p, 2, n_e, dtype=torch.bool),
        "min_gap": torch.zeros(n_p, n_e, dtype=dtype),
    }

    def retire(columns: torch.Tensor) -> None:
        index = alive[columns]
        for name, value in (("returns", returns), ("arrived", arrived), ("arrival_step", arrival_step),
                            ("frozen", frozen)):
            final[name][:, :, index] = value[:, :, columns]
        final["min_gap"][:, index] = min_gap[:, columns]

    steps = problem.steps
    for k in range(steps):
        obs = pair_observation_parts(x, y, psi, vx, vy, gx, gy, reach, dim=1)
        net_in = torch.stack(policy.preprocess_parts(obs), dim=-1)  # (P, 2, E, 8)
        u = policy.network(net_in.reshape(n_p, -1, 8)).reshape(net_in.shape[:-1] + (2,))  # (P, 2, E, 2)
        if problem.dynamics == "bicycle":
            lo, hi = torch_bicycle.accel_bounds_parts(v, bike, dt)
            accel = torch.minimum(torch.maximum(u[..., 1], lo / bike.max_accel), hi / bike.max_accel)
            steer = torch.where(arrived, zero, u[..., 0] * bike.max_steer)
            accel = torch.where(arrived, lo, accel * bike.max_accel)
            nx, ny, npsi, nv, nvx, nvy = torch_bicycle.step_parts(x, y, psi, v, steer, accel, bike, dt)
        else:
            nx, ny, npsi, nv, nvx, nvy = _model_step(problem.robot, x, y, psi, v, u, arrived, dt)
        x, y = torch.where(frozen, x, nx), torch.where(frozen, y, ny)
        psi, v = torch.where(frozen, psi, npsi), torch.where(frozen, v, nv)
        vx, vy = torch.where(frozen, zero, nvx), torch.where(frozen, zero, nvy)

        dist = torch.sqrt((gx - x) ** 2 + (gy - y) ** 2)
        arriving = ~arrived & ~frozen & (dist < problem.arrival_radius)
        returns += torch.where(arrived, zero, -dist / d0) + reward.arrival * arriving
        arrival_step = torch.where(arriving, k + 1, arrival_step)
        arrived = arrived | arriving

        gap = torch.sqrt((x[:, 0] - x[:, 1]) ** 2 + (y[:, 0] - y[:, 1]) ** 2)  # (P, E)
        min_gap = torch.minimum(min_gap, gap)
        hit = ((gap < problem.contact_distance) & ~frozen[:, 0])[:, None, :]  # (P, 1, E)
        returns += reward.collision * hit
        frozen = frozen | hit
        v = torch.where(frozen, zero, v)
        vx, vy = torch.where(frozen, zero, vx), torch.where(frozen, zero, vy)
        if record:
            frames.append(torch.stack([x, y, psi, v], dim=-1))
        elif (k + 1) % SETTLE_CHECK_EVERY == 0 and k + 1 < steps:
            settled = (frozen | (arrived & (v < SETTLED_SPEED))).all(dim=1).all(dim=0)  # (E,)
            if bool(settled.any()):
                # Nothing moves any more: charge the progress term still to pay, and retire.
                left = steps - (k + 1)
                returns += torch.where(arrived | ~settled, zero, -dist / d0 * left)
                retire(settled)
                keep = ~settled
                if not bool(keep.any()):
                    break
                alive = alive[keep]
                x, y, psi, v, vx, vy, gx, gy, d0 = (t[:, :, keep] for t in (x, y, psi, v, vx, vy, gx, gy, d0))
                arrived, frozen, arrival_step, returns = (t[:, :, keep] for t in (arrived, frozen, arrival_step, returns))
                min_gap = min_gap[:, keep]
    else:
        retire(torch.ones(len(alive), dtype=torch.bool))

    def per_episode(t: torch.Tensor) -> np.ndarray:  # (P, 2, E) -> (P, E, 2)
        return t.transpose(1, 2).numpy()

    return Outcome(
        returns=per_episode(final["returns"].double()),
        arrived=per_episode(final["arrived"]),
        arrival_step=per_episode(final["arrival_step"]),
        collided=final["frozen"][:, 0].numpy(),
        min_gap=final["min_gap"].double().numpy(),
        trajectory=torch.stack(frames).transpose(2, 3).double().numpy() if record else None,
    )


def evaluate(policy: Policy, episodes: Episodes, problem: ProblemParams = ProblemParams(), *,
             record: bool = False) -> Outcome:
    """Play ``episodes`` with a stored :class:`rlorca.policy.Policy` (its own input scaling)
    driving both agents, in float64: what numpy agents do, to rounding."""
    return rollout(policy.flat()[None], episodes, problem, record=record,
                   policy_input=(policy.obs_scale, policy.goal_clip))

"""Torch twin of :class:`rlorca.policy.Policy`, with one set of weights per population member.

ES evaluates a whole population at once: ``thetas (P, 450)`` holds P flat parameter vectors
(:meth:`rlorca.policy.Policy.flat` layout) and observations come as ``(P, B, 8)``, B per
member, so each layer is one batched matrix product (``torch.baddbmm``). The function is
:meth:`rlorca.policy.Policy.__call__`'s, step for step; ``tests/test_training_twins.py``
proves that they agree to 1e-6 (float32) and 1e-12 (float64).
"""

from __future__ import annotations

import numpy as np
import torch

from rlorca.policy import HIDDEN, Policy, layer_shapes, num_params


class PolicyBatch:
    """P policies sharing ``obs_scale`` [m, m, m/s, m/s, m, m, m/s, m/s] and ``goal_clip`` [m]."""

    def __init__(
        self,
        thetas: torch.Tensor,
        obs_scale: np.ndarray,
        goal_clip: float,
        hidden: tuple[int, ...] = HIDDEN,
    ) -> None:
        assert thetas.ndim == 2 and thetas.shape[1] == num_params(hidden), thetas.shape
        self.members = int(thetas.shape[0])
        self.goal_clip = float(goal_clip)
        self.inv_scale = torch.as_tensor(1.0 / np.asarray(obs_scale, dtype=float), dtype=thetas.dtype)
        self.weights: list[torch.Tensor] = []
        self.biases: list[torch.Tensor] = []
        at = 0
        shapes = layer_shapes(hidden)
        for w_shape, b_shape in zip(shapes[0::2], shapes[1::2]):
            n_w, n_b = int(np.prod(w_shape)), int(np.prod(b_shape))
            self.weights.append(thetas[:, at : at + n_w].reshape(self.members, *w_shape))
            at += n_w
            self.biases.append(thetas[:, at : at + n_b].reshape(self.members, 1, *b_shape))
            at += n_b

    @classmethod
    def from_policy(cls, policy: Policy, dtype: torch.dtype = torch.float64) -> "PolicyBatch":
        """A population of one: ``policy`` itself."""
        theta = torch.as_tensor(policy.flat(), dtype=dtype)[None]
        return cls(theta, policy.obs_scale, policy.goal_clip, policy.hidden)

    def preprocess(self, obs: torch.Tensor) -> torch.Tensor:
        """Network input for observations ``(..., 8)``: goal clipped to ``goal_clip``, scaled."""
        goal = obs[..., 0:2]
        dist = torch.sqrt((goal * goal).sum(-1, keepdim=True))
        shrink = torch.clamp(self.goal_clip / torch.clamp(dist, min=1e-12), max=1.0)
        return torch.cat([goal * shrink, obs[..., 2:]], dim=-1) * self.inv_scale

    def preprocess_parts(self, parts: list[torch.Tensor]) -> list[torch.Tensor]:
        """:meth:`preprocess` on the 8 observation entries as separate tensors (the rollout's
        layout), returning the 8 network inputs."""
        gx, gy = parts[0], parts[1]
        dist = torch.sqrt(gx * gx + gy * gy)
        shrink = torch.clamp(self.goal_clip / torch.clamp(dist, min=1e-12), max=1.0)
        scale = self.inv_scale.tolist()
        return [gx * (shrink * scale[0]), gy * (shrink * scale[1])] + [p * c for p, c in zip(parts[2:], scale[2:])]

    def network(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised actions ``(P, B, 2)`` for network inputs ``(P, B, 8)`` (preprocessed)."""
        assert x.ndim == 3 and x.shape[0] == self.members and x.shape[2] == 8, x.shape
        h = x
        for w, b in zip(self.weights, self.biases):
            h = torch.tanh(torch.baddbmm(b, h, w))
        return h

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalised actions ``(P, B, 2)`` in [-1, 1] for observations ``(P, B, 8)``."""
        return self.network(self.preprocess(obs))

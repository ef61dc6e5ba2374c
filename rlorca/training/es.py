"""Evolution Strategies, the pure parts (Salimans et al. 2017, OpenAI's evolution-strategies-starter).

Shape suffixes: ``n`` noise pairs, ``2`` the {+, -} members of a pair, ``d`` parameters.
Each iteration evaluates ``theta + sigma eps_n`` and ``theta - sigma eps_n`` (antithetic
pairs); the returns are replaced by their centred ranks (so only the order of the members
matters: robust to outliers and to the scale of the reward) and the search gradient is
``sum_n (rank_n+ - rank_n-) eps_n / (2 n)``; Adam takes the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def compute_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks in ``[0, x.size)`` of the entries of ``x`` (ties broken by position), same shape."""
    assert x.ndim == 1
    ranks = np.empty(len(x), dtype=int)
    ranks[x.argsort(kind="stable")] = np.arange(len(x))
    return ranks


def compute_centered_ranks(x: np.ndarray) -> np.ndarray:
    """The ranks of all entries of ``x`` mapped linearly onto [-0.5, 0.5], same shape."""
    if x.size < 2:
        return np.zeros(x.shape)
    y = compute_ranks(x.ravel()).reshape(x.shape).astype(float)
    return y / (x.size - 1) - 0.5


def es_gradient(returns_n2: np.ndarray, noise_nd: np.ndarray) -> np.ndarray:
    """The search gradient ``(d,)`` (ascent direction) from the returns ``(n, 2)`` of the
    pairs ``theta +- sigma noise_nd``, by centred ranks."""
    n = noise_nd.shape[0]
    assert returns_n2.shape == (n, 2), (returns_n2.shape, noise_nd.shape)
    ranks_n2 = compute_centered_ranks(returns_n2)
    weights_n = ranks_n2[:, 0] - ranks_n2[:, 1]
    return weights_n @ noise_nd / returns_n2.size


@dataclass
class Adam:
    """Adam (Kingma & Ba 2015) on a flat parameter vector; minimises, so pass -gradient to
    climb. ``weight_decay`` adds ``weight_decay * theta`` to the step's gradient (L2)."""

    dim: int
    lr: float = 0.02
    beta1: float = 0.9
    beta2: float = 0.999
    epsilon: float = 1e-8
    weight_decay: float = 0.0

    def __post_init__(self) -> None:
        self.m_d = np.zeros(self.dim)
        self.v_d = np.zeros(self.dim)
        self.t = 0

    def step(self, theta_d: np.ndarray, grad_d: np.ndarray) -> np.ndarray:
        """The parameters after one step down ``grad_d``."""
        assert theta_d.shape == grad_d.shape == (self.dim,)
        grad_d = grad_d + self.weight_decay * theta_d
        self.t += 1
        a = self.lr * np.sqrt(1.0 - self.beta2**self.t) / (1.0 - self.beta1**self.t)
        self.m_d = self.beta1 * self.m_d + (1.0 - self.beta1) * grad_d
        self.v_d = self.beta2 * self.v_d + (1.0 - self.beta2) * grad_d * grad_d
        return theta_d - a * self.m_d / (np.sqrt(self.v_d) + self.epsilon)

    def state(self) -> dict[str, np.ndarray]:
        return {"adam_m": self.m_d.copy(), "adam_v": self.v_d.copy(), "adam_t": np.int64(self.t)}

    def load_state(self, state) -> None:
        self.m_d = np.array(state["adam_m"], dtype=float)
        self.v_d = np.array(state["adam_v"], dtype=float)
        self.t = int(state["adam_t"])

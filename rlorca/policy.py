"""The two-agent policy network (paper Sec. V-B): an 8-16-16-2 MLP, 450 parameters.

Forward pass, for one observation ``o`` (8 numbers, :mod:`rlorca.observation`)::

    g  = goal part o[0:2], shortened to at most ``goal_clip`` metres (far goals look alike)
    x  = [g, o[2:8]] / obs_scale                 # elementwise, dimensionless
    h1 = tanh(x W1 + b1)          (16)   tanh: :func:`tanh`, within 4e-16 of the true one
    h2 = tanh(h1 W2 + b2)         (16)
    u  = tanh(h2 W3 + b3)         (2)  normalised action in [-1, 1]^2

``u`` times :attr:`rlorca.dynamics.bicycle.BicycleParams.action_scale` is the physical action
(steering [rad], acceleration [m/s^2]). Weights live in a small ``.npz``; the torch twin used
for training (:mod:`rlorca.training.torch_policy`) computes the same function.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from rlorca.observation import OBS_SIZE

HIDDEN = (16, 16)
ACTION_SIZE = 2
DEFAULT_POLICY = "default.npz"  # in rlorca/policies/


# The activation, written out so that rlorca/_kernel.c computes it with the same operations
# in the same order (and so the same bits): tanh(x) = sign(x) (1 - t) / (1 + t) with
# t = exp(-2|x|) = 2^k e^r (k an integer, |r| <= ln(2) / 2), e^r by its [6/6] Pade
# approximant P(r) / P(-r), so tanh(|x|) = (P(-r) - 2^k P(r)) / (P(-r) + 2^k P(r)): one
# division, no branch and no libm call, and within 4e-16 of the true tanh everywhere (a test
# holds it to math.tanh). torch.tanh, which training uses (rlorca.training.torch_policy), is
# the same function to that accuracy.
TANH_SATURATION = 20.0  # |x| beyond which tanh(x) rounds to +-1 in double precision (from 19.06)
_LOG2E = 1.4426950408889634  # 1 / ln 2
_LN2_HI, _LN2_LO = 6.93145751953125e-1, 1.42860682030941723212e-6  # ln 2 = hi + lo, k * hi exact
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (y + this) - this is y rounded to an integer, ties to even


def tanh(x: np.ndarray) -> np.ndarray:
    """The policy's activation, tanh, as rlorca/_kernel.c computes it (see above)."""
    a = np.minimum(np.abs(x), TANH_SATURATION)  # NaN stays NaN
    y = -2.0 * a
    k = (y * _LOG2E + _ROUND) - _ROUND  # in [-58, 0]
    r = (y - k * _LN2_HI) - k * _LN2_LO
    z = r * r
    even = ((z + 840.0) * z + 75600.0) * z + 665280.0  # 665280 P(r) = even + odd
    odd = r * ((42.0 * z + 10080.0) * z + 332640.0)
    up = np.ldexp(even + odd, np.nan_to_num(k).astype(np.int64))  # 2^k P(r), exactly
    down = even - odd  # P(-r)
    return np.copysign((down - up) / (down + up), x)


def layer_shapes(hidden: tuple[int, ...] = HIDDEN) -> list[tuple[int, ...]]:
    """Shapes of W1, b1, W2, b2, ... for an MLP from OBS_SIZE through ``hidden`` to 2."""
    sizes = (OBS_SIZE, *hidden, ACTION_SIZE)
    shapes: list[tuple[int, ...]] = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:]):
        shapes += [(n_in, n_out), (n_out,)]
    return shapes


def num_params(hidden: tuple[int, ...] = HIDDEN) -> int:
    """450 for the paper's 8-16-16-2."""
    return int(sum(np.prod(s) for s in layer_shapes(hidden)))


@dataclass(frozen=True)
class Policy:
    """An MLP policy; ``layers`` alternate weight ``(n_in, n_out)`` and bias ``(n_out,)``."""

    layers: tuple[np.ndarray, ...]
    obs_scale: np.ndarray
    """Dimensionless divisor per observation entry: [m, m, m/s, m/s, m, m, m/s, m/s]."""
    goal_clip: float
    """[m] goal vectors longer than this are shortened to it before scaling."""
    metadata: dict = field(default_factory=dict, compare=False)
    """Free-form provenance (training command, seed, validation results)."""

    def __post_init__(self) -> None:
        shapes = [tuple(w.shape) for w in self.layers]
        hidden = tuple(s[1] for s in shapes[0:-2:2])
        if shapes != layer_shapes(hidden):
            raise ValueError(f"policy layers have shapes {shapes}, not those of an MLP {layer_shapes(hidden)}")
        if np.shape(self.obs_scale) != (OBS_SIZE,) or np.any(np.asarray(self.obs_scale) <= 0):
            raise ValueError(f"obs_scale must be {OBS_SIZE} positive numbers, got {self.obs_scale!r}")
        if not self.goal_clip > 0:
            raise ValueError(f"goal_clip must be positive, got {self.goal_clip!r}")
        if not all(np.all(np.isfinite(w)) for w in self.layers):
            raise ValueError("policy weights contain NaN or infinity")
        # Derived, cached for the hot path (the dataclass is frozen, hence object.__setattr__).
        object.__setattr__(self, "_inv_scale", 1.0 / np.asarray(self.obs_scale, dtype=float))
        object.__setattr__(self, "_pairs", tuple(zip(self.layers[0::2], self.layers[1::2])))
        widths = [self.layers[0].shape[0]] + [w.shape[1] for w in self.layers[0::2]]
        object.__setattr__(self, "_widths", np.array(widths, dtype=np.int64))  # for rlorca._kernel
        object.__setattr__(self, "_theta", np.ascontiguousarray(self.flat()))

    @property
    def hidden(self) -> tuple[int, ...]:
        return tuple(int(w.shape[1]) for w in self.layers[0:-2:2])

    def preprocess(self, obs: np.ndarray) -> np.ndarray:
        """The network input for observations ``(..., 8)``: goal clipped, then scaled."""
        obs = np.asarray(obs, dtype=float)
        gx, gy = obs[..., 0], obs[..., 1]
        dist = np.sqrt(gx * gx + gy * gy)
        shrink = self.goal_clip / np.maximum(dist, self.goal_clip)  # 1 inside the clip radius
        x = obs * self._inv_scale
        x[..., 0:2] *= shrink[..., None]
        return x

    @property
    def inv_scale(self) -> np.ndarray:
        """1 / ``obs_scale``."""
        return self._inv_scale

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Normalised actions ``(..., 2)`` in [-1, 1] for observations ``(..., 8)``."""
        return self.network(self.preprocess(obs))

    def network(self, x: np.ndarray) -> np.ndarray:
        """The MLP alone, on network inputs ``(..., 8)`` (observations already through
        :meth:`preprocess`); normalised actions ``(..., 2)``."""
        h = x.reshape(-1, x.shape[-1])  # one matrix product per layer, not one per batch entry
        for w, b in self._pairs:
            h = tanh(h @ w + b)
        return h.reshape(x.shape[:-1] + (h.shape[-1],))

    def flat(self) -> np.ndarray:
        """All parameters as one vector, layer by layer, row-major."""
        return np.concatenate([w.ravel() for w in self.layers])

    @classmethod
    def from_flat(
        cls,
        theta: np.ndarray,
        obs_scale: np.ndarray,
        goal_clip: float,
        hidden: tuple[int, ...] = HIDDEN,
        metadata: dict | None = None,
    ) -> "Policy":
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (num_params(hidden),):
            raise ValueError(f"expected {num_params(hidden)} parameters, got shape {theta.shape}")
        layers, at = [], 0
        for shape in layer_shapes(hidden):
            size = int(np.prod(shape))
            layers.append(theta[at : at + size].reshape(shape).copy())
            at += size
        return cls(tuple(layers), np.asarray(obs_scale, dtype=float), float(goal_clip), metadata or {})

    def save(self, path: str | Path) -> None:
        """Write the weights, the input scaling and the metadata to ``path`` (.npz)."""
        arrays = {f"layer{i}": w for i, w in enumerate(self.layers)}
        np.savez(
            path,
            obs_scale=self.obs_scale,
            goal_clip=np.float64(self.goal_clip),
            metadata=np.array(json.dumps(self.metadata, sort_keys=True)),
            **arrays,
        )

    @classmethod
    def load(cls, path: str | Path) -> "Policy":
        """Read a policy written by :meth:`save`; a damaged or foreign file raises ValueError
        naming the file, what is wrong and what a policy file holds (:data:`POLICY_FILE`)."""
        if isinstance(path, (str, os.PathLike)):
            path = Path(path)
            if not path.exists():
                raise FileNotFoundError(f"no policy file {path}")
            if not path.is_file() or not zipfile.is_zipfile(path):
                size = path.stat().st_size if path.is_file() else 0
                raise ValueError(f"{path} is not a policy file: its {size:,} bytes are not a .npz "
                                 f"archive; expected {POLICY_FILE}")
        else:  # a file object: the bytes of a policy file (an agent gets them from the world)
            if not zipfile.is_zipfile(path):
                raise ValueError(f"the policy bytes are not a .npz archive; expected {POLICY_FILE}")
            path.seek(0)
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in ("layer0", "obs_scale", "goal_clip") if k not in data.files]
                if missing:
                    held = ", ".join(data.files[:8]) or "nothing"
                    raise ValueError(f"it has no {', '.join(missing)} (it holds {held})")
                n = sum(1 for k in data.files if k.startswith("layer"))
                layers = tuple(np.asarray(data[f"layer{i}"], dtype=float) for i in range(n))
                obs_scale = np.asarray(data["obs_scale"], dtype=float)
                goal_clip = float(data["goal_clip"])
                metadata = json.loads(str(data["metadata"])) if "metadata" in data.files else {}
            return cls(layers, obs_scale, goal_clip, metadata)
        except (KeyError, ValueError, TypeError, OSError, EOFError, IndexError, zipfile.BadZipFile) as exc:
            # KeyError: layer numbers with a gap; TypeError: an array that is not numbers
            raise ValueError(f"{path} is not a policy file: {exc}; expected {POLICY_FILE}") from None


POLICY_FILE = ("a .npz archive (numpy.savez) holding layer0, layer1, ... (the MLP's weights "
               f"and biases, {OBS_SIZE} inputs to {ACTION_SIZE} outputs), obs_scale ({OBS_SIZE} "
               "positive numbers), goal_clip and metadata, as `swarm train` writes")
"""What :meth:`Policy.load` expects, for its messages."""


def default_policy_path(dynamics: str = "bicycle") -> Path:
    """The policy shipped in the package for the robot model ``dynamics``: the bicycle's is
    rlorca/policies/default.npz (the paper's robot), another model's
    rlorca/policies/<model>.npz (``swarm train --dynamics``; it may be missing)."""
    name = DEFAULT_POLICY if dynamics == "bicycle" else f"{dynamics}.npz"
    return Path(str(resources.files("rlorca") / "policies" / name))


def load_policy(path: str | Path | None = None) -> Policy:
    """The policy at ``path``, or the shipped one when ``path`` is None."""
    if path is None:
        path = default_policy_path()
        if not path.exists():
            raise FileNotFoundError(
                f"no shipped policy at {path}; train one with `swarm train` and pass it with --policy"
            )
    return Policy.load(path)

"""Fixtures shared by the rlorca core tests."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca.policy import Policy, layer_shapes, num_params

# [m, m, m/s, m/s, m, m, m/s, m/s] the input scaling of the random test policies
TEST_OBS_SCALE = np.array([5.0, 5.0, 1.0, 1.0, 5.0, 5.0, 1.0, 1.0])
TEST_GOAL_CLIP = 5.0  # [m]


@pytest.fixture
def make_policy():
    """``make_policy(seed)``: a random 8-16-16-2 policy whose outputs vary over the input
    range (weights ~ N(0, 1), so the tanh layers are neither saturated nor linear)."""

    def build(seed: int = 0) -> Policy:
        theta = np.random.default_rng(seed).normal(0.0, 1.0, num_params())
        return Policy.from_flat(theta, TEST_OBS_SCALE, TEST_GOAL_CLIP)

    return build


@pytest.fixture
def goal_seeker():
    """A hand-wired policy that steers at its goal and speeds up when the goal is ahead, with
    a little seeded noise on every weight; it ignores neighbours (so without the safety layer
    it drives into them)."""
    rng = np.random.default_rng(0)
    layers = [rng.normal(0.0, 0.1, shape) for shape in layer_shapes()]
    layers[0][1, 0] += 3.0  # local goal_y -> first hidden unit
    layers[0][0, 1] += 3.0  # local goal_x -> second hidden unit
    layers[2][0, 0] += 3.0
    layers[2][1, 1] += 3.0
    layers[4][0, 0] += 3.0  # -> steering: towards the side the goal is on
    layers[4][1, 1] += 1.0  # -> acceleration: positive while the goal is ahead
    layers[5][1] += 0.3
    return Policy(tuple(layers), TEST_OBS_SCALE, TEST_GOAL_CLIP)

"""Fixtures shared by the rlorca core tests."""

from __future__ import annotations

import numpy as np
import pytest

from rlorca.policy import Policy, num_params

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

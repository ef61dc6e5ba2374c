"""The 8-16-16-2 policy: size, forward pass by hand, .npz round trip, damaged files."""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest

from rlorca.policy import Policy, layer_shapes, load_policy, num_params

OBS_SCALE = np.array([5.0, 5.0, 1.0, 1.0, 5.0, 5.0, 1.0, 1.0])  # [m, m, m/s, m/s, m, m, m/s, m/s]
GOAL_CLIP = 5.0  # [m]


def test_the_paper_network_has_450_parameters():
    assert num_params() == 450  # (8*16 + 16) + (16*16 + 16) + (16*2 + 2)
    assert layer_shapes() == [(8, 16), (16,), (16, 16), (16,), (16, 2), (2,)]


def test_flat_round_trip(make_policy):
    policy = make_policy(1)
    again = Policy.from_flat(policy.flat(), policy.obs_scale, policy.goal_clip)
    np.testing.assert_array_equal(again.flat(), policy.flat())
    assert policy.hidden == (16, 16)


def test_forward_pass_by_hand():
    # Zero weights: the output is tanh of the last bias whatever the input.
    theta = np.zeros(450)
    theta[-2:] = [math.atanh(0.5), math.atanh(-0.25)]
    policy = Policy.from_flat(theta, OBS_SCALE, GOAL_CLIP)
    np.testing.assert_allclose(policy(np.random.default_rng(0).normal(size=(3, 8))), [[0.5, -0.25]] * 3)


def test_forward_pass_matches_an_explicit_mlp(make_policy):
    policy = make_policy(2)
    obs = np.array([1.0, -2.0, 0.3, 0.1, 0.5, 0.7, -0.2, 0.4])  # goal within the clip
    w1, b1, w2, b2, w3, b3 = policy.layers
    x = obs / policy.obs_scale
    expected = np.tanh(np.tanh(np.tanh(x @ w1 + b1) @ w2 + b2) @ w3 + b3)
    np.testing.assert_allclose(policy(obs), expected, rtol=1e-14)


def test_far_goals_look_alike(make_policy):
    policy = make_policy(3)
    near, far = np.zeros(8), np.zeros(8)
    near[:2] = [0.6 * policy.goal_clip, 0.8 * policy.goal_clip]  # exactly at the clip, same direction
    far[:2] = [60.0, 80.0]
    np.testing.assert_allclose(policy(far), policy(near), rtol=1e-14)


def test_outputs_stay_in_the_unit_box(make_policy):
    policy = make_policy(4)
    obs = np.random.default_rng(1).normal(scale=100.0, size=(1000, 8))
    out = policy(obs)
    assert out.shape == (1000, 2)
    assert np.all(np.abs(out) <= 1.0)


def test_save_and_load_round_trip(make_policy, tmp_path):
    policy = Policy.from_flat(make_policy(5).flat(), OBS_SCALE, GOAL_CLIP,
                              metadata={"seed": 5, "note": "test"})
    path = tmp_path / "policy.npz"
    policy.save(path)
    loaded = load_policy(path)
    obs = np.random.default_rng(2).normal(size=(50, 8))
    np.testing.assert_array_equal(loaded(obs), policy(obs))
    np.testing.assert_array_equal(loaded.obs_scale, policy.obs_scale)
    assert loaded.goal_clip == policy.goal_clip
    assert loaded.metadata == {"seed": 5, "note": "test"}


def _damage_truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _damage_empty(path):
    path.write_bytes(b"")


def _damage_garbage(path):
    path.write_bytes(b"this is not a policy\n" * 10)


def _damage_missing_key(path):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "obs_scale"}
    np.savez(path, **arrays)


def _damage_wrong_shape(path):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["layer2"] = arrays["layer2"][:, :5]
    np.savez(path, **arrays)


def _damage_nan(path):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["layer0"][0, 0] = np.nan
    np.savez(path, **arrays)


def _damage_pickled(path):
    np.savez(path, layer0=np.array([object()], dtype=object))


def _damage_corrupt_member(path):
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("layer0.npy", b"\x93NUMPY garbage")


@pytest.mark.parametrize(
    "damage",
    [_damage_truncate, _damage_empty, _damage_garbage, _damage_missing_key, _damage_wrong_shape, _damage_nan,
     _damage_pickled, _damage_corrupt_member],
)
def test_damaged_file_raises_a_helpful_value_error(make_policy, tmp_path, damage):
    path = tmp_path / "policy.npz"
    make_policy(6).save(path)
    damage(path)
    with pytest.raises(ValueError) as info:
        Policy.load(path)
    message = str(info.value)
    assert "polic" in message, f"the message should say what is wrong: {message!r}"


def test_missing_file_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_policy(tmp_path / "nope.npz")


def test_bad_constructions_are_rejected():
    with pytest.raises(ValueError, match="450"):
        Policy.from_flat(np.zeros(449), OBS_SCALE, GOAL_CLIP)
    with pytest.raises(ValueError, match="obs_scale"):
        Policy.from_flat(np.zeros(450), -OBS_SCALE, GOAL_CLIP)
    with pytest.raises(ValueError, match="goal_clip"):
        Policy.from_flat(np.zeros(450), OBS_SCALE, 0.0)


def test_the_activation_is_tanh_to_the_last_bits():
    # rlorca.policy.tanh (the activation both the reference and rlorca/_kernel.c compute, a
    # Pade form) against libm's tanh: within 4e-16 on a dense grid through the whole range,
    # odd, saturated at +-1, NaN through; so torch.tanh (training) is the same function.
    from rlorca.policy import tanh

    x = np.concatenate([np.linspace(-25.0, 25.0, 400_001), np.geomspace(1e-300, 30.0, 20_000)])
    x = np.concatenate([x, -x])
    expected = np.array([math.tanh(v) for v in x[::7]])
    assert np.max(np.abs(tanh(x[::7]) - expected)) <= 4e-16
    assert np.max(np.abs(tanh(x) - np.tanh(x))) <= 4e-16
    np.testing.assert_array_equal(tanh(-x), -tanh(x))
    special = tanh(np.array([0.0, -0.0, 19.1, 1e300, np.inf, -np.inf, np.nan]))
    np.testing.assert_array_equal(special[:-1], [0.0, -0.0, 1.0, 1.0, 1.0, -1.0])
    assert math.copysign(1.0, special[1]) < 0 and np.isnan(special[-1])

"""Config loading, overrides and validation: bad values fail with the key and the range."""

from __future__ import annotations

import pytest

from psrl_jax.config import ConfigError, HParams, conv_output_size, make_config, parse_overrides


def test_env_yaml_gives_defaults_and_overrides_win():
    config = make_config("pendulum", overrides={"lr": 1e-3})
    assert config.algo == "ppo" and config.env == "pendulum" and config.lr == 1e-3
    assert make_config("cartpole").algo == "ddqn"


def test_overrides_are_read_as_yaml():
    assert parse_overrides(["lr=5e-4", "conv=[[16, 8, 4]]", "method=e2e", "k=2"]) == {
        "lr": 5e-4, "conv": [[16, 8, 4]], "method": "e2e", "k": 2}
    with pytest.raises(ConfigError, match="key=value"):
        parse_overrides(["lr"])


@pytest.mark.parametrize("overrides,message", [
    ({"gama": 0.9}, r"unknown config key 'gama' \(did you mean 'gamma'\?\); valid keys: env, method"),
    ({"lr": "fast"}, "'lr' must be float"),
    ({"num_envs": 2.5}, "'num_envs' must be int"),
    ({"last_action": 1}, "'last_action' must be bool"),
    ({"lr": -1.0}, r"lr must be in \[0.0, 1.0\]; got -1.0"),
    ({"k": -1}, "k must be >= 0; got -1"),
    ({"k": 5, "k_max": 4}, r"k must be in \[0, k_max=4\]; got 5"),
    ({"method": "psrl2"}, "method must be one of psrl, e2e-bottleneck, e2e, true-state"),
    ({"image_size": 24}, r"image_size 24 is too small for conv .*use image_size >= 36"),
    ({"algo": "ddqn"}, "ddqn needs discrete actions"),
    ({"state_scale": [1.0, 2.0]}, "state_scale must have 3 entries"),
    ({"minibatches": 3}, "minibatches"),
])
def test_bad_values_name_the_key_and_the_allowed_values(overrides, message):
    with pytest.raises(ConfigError, match=message):
        make_config("pendulum", overrides=overrides)


@pytest.mark.parametrize("overrides,message", [
    ({"num_envs": 32, "buffer_size": 150, "batch_size": 32}, r"buffer_size \(150\) must be >= \(frame_stack \+ 1\) x num_envs = 160"),
    ({"num_envs": 32, "learning_starts": 40}, r"learning_starts \(40\) must be >= 2 x num_envs = 64"),
    ({"num_envs": 32, "keep_terminal": 16}, r"keep_terminal \(16\) must be 0 or >= num_envs \(32\)"),
])
def test_bad_replay_sizes_name_the_bound(overrides, message):
    with pytest.raises(ConfigError, match=message):
        make_config("cartpole", overrides=overrides)


def test_unknown_env_lists_the_envs():
    with pytest.raises(ConfigError, match="unknown env 'pong'; valid envs: cartpole"):
        make_config("pong")


def test_conv_output_size_by_hand():
    assert conv_output_size(64, ((32, 8, 4), (64, 4, 2), (64, 3, 1))) == 4  # 64 -> 15 -> 6 -> 4
    assert conv_output_size(36, ((32, 8, 4), (64, 4, 2), (64, 3, 1))) == 1


def test_hparams_force_beta_to_zero_for_unsupervised_methods():
    assert float(HParams.from_config(make_config("cartpole", overrides={"method": "e2e-bottleneck"})).beta) == 0.0
    assert float(HParams.from_config(make_config("cartpole", overrides={"beta": 2.0})).beta) == 2.0

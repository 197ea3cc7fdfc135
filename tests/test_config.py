"""Config loading, overrides and validation: bad values fail with the key and the range."""

from __future__ import annotations

import pytest
import yaml

from psrl_jax import reproduction
from psrl_jax.config import ConfigError, HParams, conv_output_size, make_config, parse_overrides, to_dict
from psrl_jax.run_folder import RunFolder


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


def test_a_methods_section_sets_values_for_the_method_that_runs(tmp_path):
    """Top level < the running method's section < overrides; the other methods' sections do nothing."""
    path = tmp_path / "c.yaml"
    path.write_text("lr: 5.0e-4\ngamma: 0.99\nmethods:\n  e2e: {lr: 1.0e-3}\n  true-state: {lr: 2.0e-3, gamma: 0.98}\n")
    assert make_config("cartpole", str(path)).lr == 5e-4  # psrl, the default method, has no section
    e2e = make_config("cartpole", str(path), {"method": "e2e"})
    assert (e2e.lr, e2e.gamma) == (1e-3, 0.99)
    assert (make_config("cartpole", str(path), {"method": "true-state"}).gamma) == 0.98
    assert make_config("cartpole", str(path), {"method": "e2e", "lr": 3e-4}).lr == 3e-4  # --set wins


@pytest.mark.parametrize("section,message", [
    ("methods: 3", "'methods' must map methods to their values"),
    ("methods: {nope: {lr: 1.0}}", "methods: unknown method 'nope'; valid methods: psrl,"),
    ("methods: {e2e: {lrr: 1.0}}", "unknown config key 'lrr' (did you mean 'lr'?)"),
    ("methods: {e2e: 0.1}", "methods: e2e's values must be a mapping of keys"),
    ("methods: {e2e: {method: psrl}}", "methods: e2e cannot set 'method'"),
])
def test_a_bad_methods_section_names_the_file_and_the_problem(section, message, tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(f"lr: 5.0e-4\n{section}\n")
    with pytest.raises(ConfigError, match="c.yaml") as e:
        make_config("cartpole", str(path))
    assert message in str(e.value)


def test_cells_may_differ_in_the_keys_their_env_sets_per_method(tmp_path, monkeypatch):
    """merge sets an env's cells side by side: a key of the env config's methods section may differ
    between them, any other key may not."""
    monkeypatch.setattr(reproduction, "method_keys", lambda env: {"lr"})
    folders = []
    for name, lr, gamma in (("a", 1e-3, 0.99), ("b", 2e-3, 0.99), ("c", 1e-3, 0.98)):
        folder = RunFolder(tmp_path / name)
        folder.path.mkdir()
        config = make_config("cartpole", overrides={"lr": lr, "gamma": gamma})
        (folder.path / "config.yaml").write_text(yaml.safe_dump(to_dict(config)))
        folders.append(folder)
    monkeypatch.setattr(RunFolder, "read_agents", lambda self: [{"seed": 0}])
    a, b, c = (reproduction._experiment(f) for f in folders)
    assert a == b and a != c

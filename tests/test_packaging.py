"""The package as a user meets it: its version, its config keys, the committed configs it ships, and a
checkout used without installing it. (.ci/check-wheel installs the wheel outside the checkout.)"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import psrl_jax
from psrl_jax import config as config_module, train
from psrl_jax.config import FIELDS, ConfigError, make_config

ROOT = Path(__file__).resolve().parent.parent


def test_version_and_list_keys(capsys):
    with pytest.raises(SystemExit) as done:
        train.main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out == f"psrl-jax {psrl_jax.__version__}\n"
    with pytest.raises(SystemExit):
        train.main(["--list-keys"])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(FIELDS)  # every key, in the Config's order
    assert next(line for line in lines if line.startswith("lr ")).split()[1:4] == ["0.00025", "(in", "[0.0,"]


def test_the_committed_configs_ship_in_the_package():
    shipped = config_module.committed_configs()
    assert set(shipped) == {p.stem for p in (ROOT / "configs").glob("*.yaml")}
    assert make_config("cartpole").keep_terminal == 1000  # configs/cartpole.yaml's, not the default 0


def test_an_env_without_a_committed_config_is_refused(monkeypatch):
    monkeypatch.setattr(config_module, "committed_configs", lambda: {})
    with pytest.raises(ConfigError, match=r"no committed config for env 'pendulum'.*give one with --config FILE"):
        make_config("pendulum")


@pytest.mark.parametrize("text,where", [("{{{", "line 1, column 4"), ("lr: [1, 2\n", "line 2, column 1")])
def test_a_config_that_is_not_yaml_is_one_line(tmp_path, capsys, text, where):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert train.main(["--env", "cartpole", "--config", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: config file '{path}' is not valid YAML at {where}: ") and err.count("\n") == 1


def test_a_checkout_runs_without_being_installed(tmp_path):
    """PYTHONPATH=. on a checkout: psrl_jax.envs and psrl_jax.configs come from envs/ and configs/."""
    script = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f)]\n"
              "import psrl_jax.envs, psrl_jax.config as c\n"
              "print(psrl_jax.envs.__file__); print(c.make_config('cartpole').keep_terminal)")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == [str(ROOT / "envs" / "__init__.py"), "1000"]

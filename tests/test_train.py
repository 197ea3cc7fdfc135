"""Training end to end on tiny configs: seeds, the vmapped K axis, the CLI and its outputs.

Each run compiles one program (about 10-20 s on a CI CPU), so the tests share few.
"""

from __future__ import annotations

import csv
import json
import re

import jax
import numpy as np
import pytest
from conftest import TINY_DDQN, TINY_PPO, sets, train_agents

from psrl_jax import checkpoint, train
from psrl_jax.config import make_config


@pytest.fixture(scope="module")
def k_grid_run():
    config = make_config("cartpole", overrides=TINY_DDQN)
    return config, train_agents(config, {"k": [0, 2]}, seeds=2)


def _agent(result, k, seed):
    return next(i for i, a in enumerate(result.agents) if a["k"] == k and a["seed"] == seed)


def test_vmapped_seeds_differ(k_grid_run):
    _, result = k_grid_run
    m = result.metrics
    a, b = _agent(result, 0, 0), _agent(result, 0, 1)
    assert not np.allclose(m["train_td_loss"][a], m["train_td_loss"][b])
    params = result.state.params
    leaf = jax.tree.leaves(params)[0]
    assert not np.allclose(leaf[a], leaf[b])


def test_a_vmapped_k_axis_equals_separate_runs(k_grid_run):
    config, grid = k_grid_run
    alone = train_agents(config, {"k": [2]}, seeds=1)
    i = _agent(grid, 2, 0)
    for name in ("train_td_loss", "train_state_mse", "return", "state_mse", "env_steps"):
        np.testing.assert_allclose(grid.metrics[name][i], alone.metrics[name][0], rtol=1e-4, err_msg=name)
    # K changes the agent: K = 0 and K = 2 from the same seed learn differently.
    assert not np.allclose(grid.metrics["train_td_loss"][_agent(grid, 0, 0)], grid.metrics["train_td_loss"][i])


def test_state_mse_is_measured_in_raw_units(k_grid_run):
    _, result = k_grid_run
    m = result.metrics
    assert m["state_mse_dims"].shape == (4, 2, 4)
    np.testing.assert_allclose(m["state_mse"], m["state_mse_dims"].mean(-1), rtol=1e-6)
    assert np.all(np.isfinite(m["state_mse"])) and np.all(m["return"] >= 8)  # CartPole lasts >= 8 steps


def test_cli_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    assert train.main(["--env", "pendulum", "--seeds", "2", "--beta", "0,1", "--out", str(out), "--no-progress",
                       *sets(TINY_PPO)]) == 0
    printed = capsys.readouterr().out
    assert "final return" in printed and "env steps/s" in printed
    config = make_config(config_file=out / "config.yaml")
    assert config.env == "pendulum" and config.algo == "ppo" and config.total_steps == 64
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert len(rows) == 4 * 2  # 2 betas x 2 seeds, 2 evaluations each
    assert {r["beta"] for r in rows} == {"0.0", "1.0"} and {"return", "env_steps"} <= set(rows[0])
    dims = [float(rows[0][f"state_mse_{d}"]) for d in ("cos_theta", "sin_theta", "theta_dot")]
    np.testing.assert_allclose(np.mean(dims), float(rows[0]["state_mse"]), rtol=1e-4)  # the named columns make up the whole
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state_names"] == ["cos theta", "sin theta", "theta_dot"]
    assert [(s["beta"], s["seeds"]) for s in summary["summary"]] == [(0.0, 2), (1.0, 2)]
    assert (out / "curves.png").stat().st_size > 10_000
    assert json.loads((out / "checkpoint" / "group-000" / "progress.json").read_text()) == {"evals_done": 2}
    restored = checkpoint.restore(out / "checkpoint" / "group-000" / "evals-0002")
    assert {"params", "opt_state", "env_state", "key", "env_steps"} <= set(restored)
    assert all(leaf.shape[0] == 4 for leaf in jax.tree.leaves(restored["params"]))  # every agent
    np.testing.assert_array_equal(restored["env_steps"], [64] * 4)


@pytest.mark.parametrize("args,message", [
    (["--env", "pong"], "unknown env 'pong'; valid envs: cartpole"),
    (["--env", "cartpole", "--method", "magic"], "method must be one of psrl, e2e-bottleneck, e2e, true-state"),
    (["--env", "cartpole", "--k", "-1"], r"k must be"),
    (["--env", "cartpole", "--k", "0,9"], r"k must be in \[0, k_max=4\]; got 9"),
    (["--env", "cartpole", "--seeds", "0"], "--seeds must be >= 1; got 0"),
    (["--env", "cartpole", "--set", "lrate=0.1"], "unknown config key 'lrate'"),
    (["--env", "cartpole", "--method", "e2e", "--beta", "1"], "--beta has no effect with method e2e"),
    (["--env", "cartpole", "--method", "true-state", "--k", "2"], "--k has no effect with method true-state"),
])
def test_bad_input_exits_with_a_one_line_error(args, message, capsys):
    assert train.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1
    assert re.search(message, err)


def test_lr_decay_scales_adams_first_step_by_hand():
    """Adam's first step moves each parameter by lr_t * g / (|g| + eps), so the largest move is
    lr_t = lr * (1 - lr_decay * env_steps / total_steps) at the step it is taken."""
    from psrl_jax import ddqn
    from psrl_jax.config import HParams

    # 8 envs, 16 steps of prefill, then one update (at 24 env steps) before the only evaluation.
    config = make_config("cartpole", overrides={**TINY_DDQN, "num_envs": 8, "num_evals": 1, "total_steps": 31,
                                                "lr": 1e-3, "lr_decay": 0.5})
    reports = []
    trainer = ddqn.make_train(config, progress=lambda i, m: reports.append((int(i), float(m["env_steps"]))))
    assert trainer.updates_per_eval == 1
    hp = HParams.from_config(config)
    before = trainer.init(jax.random.PRNGKey(0), hp)
    after, _ = trainer.run(before, hp, 0, 1)
    assert reports == [(0, 24)]  # the in-scan callback reports the evaluation, after 16 + 8 env steps
    step = max(float(np.max(np.abs(a - b))) for a, b in zip(jax.tree.leaves(after.params), jax.tree.leaves(before.params)))
    np.testing.assert_allclose(step, 1e-3 * (1 - 0.5 * 24 / 31), rtol=1e-3)

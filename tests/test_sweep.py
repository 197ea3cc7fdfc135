"""Sweeps: a grid point equals a single run with its hyperparameters; refusals; the CLI's outputs.

The sweep (one CLI run, shared) and the single run compile one program each (about 10-20 s
on a CI CPU); every other test reads their outputs or fails before anything compiles.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY_DDQN, TINY_PPO, sets, train_agents

from psrl_jax import grid_search, sweep
from psrl_jax.config import ConfigError, HParams, make_config
from psrl_jax.jaxpr_use import used_inputs

SWEEPABLE = ", ".join(HParams.__dataclass_fields__)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """2 lr x 2 gamma x seeds 3 and 4: 8 agents, one program. -> (folder, printed output)."""
    out = tmp_path_factory.mktemp("sweep") / "run"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = sweep.main(["--env", "cartpole", "--grid", "lr=3e-4,1e-3", "--grid", "gamma=0.9,0.99", "--seeds", "2",
                           "--seed", "3", "--out", str(out), "--no-progress", *sets(TINY_DDQN)])
    assert code == 0
    return out, printed.getvalue()


def _rows(path, **match):
    return [r for r in csv.DictReader(open(path)) if all(r[k] == v for k, v in match.items())]


def test_a_grid_point_equals_a_single_run(swept):
    out, _ = swept
    config = make_config("cartpole", overrides={**TINY_DDQN, "lr": 3e-4, "gamma": 0.9})
    alone = train_agents(config, seeds=1, base_seed=4).metrics
    rows = _rows(out / "metrics.csv", lr="0.0003", gamma="0.9", seed="4")
    assert [r["eval"] for r in rows] == ["0", "1"]
    for name in ("train_td_loss", "train_state_mse", "return", "state_mse", "env_steps"):
        np.testing.assert_allclose([float(r[name]) for r in rows], alone[name][0], rtol=1e-4, err_msg=name)
    (row,) = _rows(out / "sweep.csv", lr="0.0003", gamma="0.9", seed="4")
    expected = [alone["return"][0, -1], alone["return"][0].mean(), alone["state_mse"][0, -1]]
    np.testing.assert_allclose([float(row[c]) for c in ("final_return", "auc", "final_state_mse")], expected, rtol=1e-4)
    # the swept value changes the agent: the same seed at lr = 1e-3 learns differently
    other = _rows(out / "metrics.csv", lr="0.001", gamma="0.9", seed="4")
    assert not np.allclose([float(r["train_td_loss"]) for r in other], alone["train_td_loss"][0])


def test_cli_writes_the_sweep_outputs(swept):
    out, printed = swept
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert list(rows[0]) == ["lr", "gamma", "seed", "final_return", "auc", "final_state_mse"]
    assert len(rows) == 8 and {(r["lr"], r["gamma"]) for r in rows} == {("0.0003", "0.9"), ("0.0003", "0.99"),
                                                                       ("0.001", "0.9"), ("0.001", "0.99")}
    assert {r["seed"] for r in rows} == {"3", "4"}
    means = {}
    for r in rows:
        means.setdefault((float(r["lr"]), float(r["gamma"])), []).append(float(r["final_return"]))
    ranked = sorted(means, key=lambda p: -np.mean(means[p]))
    table = [line.split() for line in printed.splitlines() if re.match(r"\s+\d+\s+0\.0", line)]
    assert [(float(t[1]), float(t[2])) for t in table] == ranked  # ranked by mean final return
    assert "rank" in printed and "AUC" in printed and "best.yaml" in printed
    best = make_config(config_file=out / "best.yaml")
    assert (best.lr, best.gamma) == ranked[0]
    # every other key as in the sweep's config.yaml
    assert best.replace(lr=1.0, gamma=1.0) == make_config(config_file=out / "config.yaml").replace(lr=1.0, gamma=1.0)
    assert (out / "sweep.png").stat().st_size > 10_000 and (out / "curves.png").is_file()
    assert json.loads((out / "sweep.json").read_text()) == {"grid": {"lr": [0.0003, 0.001], "gamma": [0.9, 0.99]}}
    assert len(json.loads((out / "run.json").read_text())["agents"]) == 8  # what train --resume needs
    assert len(json.loads((out / "summary.json").read_text())["summary"]) == 4


@pytest.mark.parametrize("args,message", [
    (["--grid", "image_size=16,32"], f"cannot sweep 'image_size': it is fixed when the program is compiled.*; "
                                     f"sweepable keys: {SWEEPABLE}$"),
    (["--grid", "hidden=16"], "cannot sweep 'hidden'"),
    (["--grid", "gama=0.9"], rf"unknown key 'gama' \(did you mean 'gamma'\?\); sweepable keys: {SWEEPABLE}$"),
    (["--grid", "k=0,9"], r"k must be in \[0, k_max=4\]; got 9"),
    (["--grid", "lr=1e-3,fast"], "'lr' must be float"),
    (["--grid", "lr=1e-3", "--grid", "lr=1e-2"], "given twice"),
    (["--grid", "lr"], "--grid expects KEY=V1,V2"),
    (["--seeds", "2"], "nothing to sweep"),
    (["--method", "e2e", "--grid", "beta=0,1"], "beta has no effect on cartpole with method e2e"),
    (["--grid", "clip=0.1,0.2"], "clip has no effect on cartpole with method psrl and algo ddqn"),
])
def test_bad_grids_exit_with_a_one_line_error(args, message, capsys):
    assert sweep.main(["--env", "cartpole", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1
    assert re.search(message, err), err


def test_the_python_call_refuses_before_compiling():
    with pytest.raises(ConfigError, match=f"cannot sweep 'num_envs'.*sweepable keys: {SWEEPABLE}"):
        grid_search.sweep("cartpole", {"num_envs": [2, 4]}, seeds=2)


@pytest.mark.parametrize("env,method,tiny,expected", [
    # DDQN reads the epsilon schedule and the Huber delta, PPO the entropy bonus and the clip; only
    # methods with a latent head read k, with a supervised loss beta, two-stage ones pretrain_frac
    ("cartpole", "psrl", TINY_DDQN, "k beta lr lr_decay gamma huber_delta eps_end eps_decay_steps"),
    ("cartpole", "e2e", TINY_DDQN, "lr lr_decay gamma huber_delta eps_end eps_decay_steps"),
    ("pendulum", "psrl", TINY_PPO, "k beta lr lr_decay gamma ent_coef clip"),
    ("pendulum", "appo", TINY_PPO, "lr lr_decay gamma ent_coef clip"),
    ("pendulum", "policy-first", TINY_PPO, "k beta lr lr_decay gamma ent_coef clip pretrain_frac"),
])
def test_the_effective_keys_are_the_hyperparameters_the_algorithm_reads(env, method, tiny, expected):
    config = make_config(env, overrides={**tiny, "method": method})
    assert grid_search.effective_keys(config) == expected.split()


def test_used_inputs_sees_through_scan_while_and_cond():
    """By hand: a feeds the output through a scan's carry; b only a carry that nothing reads; c the
    while loop's bound; d a cond branch; e nothing."""
    def f(a, b, c, d, e):
        def body(carry, _):
            x, unread = carry
            return (x + 1.0, unread * b), None

        (x, _), _ = jax.lax.scan(body, (a, jnp.float32(0)), None, length=3)
        n = jax.lax.while_loop(lambda i: i < c, lambda i: i + 1, 0)
        y = jax.lax.cond(n > 2, lambda v: v * d, lambda v: v, x)
        del e
        return y

    args = (jnp.float32(1), jnp.float32(2), jnp.int32(3), jnp.float32(4), jnp.float32(5))
    assert used_inputs(jax.make_jaxpr(f)(*args)) == [True, False, True, True, False]

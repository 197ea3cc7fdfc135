"""The baselines and ablations: the two-stage switch, what stays frozen after it, and every
method from the CLI on a tiny budget."""

from __future__ import annotations

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY_DDQN, TINY_PPO, sets

from psrl_jax import train
from psrl_jax.config import HParams, make_config
from psrl_jax.evaluate import make_evaluate
from psrl_jax.methods import METHODS, phase
from psrl_jax.trainers import make_trainer


@pytest.mark.parametrize("progress,expected", [
    # (rl weight, supervised weight, heads read s, torso frozen, heads frozen) for
    # repr-first and policy-first with the switch at 0.25
    (0.0, [(0, 1, False, False, False), (1, 0, True, False, False)]),
    (0.2499, [(0, 1, False, False, False), (1, 0, True, False, False)]),
    (0.25, [(1, 0, False, True, False), (0, 1, False, False, True)]),
    (0.9, [(1, 0, False, True, False), (0, 1, False, False, True)]),
])
def test_two_stage_phases_switch_at_pretrain_frac(progress, expected):
    for name, want in zip(("repr-first", "policy-first"), expected):
        p = phase(METHODS[name], jnp.float32(0.25), jnp.float32(progress))
        got = (float(p.rl), float(p.supervised), bool(p.state_input), bool(p.freeze_torso), bool(p.freeze_heads))
        assert got == want, name
    psrl = phase(METHODS["psrl"], jnp.float32(0.25), jnp.float32(progress))
    assert (float(psrl.rl), float(psrl.supervised), bool(psrl.freeze_torso), bool(psrl.freeze_heads)) == (1, 1, 0, 0)


def _split(params):
    """-> (torso leaves, head leaves) as numpy arrays."""
    torso = jax.tree.leaves(params["params"]["torso"])
    heads = jax.tree.leaves({k: v for k, v in params["params"].items() if k != "torso"})
    return [np.asarray(x) for x in torso], [np.asarray(x) for x in heads]


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("env,method,tiny", [("cartpole", "repr-first", TINY_DDQN), ("pendulum", "policy-first", TINY_PPO)])
def test_the_pretrained_part_stays_frozen_after_the_switch(env, method, tiny):
    """Switch at 50% of four evaluation segments: the first is all pretraining, the last two
    all after the switch."""
    config = make_config(env, overrides={**tiny, "method": method, "num_evals": 4})
    trainer = make_trainer(config)
    hp = HParams.from_config(config, pretrain_frac=0.5)
    run = jax.jit(trainer.run, static_argnums=3)
    states = [jax.jit(trainer.init)(jax.random.key(0), hp)]
    for i in range(4):
        states.append(run(states[-1], hp, i, 1)[0])
    steps = [int(s.env_steps) for s in states]
    assert steps[1] <= 0.5 * config.total_steps <= steps[2]
    (t0, h0), (t1, h1), (t2, h2), _, (t4, h4) = [_split(s.params) for s in states]
    if method == "repr-first":  # g (the torso) learns first, then is frozen while RL trains the heads
        assert not _same(t0, t1) and _same(h0, h1)
        assert _same(t2, t4) and not _same(h2, h4)
    else:  # pi~ (the heads) learns on s first, then is frozen while g learns to feed it
        assert _same(t0, t1) and not _same(h0, h1)
        assert _same(h2, h4) and not _same(t2, t4)


@pytest.mark.parametrize("env,tiny", [("cartpole", TINY_DDQN), ("pendulum", TINY_PPO)])
def test_policy_first_is_scored_acting_from_pixels_while_it_pretrains(env, tiny):
    """Its "return" is pi~ on g(o) even while its acting policy reads s; the acting policy's is
    "return_on_s", on the same episodes. Each is checked against the acting policy of the same
    parameters evaluated before the switch (reads s) and after it (reads g)."""
    config = make_config(env, overrides={**tiny, "method": "policy-first", "num_evals": 2})
    trainer = make_trainer(config)
    pre, post = (HParams.from_config(config, pretrain_frac=f) for f in (1.0, 0.0))
    state, m = jax.jit(trainer.run, static_argnums=3)(jax.jit(trainer.init)(jax.random.key(0), pre), pre, 0, 1)
    env_ = config.make_env(True)
    evaluate = make_evaluate(env_, config.eval_envs, config.scale_for(env_.state_size), True)
    key = jax.random.fold_in(state.eval_key, 0)
    on_s, on_g = (evaluate(trainer.policy(state.params, hp, state.env_steps), key)["return"] for hp in (pre, post))
    assert abs(float(on_s) - float(on_g)) > 1e-2 * abs(float(on_g))  # the two inputs act differently
    # other programs than the training's: on Pendulum's 200 continuous steps they part in the 5th digit
    assert float(m["return_on_s"][0]) == pytest.approx(float(on_s), rel=1e-3)
    assert float(m["return"][0]) == pytest.approx(float(on_g), rel=1e-3)
    psrl = make_trainer(make_config(env, overrides={**tiny, "num_evals": 2}))
    assert "return_on_s" not in jax.eval_shape(lambda: psrl.run(psrl.init(jax.random.key(0), pre), pre, 0, 1))[1]


@pytest.mark.parametrize("env,method,extra,tiny", [
    ("cartpole", "adqn", [], TINY_DDQN),
    ("pendulum", "appo", [], TINY_PPO),
    ("cartpole", "repr-first", ["--pretrain-frac", "0.5,0.25"], TINY_DDQN),
    ("pendulum", "policy-first", ["--pretrain-frac", "0.1,0.5"], TINY_PPO),
])
def test_every_method_runs_from_the_cli(env, method, extra, tiny, tmp_path):
    out = tmp_path / method
    assert train.main(["--env", env, "--method", method, "--out", str(out), "--no-progress", *extra, *sets(tiny)]) == 0
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    fracs = sorted({float(r["pretrain_frac"]) for r in rows}) if extra else []
    assert len(rows) == 2 * max(len(fracs), 1)  # two evaluations per agent
    assert fracs == sorted(float(v) for v in extra[1].split(",")) if extra else "pretrain_frac" not in rows[0]
    assert all(np.isfinite(float(r["return"])) for r in rows)
    mse = [float(r["state_mse"]) for r in rows]
    assert all(np.isnan(mse)) if METHODS[method].asymmetric else all(np.isfinite(mse))
    if method == "adqn":
        assert all(np.isfinite(float(r["train_actor_loss"])) for r in rows)


@pytest.mark.parametrize("args,message", [
    (["--env", "pendulum", "--method", "adqn"], "method adqn runs with algo ddqn, which needs discrete actions; pendulum has continuous ones: use appo"),
    (["--env", "cartpole", "--method", "appo", "--algo", "ddqn"], "method appo runs with algo ppo; got algo ddqn"),
    (["--env", "cartpole", "--pretrain-frac", "0.5"], "--pretrain-frac has no effect with method psrl"),
    (["--env", "cartpole", "--method", "repr-first", "--pretrain-frac", "1.5"], "--pretrain-frac must be in [0, 1]; got 1.5"),
])
def test_bad_method_input_is_one_line(args, message, capsys):
    assert train.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1 and message in err

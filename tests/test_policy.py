"""A trained agent loaded to act (psrl_jax.load_policy) and exported on its own (psrl-export): it acts as
the run's own evaluation did, and the exported functions as the live policy."""

from __future__ import annotations

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY_DDQN, TINY_PPO, sets

import psrl_jax
from psrl_jax import checkpoint, export, train
from psrl_jax.agents import agent_hparams
from psrl_jax.config import ConfigError, make_config
from psrl_jax.policy import Policy
from psrl_jax.portable import export_policy, load_exported
from psrl_jax.trainers import make_trainer


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """-> {algo: run folder}: a finished DDQN CartPole run and a PPO Pendulum run, 2 seeds each."""
    folders = {}
    for env, tiny in (("cartpole", TINY_DDQN), ("pendulum", TINY_PPO)):
        out = tmp_path_factory.mktemp("policy") / env
        assert train.main(["--env", env, "--seeds", "2", "--no-progress", "--out", str(out), *sets(tiny)]) == 0
        folders[env] = out
    return folders


def _final_evaluation(run, agent: int) -> dict:
    rows = [r for r in csv.DictReader(open(run / "metrics.csv")) if r["agent"] == str(agent)]
    return rows[-1]


@pytest.mark.parametrize("env", ["cartpole", "pendulum"])
def test_a_loaded_policy_replays_the_runs_last_evaluation(runs, env):
    """The evaluation's episodes, stepped here one step at a time from the evaluation's key (as
    evaluate.make_rollout draws them) with policy.act, give the return and the MSE of g that the run
    recorded at its last evaluation."""
    run = runs[env]
    policy = psrl_jax.load_policy(run, agent=1)
    config, env_ = policy.config, policy.env
    final = _final_evaluation(run, 1)
    assert policy.evals_done == config.num_evals and int(policy.env_steps) == int(final["env_steps"])
    saved = checkpoint.restore(run / "checkpoint" / "group-000" / f"evals-{config.num_evals:04d}")
    key = jax.random.fold_in(jax.random.wrap_key_data(saved["eval_key"][1]), config.num_evals - 1)
    n = config.eval_envs
    key, k_reset = jax.random.split(key)
    obs, state = jax.vmap(env_.reset)(jax.random.split(k_reset, n))
    step = jax.jit(jax.vmap(env_.step))
    alive, ret, sq, count = np.ones(n), np.zeros(n), 0.0, 0.0
    for _ in range(int(env_.default_params.max_steps_in_episode)):
        if not alive.any():
            break
        key, k_env = jax.random.split(key)
        s = np.asarray(jax.vmap(env_.true_state)(state))
        g = np.asarray(policy.predict_state(obs))
        sq, count = sq + (alive[:, None] * (g - s) ** 2).sum(), count + alive.sum() * s.shape[1]
        obs, state, reward, terminated, truncated, _ = step(jax.random.split(k_env, n), state, policy.act(obs))
        ret += alive * np.asarray(reward)
        alive *= 1.0 - np.asarray(terminated | truncated)
    assert np.mean(ret) == pytest.approx(float(final["return"]), rel=1e-4, abs=1e-3)
    assert sq / count == pytest.approx(float(final["state_mse"]), rel=1e-3)


def test_act_takes_one_observation_or_a_batch(runs):
    policy = psrl_jax.load_policy(runs["pendulum"], agent=0)
    obs = jax.vmap(policy.env.reset)(jax.random.split(jax.random.key(3), 4))[0]
    batch = np.asarray(policy.act(obs))
    assert batch.shape == (4, 1) and np.all(np.abs(batch) <= 2.0)  # Pendulum's torque, the mean action clipped
    np.testing.assert_allclose(np.asarray(policy.act(obs[2])), batch[2], rtol=1e-6)
    with pytest.raises(ValueError, match=r"observations of pendulum are \(2, 16, 16\)"):
        policy.act(obs[:, :1])


@pytest.mark.parametrize("env", ["cartpole", "pendulum"])
def test_an_exported_policy_acts_as_the_live_one(runs, env, tmp_path):
    assert export.main([str(runs[env]), "--agent", "1", "--out", str(tmp_path / "x")]) == 0
    exported, live = load_exported(tmp_path / "x"), psrl_jax.load_policy(runs[env], agent=1)
    obs = jax.vmap(live.env.reset)(jax.random.split(jax.random.key(5), 7))[0]
    np.testing.assert_allclose(np.asarray(exported.act(obs)), np.asarray(live.act(obs)), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(exported.predict_state(obs[0])), np.asarray(live.predict_state(obs[0])),
                               rtol=1e-5, atol=1e-6)
    assert exported.spec["observation"] == {"shape": [2, 16, 16], "dtype": "uint8"}
    assert exported.spec["state_names"] == list(live.env.state_names) and exported.spec["agent"] == live.agent


def test_the_committed_cartpole_policy_exports_in_under_10_mib(tmp_path):
    """The committed config's network (64 x 64 x 4 frames, the Nature CNN), its parameters as `fresh`
    makes them: the export holds them and the two functions, and no replay buffer."""
    config = make_config("cartpole")
    hparams = agent_hparams(config, {"seed": 0, "k": 0, "beta": config.beta})
    shapes = jax.eval_shape(make_trainer(config).fresh, jax.random.key(0), hparams).params
    params = jax.tree.map(lambda x: jnp.full(x.shape, 0.01, x.dtype), shapes)
    policy = Policy(config, config.make_env(), {"seed": 0, "k": 0, "beta": config.beta}, 0, params, hparams,
                    jnp.int32(config.total_steps), config.num_evals)
    export_policy(policy, tmp_path / "x")
    size = sum(f.stat().st_size for f in (tmp_path / "x").iterdir())
    n_params = sum(x.size for x in jax.tree.leaves(params))
    assert 4 * n_params <= size < 10 * 2**20
    obs = jnp.zeros((3, 4, 64, 64), jnp.uint8)
    np.testing.assert_array_equal(load_exported(tmp_path / "x").act(obs), policy.act(obs))


def test_what_cannot_be_loaded_is_one_line(runs, tmp_path, capsys):
    with pytest.raises(ConfigError, match="holds no run"):
        psrl_jax.load_policy(tmp_path)
    with pytest.raises(ConfigError, match="it has agents 0 to 1"):
        psrl_jax.load_policy(runs["cartpole"], agent=2)
    assert export.main([str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "holds no run" in err
    with pytest.raises(ValueError, match="holds no exported policy"):
        load_exported(tmp_path)


def test_a_checkpoint_of_another_version_is_one_line(runs, tmp_path):
    import shutil

    run = tmp_path / "old"
    shutil.copytree(runs["cartpole"], run)
    slot = run / "checkpoint" / "group-000" / "evals-0002"
    shutil.rmtree(slot)
    checkpoint.save(slot, {"weights": np.zeros(3)})  # a tree without this version's entries
    with pytest.raises(ConfigError, match=r"^cannot read the parameters of .*another version of psrl-jax"):
        psrl_jax.load_policy(run)

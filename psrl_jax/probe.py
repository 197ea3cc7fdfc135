"""Read a trained agent's state predictor back: its (g(o), s) pairs on fresh episodes, and a
linear probe of g (least squares from g to s, with a bias), for the paper's Table 1.

    rows = probe.probe_run("runs/cartpole", agents=[0, 1], episodes=32)   # one dict per agent:
    rows[0]["raw_mse"], rows[0]["probe_mse"]      # g(o) against s; the probe, both on held-out episodes

    collect = jax.vmap(probe.make_collect(config, episodes))   # jittable: (params, hparams, key) -> g, s, mask
    g, s = probe.pairs(collect(params, hparams, keys), 0)            # agent 0's steps: f64[N, n] each, raw units
    probe.linear_probe(g_fit, s_fit, g, s)                     # fit on some episodes, score on others

The rollout (`make_collect`) is a pure, jittable function of one agent's parameters, vmapped
over agents; it records episodes with `evaluate.make_trace`, which steps them as the evaluation does, with the greedy
(DDQN) or mean (PPO) action, so with the evaluation's key it sees the evaluation's episodes.
The fit runs on the host in float64: an unsupervised embedding can be large and nearly
collinear, which float32 normal equations would not survive.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from psrl_jax import checkpoint, runner, train
from psrl_jax.config import Config
from psrl_jax.evaluate import make_trace
from psrl_jax.methods import METHODS


def _acting_reading(acting, reading):
    """A policy with `acting`'s actions and `reading`'s g (both policies as Trainer.policy gives)."""
    return lambda obs, s: (acting(obs, s)[0], reading(obs, s)[1])


def make_collect(config: Config, episodes: int):
    """Build collect(params, hparams, key, actor=None) -> {"g": f32[T, episodes, n] (raw units:
    g(o) * state_scale), "s": f32[T, episodes, n], "mask": f32[T, episodes] (1 while the episode
    runs)}, T the env's episode length, with the trainer's evaluation policy at the end of
    training, stepped as the evaluation steps them. g is always this agent's; actor,
    the (params, hparams) of another agent of the same config, picks the actions instead of
    this agent's policy, so that two agents' g can be scored on the same episodes."""
    policy = runner.TRAINERS[config.algo].make_train(config).policy
    env = envs.make(config.env, image_size=config.image_size, frame_stack=config.frame_stack,
                    pixels=METHODS[config.method].pixels)
    scale = jnp.asarray(config.scale_for(env.state_size), jnp.float32)
    trace = make_trace(env, episodes, lambda step: {"g": step.pred * scale, "s": step.s, "mask": step.alive})

    def collect(params, hparams, key, actor=None):
        own = policy(params, hparams, config.total_steps)
        return trace(own if actor is None else _acting_reading(policy(*actor, config.total_steps), own), key)

    return collect


def pairs(data: dict, agent: int) -> tuple[np.ndarray, np.ndarray]:
    """One agent's (g, s) at every step of its episodes: f64[N, n] each (N steps in all)."""
    keep = np.asarray(data["mask"][agent]) > 0
    return (np.asarray(data["g"][agent], np.float64)[keep], np.asarray(data["s"][agent], np.float64)[keep])


def raw_mse(g: np.ndarray, s: np.ndarray) -> float:
    """Mean squared error of g against s over every step and dimension, as the paper's Table 1."""
    return float(np.mean(np.square(g - s)))


def fit_affine(g: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Least squares with a bias: W f64[m + 1, n] minimising |g W[:-1] + W[-1] - s|^2 over the
    rows of g f[N, m], s f[N, n] (the minimum-norm W where g is rank deficient)."""
    x = np.concatenate([g, np.ones((len(g), 1))], axis=1).astype(np.float64)
    return np.linalg.lstsq(x, np.asarray(s, np.float64), rcond=None)[0]


def affine(w: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The probe's prediction of s from g f[N, m] -> f64[N, n]."""
    return np.asarray(g, np.float64) @ w[:-1] + w[-1]


def linear_probe(g_fit, s_fit, g_test, s_test) -> float:
    """Test MSE (as raw_mse) of the affine map from g to s fitted on (g_fit, s_fit), scored on (g_test, s_test)."""
    return raw_mse(affine(fit_affine(g_fit, s_fit), g_test), s_test)


def restore_params(run_dir: str | Path, agents: list[int], part: str = "params"):
    """The final parameters (or another TrainState entry, `part`) of `agents` (indices into the
    run's run.json) from the run's checkpoints, with a leading axis [len(agents)]. Only that
    entry is read: the rest of a TrainState (DDQN's replay buffer) can be gigabytes per agent."""
    run_dir = Path(run_dir)
    size = json.loads((run_dir / "summary.json").read_text())["chunk"]  # agents per group, as the runner split them
    groups = {}
    for g in sorted({i // size for i in agents}):
        folder = run_dir / "checkpoint" / f"group-{g:03d}"
        done = json.loads((folder / "progress.json").read_text())["evals_done"]
        groups[g] = checkpoint.restore_part(folder / f"evals-{done:04d}", part)
    chosen = [jax.tree.map(lambda p: p[i % size], groups[i // size]) for i in agents]
    return jax.tree.map(lambda *x: jnp.stack(x), *chosen)


def probe_run(run_dir: str | Path, agents: list[int], episodes: int, seed: int = 0,
              actors: list[int] | None = None) -> list[dict]:
    """Probe `agents` (indices into run.json) of the finished run in run_dir. Each agent rolls
    out `episodes` episodes to fit the probe on and `episodes` held-out ones, from keys of
    `seed` and the agent's own seed; with `actors` (indices, one per agent), the actor's
    policy and seed make the episodes instead (the actor's own probe episodes) and the agent's
    g is read along them. -> one dict per agent: its run.json entry, and
    raw_mse (g(o) against s on the held-out episodes), probe_mse (the linear probe fitted on
    the first episodes, scored on the held-out ones), state_var (the variance of s over the
    held-out steps, mean over dimensions: the MSE of always predicting the mean state, which
    differs between agents whose policies visit different states), fit_steps, test_steps."""
    run_dir = Path(run_dir)
    config, run_agents, _ = train.load_run(run_dir)
    spec = [run_agents[i] for i in agents]

    def stacked(indices):
        hparams = [runner.agent_hparams(config, run_agents[i]) for i in indices]
        return restore_params(run_dir, indices), jax.tree.map(lambda *x: jnp.stack(x), *hparams)

    params, hparams = stacked(agents)
    actor = None if actors is None else stacked(actors)
    keys = jnp.stack([jax.random.split(jax.random.fold_in(jax.random.key(seed), run_agents[i]["seed"]))
                      for i in (agents if actors is None else actors)])
    collect = jax.jit(jax.vmap(make_collect(config, episodes)))
    fit, test = (jax.device_get(collect(params, hparams, keys[:, j], actor)) for j in (0, 1))  # fit, held-out
    rows = []
    for i, agent in enumerate(spec):
        (g_fit, s_fit), (g, s) = pairs(fit, i), pairs(test, i)
        rows.append({**agent, "raw_mse": raw_mse(g, s), "probe_mse": linear_probe(g_fit, s_fit, g, s),
                     "state_var": float(np.mean(np.var(s, axis=0))), "fit_steps": len(g_fit), "test_steps": len(g)})
    return rows

"""One episode of a trained agent, as the agent saw it, with g(o) against s (psrl_jax.watch's library).

Each agent plays one episode of its evaluation policy; its frames are shown as the agent saw
them, and its state predictor g(o) is plotted against the true state s along the way.

RUN is a run's folder (train's or sweep's --out, or a cell of reproduce's grid) with its
checkpoints, finished or not. The agents (indices into RUN/run.json, as metrics.csv's `agent`)
act as the evaluation acts, greedy (DDQN) or with the mean action (PPO), from the parameters of
their last checkpoint. For each, writes to OUT (default RUN/watch):
- agent-NNN.gif: the newest frame of every observation of the episode, enlarged, with the step
  and the return so far below it;
- agent-NNN.png: every dimension of s against the step, with g(o) in raw units over it;
- agent-NNN.npz: frames u8[T, H, W], s f32[T, n], g f32[T, n] (NaN for methods without g),
  action [T, ...], reward f32[T], for the episode's T steps;
and gives the episode's return and g's MSE. A true-state agent acts on s, and the GIF shows
the frames of the same env.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax.envs.pictures import write_gif
from psrl_jax import plots
from psrl_jax.config import Config
from psrl_jax.evaluate import make_trace
from psrl_jax.methods import METHODS
from psrl_jax.policy import load_policies
from psrl_jax.programs import compiler_options
from psrl_jax.run_folder import RunFolder, unfinished
from psrl_jax.trainers import make_trainer


def make_episode(config: Config):
    """Build episode(params, hparams, env_steps, key) -> {"alive": f32[T], "frames": u8[T, H, W],
    "s": f32[T, n], "g": f32[T, n] (raw units: g(o) * state_scale), "action": [T, ...],
    "reward": f32[T]}: one episode of one agent's evaluation policy at `env_steps` (int32[], the
    point of training its parameters are from), stepped as the evaluation steps it. T is the
    env's episode length; alive is 1 for the steps of the episode, which are the first ones."""
    method = METHODS[config.method]
    policy = make_trainer(config).policy
    env = config.make_env()  # frames to show
    scale = jnp.asarray(config.scale_for(env.state_size), jnp.float32)
    trace = make_trace(env, 1, lambda step: {
        "alive": step.alive[0], "frames": step.obs[0, -1], "s": step.s[0], "g": step.pred[0] * scale,
        "action": step.action[0], "reward": step.reward[0]})

    def episode(params, hparams, env_steps, key):
        own = policy(params, hparams, env_steps)
        return trace(own if method.pixels else (lambda obs, s: own(s, s)), key)  # a true-state agent acts on s

    return episode


def record_episodes(run_dir: str | Path, agents: list[int], seed: int = 0, out: str | Path | None = None,
                    scale: int = 4) -> list[dict]:
    """Write each agent's episode (module docstring) to `out` (default RUN/watch) -> one dict per agent:
    "agent" (its index), its run.json entry, "return", "steps", "state_mse" (NaN without g) and "files"."""
    policies = load_policies(run_dir, agents)
    config = policies[0].config
    out = Path(out) if out is not None else RunFolder(run_dir).watch_dir
    out.mkdir(parents=True, exist_ok=True)
    episode = jax.jit(make_episode(config), compiler_options=compiler_options(config))
    names = config.make_env(pixels=False).state_names
    has_g = policies[0].has_state_predictor
    rows = []
    for policy in policies:
        agent, i, evals = policy.agent, policy.index, policy.evals_done
        key = jax.random.fold_in(jax.random.key(seed), agent["seed"])
        data = jax.device_get(episode(policy.params, policy.hparams, policy.env_steps, key))
        steps = int(data["alive"].sum())
        ep = {k: np.asarray(v[:steps]) for k, v in data.items() if k != "alive"}
        if not has_g:
            ep["g"] = np.full_like(ep["s"], np.nan)
        ret, mse = float(ep["reward"].sum()), float(np.mean(np.square(ep["g"] - ep["s"])))
        label = ", ".join(f"{k} {v}" for k, v in agent.items())
        when = unfinished(evals, config.num_evals)
        when = f", {when}" if when else ""
        title = f"{config.env} / {config.method}, agent {i} ({label}{when}): return {ret:g} in {steps} steps" + (
            f", MSE of g {mse:.3g}" if has_g else "")
        stem = out / f"agent-{i:03d}"
        labels = [f"t={t} return {r:g}" for t, r in enumerate(np.cumsum(ep["reward"]))]
        write_gif(ep["frames"], labels, stem.with_suffix(".gif"), scale, ms=40)
        plots.state_trace(ep["s"], ep["g"] if has_g else None, names, stem.with_suffix(".png"), title)
        np.savez_compressed(stem.with_suffix(".npz"), **ep)
        rows.append({"agent": i, **agent, "evals_done": evals, "num_evals": config.num_evals,
                     "return": ret, "steps": steps, "state_mse": mse,
                     "files": [str(stem.with_suffix(x)) for x in (".gif", ".png", ".npz")]})
    return rows

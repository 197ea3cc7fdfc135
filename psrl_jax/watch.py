"""Watch trained agents: one episode each, as the agent saw it, with g(o) against s.

Each agent plays one episode of its evaluation policy; its frames are shown as the agent saw
them, and its state predictor g(o) is plotted against the true state s along the way.

    python -m psrl_jax.watch runs/make-train                      # agent 0 of the run
    python -m psrl_jax.watch runs/cartpole --agent 0 3 --seed 1 --out runs/cartpole/watch

RUN is a run's folder (train's or sweep's --out, or a cell of reproduce's grid) with its
checkpoints, finished or not. The agents (indices into RUN/run.json, as metrics.csv's `agent`)
act as the evaluation acts, greedy (DDQN) or with the mean action (PPO), from the parameters of
their last checkpoint. For each, writes to OUT (default RUN/watch):
- agent-NNN.gif: the newest frame of every observation of the episode, enlarged, with the step
  and the return so far below it;
- agent-NNN.png: every dimension of s against the step, with g(o) in raw units over it;
- agent-NNN.npz: frames u8[T, H, W], s f32[T, n], g f32[T, n] (NaN for methods without g),
  action [T, ...], reward f32[T], for the episode's T steps;
and prints the episode's return and g's MSE. A true-state agent acts on s, and the GIF shows
the frames of the same env.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from envs.show import write_gif
from psrl_jax import plots, probe, runner
from psrl_jax.config import Config, ConfigError
from psrl_jax.evaluate import make_trace
from psrl_jax.methods import METHODS


def make_episode(config: Config):
    """Build episode(params, hparams, env_steps, key) -> {"alive": f32[T], "frames": u8[T, H, W],
    "s": f32[T, n], "g": f32[T, n] (raw units: g(o) * state_scale), "action": [T, ...],
    "reward": f32[T]}: one episode of one agent's evaluation policy at `env_steps` (int32[], the
    point of training its parameters are from), stepped as the evaluation steps it. T is the
    env's episode length; alive is 1 for the steps of the episode, which are the first ones."""
    method = METHODS[config.method]
    policy = runner.TRAINERS[config.algo].make_train(config).policy
    env = config.make_env()  # frames to show
    scale = jnp.asarray(config.scale_for(env.state_size), jnp.float32)
    trace = make_trace(env, 1, lambda step: {
        "alive": step.alive[0], "frames": step.obs[0, -1], "s": step.s[0], "g": step.pred[0] * scale,
        "action": step.action[0], "reward": step.reward[0]})

    def episode(params, hparams, env_steps, key):
        own = policy(params, hparams, env_steps)
        return trace(own if method.pixels else (lambda obs, s: own(s, s)), key)  # a true-state agent acts on s

    return episode


def watch(run_dir: str | Path, agents: list[int], seed: int = 0, out: str | Path | None = None,
          scale: int = 4) -> list[dict]:
    """Write each agent's episode (module docstring) to `out` -> one dict per agent: "agent"
    (its index), its run.json entry, "return", "steps", "state_mse" (NaN without g) and "files"."""
    run_dir = Path(run_dir)
    config, spec, done = probe.check_run(run_dir, agents)
    out = Path(out) if out is not None else run_dir / "watch"
    out.mkdir(parents=True, exist_ok=True)
    params = probe.restore_params(run_dir, agents)
    env_steps = probe.restore_params(run_dir, agents, "env_steps")
    evals = [done[i] for i in agents]
    episode = jax.jit(make_episode(config), compiler_options=runner.compiler_options(config))
    names = config.make_env(pixels=False).state_names
    has_g = METHODS[config.method].bottleneck
    rows = []
    for j, i in enumerate(agents):
        agent = spec[i]
        hparams = runner.agent_hparams(config, agent)
        key = jax.random.fold_in(jax.random.key(seed), agent["seed"])
        data = jax.device_get(episode(jax.tree.map(lambda p: p[j], params), hparams, env_steps[j], key))
        steps = int(data["alive"].sum())
        ep = {k: np.asarray(v[:steps]) for k, v in data.items() if k != "alive"}
        if not has_g:
            ep["g"] = np.full_like(ep["s"], np.nan)
        ret, mse = float(ep["reward"].sum()), float(np.mean(np.square(ep["g"] - ep["s"])))
        label = ", ".join(f"{k} {v}" for k, v in agent.items())
        when = probe.unfinished(evals[j], config.num_evals)
        when = f", {when}" if when else ""
        title = f"{config.env} / {config.method}, agent {i} ({label}{when}): return {ret:g} in {steps} steps" + (
            f", MSE of g {mse:.3g}" if has_g else "")
        stem = out / f"agent-{i:03d}"
        labels = [f"t={t} return {r:g}" for t, r in enumerate(np.cumsum(ep["reward"]))]
        write_gif(ep["frames"], labels, stem.with_suffix(".gif"), scale, ms=40)
        plots.state_trace(ep["s"], ep["g"] if has_g else None, names, stem.with_suffix(".png"), title)
        np.savez_compressed(stem.with_suffix(".npz"), **ep)
        rows.append({"agent": i, **agent, "evals_done": evals[j], "num_evals": config.num_evals,
                     "return": ret, "steps": steps, "state_mse": mse,
                     "files": [str(stem.with_suffix(x)) for x in (".gif", ".png", ".npz")]})
    return rows


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m psrl_jax.watch", description=__doc__.split("\n")[0])
    p.add_argument("run", help="a run's folder (train's or sweep's --out, a reproduce cell), finished or not")
    p.add_argument("--agent", type=int, nargs="+", default=[0], help="agents to watch (metrics.csv's agent)")
    p.add_argument("--seed", type=int, default=0, help="picks the episode")
    p.add_argument("--out", default=None, help="folder to write to (default: RUN/watch)")
    p.add_argument("--scale", type=int, default=4, help="pixel enlargement of the GIF")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        if a.scale < 1:
            raise ConfigError(f"--scale must be >= 1; got {a.scale}")
        rows = watch(a.run, a.agent, a.seed, a.out, a.scale)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for row in rows:
        mse = "" if np.isnan(row["state_mse"]) else f", MSE of g {row['state_mse']:.4g}"
        when = probe.unfinished(row["evals_done"], row["num_evals"])
        when = f" ({when})" if when else ""
        print(f"agent {row['agent']}{when}: return {row['return']:g} in {row['steps']} steps{mse}; "
              f"wrote {', '.join(row['files'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

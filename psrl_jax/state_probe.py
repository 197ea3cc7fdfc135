"""Read a trained agent's state predictor back: its (g(o), s) pairs on fresh episodes, and a
linear probe of g (least squares from g to s, with a bias), for the paper's Table 1.

    rows = state_probe.probe_agents("runs/cartpole", agents=[0, 1], episodes=32)   # one dict per agent:
    rows[0]["raw_mse"], rows[0]["probe_mse"]      # g(o) against s; the probe, both on held-out episodes

    collect = jax.vmap(state_probe.make_collect(config, episodes))   # jittable: (params, hparams, key) -> g, s, mask
    g, s = state_probe.pairs(collect(params, hparams, keys), 0)            # agent 0's steps: f64[N, n] each, raw units
    state_probe.linear_probe(g_fit, s_fit, g, s)                     # fit on some episodes, score on others

The rollout (`make_collect`) is a pure, jittable function of one agent's parameters, vmapped
over agents; it records episodes with `evaluate.make_trace`, which steps them as the evaluation does, with the greedy
(DDQN) or mean (PPO) action, so with the evaluation's key it sees the evaluation's episodes.
The fit runs on the host in float64: an unsupervised embedding can be large and nearly
collinear, which float32 normal equations would not survive.

From the shell: `python -m psrl_jax.probe RUN` (probe.py).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax.agents import point_label
from psrl_jax.config import Config, ConfigError
from psrl_jax.evaluate import make_trace
from psrl_jax.methods import METHODS
from psrl_jax.policy import load_policies
from psrl_jax.programs import compiler_options
from psrl_jax.run_folder import RunFolder, unfinished, write_json
from psrl_jax.trainers import make_trainer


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
    policy = make_trainer(config).policy
    env = config.make_env(METHODS[config.method].pixels)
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


def dimension_scores(g: np.ndarray, s: np.ndarray) -> dict[str, np.ndarray]:
    """How well g f[N, n] reads each dimension of s f[N, n] -> f64[n] each: "mse" (raw units),
    "var" (of s: the MSE of always guessing s's mean), "explained" (1 - mse / var: 1 for a
    perfect g, 0 for one no better than the mean guess, below 0 for one worse; a biased g
    scores low however well it tracks s), and "corr" (Pearson's, of g_j with s_j: 1 for a g
    that tracks s up to an affine map). NaN where s_j (or, for corr, g_j) is constant."""
    g, s = np.asarray(g, np.float64), np.asarray(s, np.float64)
    mse, var = np.mean(np.square(g - s), 0), np.var(s, 0)
    dg, ds = g - g.mean(0), s - s.mean(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        explained = np.where(var > 0, 1.0 - mse / var, np.nan)
        corr = np.sum(dg * ds, 0) / np.sqrt(np.sum(dg * dg, 0) * np.sum(ds * ds, 0))
    return {"mse": mse, "var": var, "explained": explained, "corr": corr}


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


def probe_agents(run_dir: str | Path, agents: list[int], episodes: int, seed: int = 0,
              actors: list[int] | None = None) -> list[dict]:
    """Probe `agents` (indices into run.json) of the run in run_dir, from their last checkpoints
    (the final ones in a finished run). Each agent rolls
    out `episodes` episodes to fit the probe on and `episodes` held-out ones, from keys of
    `seed` and the agent's own seed; with `actors` (indices, one per agent), the actor's
    policy and seed make the episodes instead (the actor's own probe episodes) and the agent's
    g is read along them. -> one dict per agent: its run.json entry, and
    raw_mse (g(o) against s on the held-out episodes), probe_mse (the linear probe fitted on
    the first episodes, scored on the held-out ones), state_var (the variance of s over the
    held-out steps, mean over dimensions: the MSE of always predicting the mean state, which
    differs between agents whose policies visit different states), fit_steps, test_steps, and
    per dimension of s (lists, in the order of the env's state_names) the held-out
    `dimension_scores`: raw_mse_dims, state_var_dims, explained_dims, corr_dims."""
    def stacked(policies):
        return tuple(jax.tree.map(lambda *x: jnp.stack(x), *[getattr(p, part) for p in policies])
                     for part in ("params", "hparams"))

    policies = load_policies(run_dir, agents)
    config, spec = policies[0].config, [p.agent for p in policies]
    params, hparams = stacked(policies)
    acting = None if actors is None else load_policies(run_dir, actors)
    actor = None if acting is None else stacked(acting)
    keys = jnp.stack([jax.random.split(jax.random.fold_in(jax.random.key(seed), p.agent["seed"]))
                      for p in (acting or policies)])
    collect = jax.jit(jax.vmap(make_collect(config, episodes)), compiler_options=compiler_options(config))
    fit, test = (jax.device_get(collect(params, hparams, keys[:, j], actor)) for j in (0, 1))  # fit, held-out
    rows = []
    for i, agent in enumerate(spec):
        (g_fit, s_fit), (g, s) = pairs(fit, i), pairs(test, i)
        d = dimension_scores(g, s)
        rows.append({**agent, "raw_mse": raw_mse(g, s), "probe_mse": linear_probe(g_fit, s_fit, g, s),
                     "state_var": float(np.mean(d["var"])), "fit_steps": len(g_fit), "test_steps": len(g),
                     "raw_mse_dims": d["mse"].tolist(), "state_var_dims": d["var"].tolist(),
                     "explained_dims": d["explained"].tolist(), "corr_dims": d["corr"].tolist()})
    return rows


def probe_report(run_dir: str | Path, agents: list[int] | None = None, episodes: int = 32, seed: int = 0,
           out: str | Path | None = None) -> dict:
    """probe_agents on `agents` (default: every agent with a checkpoint) of a run, finished or not,
    written as JSON to `out` (default RUN/probe-report.json) -> {"run", "env", "method",
    "state_names", "episodes", "seed", "num_evals", "agents": probe_agents' rows, each with "agent"
    (its index), "label" (its seed and hyperparameters) and "evals_done" (the evaluations its
    checkpoint had run)}. ConfigError for a run without checkpoints, an agent it lacks, or a
    method without g."""
    folder = RunFolder(run_dir)
    if episodes < 1:
        raise ConfigError(f"--episodes must be >= 1; got {episodes}")
    config, spec, done = folder.check_trained(agents or [])
    if not METHODS[config.method].bottleneck:
        readable = ", ".join(name for name, m in METHODS.items() if m.bottleneck)
        raise ConfigError(f"{folder.path} trained {config.method} agents, which have no state predictor g to probe; "
                          f"methods with g: {readable}")
    if agents is None:  # every agent that has a checkpoint (all, once the run has finished)
        agents = [i for i, evals in enumerate(done) if evals]
    rows = probe_agents(folder.path, agents, episodes, seed)
    labels = [point_label(spec[i]) for i in agents]
    evals = [done[i] for i in agents]
    result = {"run": str(folder.path), "env": config.env, "method": config.method,
              "state_names": list(config.make_env(pixels=False).state_names), "episodes": episodes,
              "seed": seed, "num_evals": config.num_evals,
              "agents": [{"agent": i, "label": label, "evals_done": e, **row}
                         for i, label, e, row in zip(agents, labels, evals, rows)]}
    out = Path(out) if out is not None else folder.probe_report_file
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    return {**result, "file": str(out)}


def format_report(result: dict) -> str:
    """The report as text: per agent its MSE, probe and variance of s, then a row per dimension."""
    lines = [f"{result['env']} / {result['method']}: g(o) against s on {result['episodes']} held-out episodes "
             f"per agent (seed {result['seed']}), raw units"]
    width = max(9, *map(len, result["state_names"]))
    for row in result["agents"]:
        when = unfinished(row["evals_done"], result["num_evals"])
        when = f", {when}" if when else ""
        lines += [f"\nagent {row['agent']} ({row['label']}{when}): MSE {row['raw_mse']:.4g} over {row['test_steps']:,} steps, "
                  f"variance of s {row['state_var']:.4g}, linear probe of g {row['probe_mse']:.4g}",
                  f"  {'dimension':<{width}} {'MSE':>10} {'var(s)':>10} {'explained':>10} {'corr':>7}"]
        for j, name in enumerate(result["state_names"]):
            lines.append(f"  {name:<{width}} {row['raw_mse_dims'][j]:>10.4g} {row['state_var_dims'][j]:>10.4g} "
                         f"{row['explained_dims'][j]:>10.3f} {row['corr_dims'][j]:>7.3f}")
    lines.append("\nexplained: 1 - MSE / var(s), the share of s's variance g accounts for (below 0: worse than "
                 "guessing the mean); corr: g's correlation with s")
    return "\n".join(lines)



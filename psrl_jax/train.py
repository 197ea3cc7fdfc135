"""Train PSRL-K agents from pixels, all seeds (and all K, beta) in one jitted program.

    python -m psrl_jax.train --env pendulum --k 0 --seeds 8
    python -m psrl_jax.train --env cartpole --k 0,1,2,4 --beta 0,1 --seeds 4 --out runs/cartpole
    python -m psrl_jax.train --env acrobot --method true-state --set lr=1e-3 --set total_steps=200000

Writes to --out: config.yaml (resolved), metrics.csv (every evaluation of every agent),
summary.json (final return and state MSE per K and beta, mean +- std over seeds),
curves.png, and checkpoint/ (orbax, the final TrainState of every agent).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml
from tqdm import tqdm

import envs
from psrl_jax import checkpoint, ddqn, plots, ppo
from psrl_jax.config import ConfigError, Config, HParams, make_config, parse_overrides, to_dict
from psrl_jax.methods import METHODS

TRAINERS = {"ddqn": ddqn, "ppo": ppo}


class Progress:
    """Host side of the in-scan callback: a bar that advances when every agent has reported."""

    def __init__(self, num_evals: int, num_agents: int, enabled: bool = True):
        self.num_agents = num_agents
        self.reports = defaultdict(list)
        self.bar = tqdm(total=num_evals, unit="eval", disable=not enabled, dynamic_ncols=True)

    def __call__(self, i, metrics):
        reports = self.reports[int(i)]
        reports.append((float(metrics["return"]), int(metrics["env_steps"])))
        if len(reports) == self.num_agents:
            returns = [r for r, _ in reports]
            self.bar.set_postfix_str(f"steps {reports[0][1]:,}  return {np.mean(returns):.1f} "
                                     f"(min {np.min(returns):.1f}, max {np.max(returns):.1f})")
            self.bar.update(1)

    def close(self):
        self.bar.close()


def agent_grid(ks, betas, seeds: int, base_seed: int = 0):
    """The agents of a run: every (k, beta) for every seed. -> list of dicts, one per agent.

    An agent's PRNG key depends on its seed alone, so the same seed at a different K or
    beta starts from the same initialisation and sees the same env randomness.
    """
    return [{"k": k, "beta": b, "seed": base_seed + s} for k in ks for b in betas for s in range(seeds)]


def run(config: Config, ks=None, betas=None, seeds: int = 1, base_seed: int = 0, progress: bool = True):
    """Train every agent of the grid in one program. -> dict with agents, metrics, state, timings.

    metrics: name -> np.ndarray [agents, num_evals, ...]; state: the final TrainState (leaves
    with a leading agents axis).
    """
    method = METHODS[config.method]
    ks = [config.k] if ks is None else list(ks)
    betas = [config.beta if method.supervised else 0.0] if betas is None else list(betas)
    agents = agent_grid(ks, betas, seeds, base_seed)
    hparams = jax.tree.map(lambda *xs: jnp.stack(xs), *[
        HParams.from_config(config, k=a["k"], beta=a["beta"]) for a in agents])
    keys = jnp.stack([jax.random.key(a["seed"]) for a in agents])
    bar = None
    train = jax.vmap(TRAINERS[config.algo].make_train(config, lambda i, m: bar(i, m)))
    t0 = time.perf_counter()
    compiled = jax.jit(train).lower(keys, hparams).compile()
    compile_s = time.perf_counter() - t0
    bar = Progress(config.num_evals, len(agents), progress)
    t0 = time.perf_counter()
    state, metrics = compiled(keys, hparams)
    metrics = jax.tree.map(np.asarray, jax.device_get(metrics))
    run_s = time.perf_counter() - t0
    bar.close()
    steps = int(metrics["env_steps"][0, -1])
    return {"agents": agents, "metrics": metrics, "state": state, "compile_s": compile_s, "run_s": run_s,
            "env_steps_per_agent": steps, "env_steps_per_s": steps * len(agents) / run_s}


def summarise(result) -> list[dict]:
    """Final return and state MSE per (k, beta): mean and std over seeds."""
    groups = defaultdict(list)
    for i, a in enumerate(result["agents"]):
        groups[(a["k"], a["beta"])].append(i)
    rows = []
    m = result["metrics"]
    for (k, beta), idx in groups.items():
        ret, mse = m["return"][idx, -1], m["state_mse"][idx, -1]
        rows.append({"k": k, "beta": beta, "seeds": len(idx),
                     "return_mean": float(np.mean(ret)), "return_std": float(np.std(ret)),
                     "state_mse_mean": float(np.mean(mse)), "state_mse_std": float(np.std(mse)),
                     "state_mse_dims_mean": np.mean(m["state_mse_dims"][idx, -1], 0).tolist()})
    return rows


def write_outputs(out: Path, config: Config, result, summary) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(to_dict(config), sort_keys=False))
    m = result["metrics"]
    scalar = [k for k, v in m.items() if v.ndim == 2 and k != "env_steps"]
    n = m["state_mse_dims"].shape[-1]
    with open(out / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["agent", "seed", "k", "beta", "eval", "env_steps", *scalar, *[f"state_mse_{j}" for j in range(n)]])
        for i, a in enumerate(result["agents"]):
            for e in range(m["env_steps"].shape[1]):
                w.writerow([i, a["seed"], a["k"], a["beta"], e, int(m["env_steps"][i, e]),
                            *[f"{m[k][i, e]:.6g}" for k in scalar], *[f"{v:.6g}" for v in m["state_mse_dims"][i, e]]])
    info = {key: result[key] for key in ("compile_s", "run_s", "env_steps_per_agent", "env_steps_per_s")}
    info.update(device=jax.devices()[0].device_kind, agents=len(result["agents"]), summary=summary)
    (out / "summary.json").write_text(json.dumps(info, indent=1))
    groups = defaultdict(list)
    for i, a in enumerate(result["agents"]):
        groups[f"K={a['k']}, beta={a['beta']:g}"].append(i)
    curves = {name: {"env_steps": m["env_steps"][idx[0]], "return": m["return"][idx], "state_mse": m["state_mse"][idx]}
              for name, idx in groups.items()}
    plots.learning_curves(curves, out / "curves.png", f"{config.env}: {config.method} ({config.algo})")
    checkpoint.save(out / "checkpoint", result["state"])


def print_summary(config: Config, result, summary) -> None:
    print(f"\n{config.env} / {config.method} / {config.algo}: {len(result['agents'])} agents, "
          f"{result['env_steps_per_agent']:,} env steps each; compile {result['compile_s']:.1f} s, "
          f"run {result['run_s']:.1f} s, {result['env_steps_per_s']:,.0f} env steps/s summed")
    print(f"{'K':>3} {'beta':>6} {'seeds':>5}  {'final return':>20}  {'state MSE (raw)':>22}")
    for r in summary:
        print(f"{r['k']:>3} {r['beta']:>6g} {r['seeds']:>5}  {r['return_mean']:>10.1f} +- {r['return_std']:<7.1f}"
              f"  {r['state_mse_mean']:>10.4g} +- {r['state_mse_std']:<9.3g}")


def _numbers(kind):
    def parse(text: str):
        try:
            return [kind(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__} or a comma list, got {text!r}")
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m psrl_jax.train", description=__doc__.split("\n")[0])
    p.add_argument("--env", required=True, help=f"one of {', '.join(envs.names())}")
    p.add_argument("--method", default=None, help=f"one of {', '.join(METHODS)} (default psrl)")
    p.add_argument("--algo", default=None, help="ddqn or ppo (default: the env's, from its config)")
    p.add_argument("--k", type=_numbers(int), default=None, help="latent features K: an int or a comma list (vmapped)")
    p.add_argument("--beta", type=_numbers(float), default=None, help="supervised weight: a float or a comma list")
    p.add_argument("--seeds", type=int, default=1, help="seeds per (K, beta), vmapped")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--total-steps", type=int, default=None, help="env steps per agent")
    p.add_argument("--config", default=None, help="YAML config file (default: configs/<env>.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--out", default=None, help="output folder (default: runs/<env>-<method>-<time>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def config_from_args(a) -> tuple[Config, list, list]:
    if a.env not in envs.REGISTRY:
        raise ConfigError(f"unknown env {a.env!r}; valid envs: {', '.join(envs.REGISTRY)}")
    if a.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1; got {a.seeds}")
    overrides = parse_overrides(a.set)
    for key, value in (("method", a.method), ("algo", a.algo), ("total_steps", a.total_steps)):
        if value is not None:
            overrides[key] = value
    ks = a.k or None
    betas = a.beta or None
    if ks:
        overrides["k"] = max(ks)
    config = make_config(a.env, a.config, overrides)
    for k in ks or []:
        if not 0 <= k <= config.k_max:
            raise ConfigError(f"k must be in [0, k_max={config.k_max}]; got {k}")
    for b in betas or []:
        if b < 0:
            raise ConfigError(f"beta must be >= 0; got {b}")
    method = METHODS[config.method]
    if betas and not method.supervised:
        raise ConfigError(f"--beta has no effect with method {config.method} (no supervised loss); "
                          "methods with one: " + ", ".join(m for m, v in METHODS.items() if v.supervised))
    if ks and any(ks) and not method.bottleneck:
        raise ConfigError(f"--k has no effect with method {config.method} (no latent head); "
                          "methods with one: " + ", ".join(m for m, v in METHODS.items() if v.bottleneck))
    return config, ks, betas


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        config, ks, betas = config_from_args(a)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out or f"runs/{config.env}-{config.method}-{time.strftime('%Y%m%d-%H%M%S')}")
    agents = len(ks or [0]) * len(betas or [0]) * a.seeds
    print(f"training {agents} agent(s) on {config.env} with {config.method} ({config.algo}), "
          f"{config.total_steps:,} env steps each; compiling...", flush=True)
    result = run(config, ks, betas, a.seeds, a.seed, progress=not a.no_progress)
    summary = summarise(result)
    print_summary(config, result, summary)
    write_outputs(out, config, result, summary)
    print(f"wrote {out}/: config.yaml metrics.csv summary.json curves.png checkpoint/")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Train PSRL-K agents from pixels, all seeds (and all K, beta) in one jitted program.

    python -m psrl_jax.train --env pendulum --k 0 --seeds 8
    python -m psrl_jax.train --env cartpole --k 0,1,2,4 --beta 0,1 --seeds 4 --out runs/cartpole
    python -m psrl_jax.train --env acrobot --method true-state --set lr=1e-3 --set total_steps=200000

Writes to --out: config.yaml (resolved), metrics.csv (every evaluation of every agent; from the
first checkpoint on, the evaluations so far),
summary.json (final return and state MSE per K and beta, mean +- std over seeds),
curves.png, and checkpoint/ (orbax, the final TrainState of every agent).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import re
import sys
import time
from collections import defaultdict
from pathlib import Path

import jax
import numpy as np
import yaml
from tqdm import tqdm

import envs
from psrl_jax import checkpoint, plots, runner
from psrl_jax.config import ConfigError, Config, load_yaml, make_config, parse_overrides, to_dict
from psrl_jax.methods import METHODS

class Progress:
    """The progress bar of a run: the runner calls `start` before each group of agents and
    `update` after each of its evaluations (runner.execute)."""

    def __init__(self, num_evals: int, enabled: bool = True):
        self.num_evals = num_evals
        self.enabled = enabled
        self.bar = None

    def start(self, group: int, evals_done: int):
        """Called before each group of agents (several when the grid is chunked)."""
        if self.bar is None:
            self.bar = tqdm(total=self.num_evals, unit="eval", disable=not self.enabled, dynamic_ncols=True)
        self.bar.reset(self.num_evals)
        self.bar.set_description(f"group {group}" if group else None)
        self.bar.update(evals_done)

    def update(self, metrics: dict):
        """After an evaluation: metrics name -> [agents, 1, ...] of the group's agents."""
        returns = metrics["return"][:, -1]
        self.bar.set_postfix_str(f"steps {int(metrics['env_steps'][0, -1]):,}  return {np.mean(returns):.1f} "
                                 f"(min {np.min(returns):.1f}, max {np.max(returns):.1f})")
        self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def agent_grid(config: Config, grid: dict | None = None, seeds: int = 1, base_seed: int = 0) -> list[dict]:
    """The agents of a run: every point of `grid` for every seed. -> list of dicts, one per agent,
    {"seed": int, "k": ..., "beta": ..., and every other key of `grid`}.

    grid maps traced hyperparameters (HParams fields) to lists of values; k and beta default to
    the config's (beta is 0 for methods without supervision). An agent's PRNG key depends on
    its seed alone, so the same seed at another grid point starts from the same initialisation
    and sees the same env randomness.
    """
    grid = dict(grid or {})
    grid.setdefault("k", [config.k])
    grid.setdefault("beta", [config.beta if METHODS[config.method].supervised else 0.0])
    names = ["k", "beta", *sorted(set(grid) - {"k", "beta"})]
    points = itertools.product(*[list(grid[n]) for n in names])
    return [{"seed": base_seed + s, **dict(zip(names, p))} for p in points for s in range(seeds)]


def hparam_names(agents: list[dict]) -> list[str]:
    """The hyperparameter keys of the agents (k, beta, then any swept ones)."""
    return [n for n in agents[0] if n != "seed"]


def run(config: Config, grid: dict | None = None, seeds: int = 1, base_seed: int = 0, progress: bool = True,
        out=None, chunk=None) -> dict:
    """Train every agent of the grid (see agent_grid), vmapped. -> runner.execute's result, plus
    env steps/s.

    metrics: name -> np.ndarray [agents, num_evals, ...]; state: the final TrainState (leaves
    with a leading agents axis) when the agents ran as one group.
    """
    return execute(config, agent_grid(config, grid, seeds, base_seed), out, progress, chunk)


def execute(config: Config, agents: list[dict], out=None, progress: bool = True, chunk=None,
            programs: runner.Programs | None = None) -> dict:
    """runner.execute with a progress bar; with `out`, metrics.csv and curves.png hold every
    evaluation so far from each checkpoint on, so a long or interrupted run can be looked at
    before it ends."""
    bar = Progress(config.num_evals, progress)

    def saved(groups):
        write_metrics(Path(out), config, agents, groups)
        finished = sum(len(g["env_steps"]) for g in groups) == len(agents) and \
            groups[-1]["env_steps"].shape[1] == config.num_evals
        if not finished:  # a finished run's are drawn by write_outputs
            write_curves(Path(out), config, agents, groups)

    saved = None if out is None else saved
    try:
        result = runner.execute(config, agents, out, bar, chunk, programs=programs, saved=saved)
    finally:
        bar.close()
    result["env_steps_per_agent"] = int(result["metrics"]["env_steps"][0, -1])
    result["env_steps_per_s"] = runner.steps_per_second(result)
    return result


def execute_for_cli(config: Config, agents: list[dict], out: Path, progress: bool, chunk, command: str):
    """`execute` for a command line -> (result, None), or (None, exit code) once the reason the run
    stopped is printed: 130 on a signal (with the `--resume` line of `command`) or a Ctrl-C that
    aborts, 3 on a RunFailed, 2 on a checkpoint this version cannot resume."""
    try:
        return execute(config, agents, out, progress, chunk), None
    except runner.Interrupted as e:
        print(f"\n{e}. Resume with: python -m {command} --resume {out}", file=sys.stderr)
        return None, 130
    except KeyboardInterrupt:  # a Ctrl-C while compiling, or a second one while training
        kept = (f"; the last checkpoint is kept: python -m {command} --resume {out} continues from it"
                if any(out.glob("checkpoint/group-*/progress.json")) else " before the run's first checkpoint")
        print(f"\naborted by Ctrl-C{kept}", file=sys.stderr)
        return None, 130
    except runner.RunFailed as e:
        print(f"\nerror: {e}", file=sys.stderr)
        return None, 3
    except checkpoint.Incompatible as e:
        print(f"error: {e}", file=sys.stderr)
        return None, 2


def summarise(result) -> list[dict]:
    """Final return and state MSE per grid point (k, beta, ...): mean and std over seeds."""
    names = hparam_names(result["agents"])
    groups = defaultdict(list)
    for i, a in enumerate(result["agents"]):
        groups[tuple(a[n] for n in names)].append(i)
    rows = []
    m = result["metrics"]
    for point, idx in groups.items():
        ret, mse = m["return"][idx, -1], m["state_mse"][idx, -1]
        rows.append({**dict(zip(names, point)), "seeds": len(idx),
                     "return_mean": float(np.mean(ret)), "return_std": float(np.std(ret)),
                     "state_mse_mean": float(np.mean(mse)), "state_mse_std": float(np.std(mse)),
                     "state_mse_dims_mean": np.mean(m["state_mse_dims"][idx, -1], 0).tolist()})
    return rows


def point_label(point: dict) -> str:
    """{"k": 0, "beta": 1.0} -> "K=0, beta=1"."""
    return ", ".join(f"{'K' if n == 'k' else n}={v:g}" for n, v in point.items())


def write_spec(out: Path, config: Config, agents: list[dict], chunk) -> None:
    """What a resume needs: the resolved config and the agents (written before training)."""
    if jax.process_index() != 0:  # one process of a multi-host run writes the files
        return
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(to_dict(config), sort_keys=False))
    (out / "run.json").write_text(json.dumps({"agents": agents, "chunk": chunk}, indent=1))


def refuse_existing_run(out: Path, command: str) -> None:
    """ConfigError if `out` already holds a run (its checkpoints), naming `command`'s --resume."""
    if (out / "checkpoint").exists():
        raise ConfigError(f"{out} already holds a run; continue it with python -m {command} --resume {out}, "
                          "or choose another --out")


def load_run(out: Path) -> tuple[Config, list[dict], int | None]:
    """What write_spec wrote in `out`: (config, agents, chunk); ConfigError if it holds no run."""
    if not (out / "run.json").is_file():
        raise ConfigError(f"--resume: {out} holds no run (no run.json)")
    spec = json.loads((out / "run.json").read_text())
    return make_config(config_file=out / "config.yaml"), spec["agents"], spec["chunk"]


def write_csv(rows: list[dict], fields: list[str], path: Path) -> None:
    """One CSV row per dict of `rows`, columns `fields`."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def write_metrics(out: Path, config: Config, agents: list[dict], groups: list[dict]) -> None:
    """metrics.csv: a row per agent and evaluation. groups: metrics name -> [agents, evaluations, ...]
    of consecutive groups of `agents` from the first (later ones may have fewer evaluations, or
    be missing, in a run not yet finished). Written to a temporary file first, then renamed, so
    a reader never sees half a file."""
    if jax.process_index() != 0:  # one process of a multi-host run writes the files
        return
    scalar = [k for k, v in groups[0].items() if v.ndim == 2 and k != "env_steps"]
    state_names = config.make_env(pixels=False).state_names
    dims = [f"state_mse_{re.sub(r'[^0-9A-Za-z]+', '_', d)}" for d in state_names]  # "tip - target x": tip_target_x
    names = hparam_names(agents)
    partial = out / "metrics.csv.tmp"
    with open(partial, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["agent", "seed", *names, "eval", "env_steps", *scalar, *dims])
        rows = ((m, j) for m in groups for j in range(len(m["env_steps"])))  # agent i is row j of its group
        for i, (m, j) in enumerate(rows):
            a = agents[i]
            for e in range(m["env_steps"].shape[1]):
                w.writerow([i, a["seed"], *[a[n] for n in names], e, int(m["env_steps"][j, e]),
                            *[f"{m[k][j, e]:.6g}" for k in scalar], *[f"{v:.6g}" for v in m["state_mse_dims"][j, e]]])
    partial.replace(out / "metrics.csv")


def write_outputs(out: Path, config: Config, result, summary) -> None:
    if jax.process_index() != 0:  # one process of a multi-host run writes the files
        return
    m = result["metrics"]
    write_metrics(out, config, result["agents"], [m])
    state_names = config.make_env(pixels=False).state_names
    timing = ("compile_s", "run_s", "env_steps_per_s", "checkpoint_s", "device")
    info = {key: result[key] for key in ("compile_s", "run_s", "env_steps_per_agent", "env_steps_per_s", "checkpoint_s", "groups", "chunk")}
    info.update(device=jax.devices()[0].device_kind, agents=len(result["agents"]), state_names=list(state_names),
                summary=summary)
    if result["steps_run"] == 0 and (out / "summary.json").exists():  # a finished run opened again: keep its timing
        info.update({k: v for k, v in json.loads((out / "summary.json").read_text()).items() if k in timing})
    (out / "summary.json").write_text(json.dumps(info, indent=1))
    write_curves(out, config, result["agents"], [m])


def write_curves(out: Path, config: Config, agents: list[dict], groups: list[dict]) -> None:
    """curves.png: return and state MSE against env steps per grid point (mean, spread over seeds).
    groups as for write_metrics. Of a run not yet finished it draws the groups with the most
    evaluations: the groups done while a later one trains (its agents join when it is done), else
    the first so far."""
    if jax.process_index() != 0:
        return
    evals = max(g["env_steps"].shape[1] for g in groups)
    drawn = [g for g in groups if g["env_steps"].shape[1] == evals]  # the first groups: all but a last one begun
    m = {k: np.concatenate([g[k] for g in drawn]) for k in ("env_steps", "return", "state_mse")}
    names = hparam_names(agents)
    points = defaultdict(list)
    for i, a in enumerate(agents[: len(m["env_steps"])]):
        points[point_label({n: a[n] for n in names})].append(i)
    curves = {name: {"env_steps": m["env_steps"][idx[0]], "return": m["return"][idx], "state_mse": m["state_mse"][idx]}
              for name, idx in points.items()}
    partial = out / "curves.tmp.png"
    plots.learning_curves(curves, partial, f"{config.env}: {config.method} ({config.algo})")
    partial.replace(out / "curves.png")


def print_summary(config: Config, result, summary) -> None:
    print(f"\n{config.env} / {config.method} / {config.algo}: {len(result['agents'])} agents, "
          f"{result['env_steps_per_agent']:,} env steps each; compile {result['compile_s']:.1f} s, "
          f"run {result['run_s']:.1f} s, {result['env_steps_per_s']:,.0f} env steps/s summed")
    names = hparam_names(result["agents"])
    print("".join(f" {'K' if n == 'k' else n:>{max(5, len(n))}}" for n in names)
          + f" {'seeds':>5}  {'final return':>20}  {'state MSE (raw)':>22}")
    for r in summary:
        print("".join(f" {r[n]:>{max(5, len(n))}g}" for n in names)
              + f" {r['seeds']:>5}  {r['return_mean']:>10.1f} +- {r['return_std']:<7.1f}"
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
    p.add_argument("--env", help=f"one of {', '.join(envs.names())}")
    p.add_argument("--method", default=None, help=f"one of {', '.join(METHODS)} (default psrl)")
    p.add_argument("--algo", default=None, help="ddqn or ppo (default: the env's, from its config)")
    p.add_argument("--k", type=_numbers(int), default=None, help="latent features K: an int or a comma list (vmapped)")
    p.add_argument("--beta", type=_numbers(float), default=None, help="supervised weight: a float or a comma list")
    p.add_argument("--pretrain-frac", type=_numbers(float), default=None,
                   help="repr-first, policy-first: fraction of training before the switch; a float or a comma list")
    p.add_argument("--seeds", type=int, default=1, help="seeds per (K, beta), vmapped")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--total-steps", type=int, default=None, help="env steps per agent")
    p.add_argument("--config", default=None, help="YAML config file (default: configs/<env>.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--out", default=None, help="output folder (default: runs/<env>-<method>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the interrupted run in DIR")
    p.add_argument("--chunk", type=int, default=None, help="agents per vmapped group (default: as many as fit)")
    p.add_argument("--dry-run", action="store_true", help="print the plan (agents, memory per agent, groups) and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def check_env(name: str) -> None:
    """ConfigError naming the valid envs unless `name` is one."""
    if name not in envs.REGISTRY:
        raise ConfigError(f"unknown env {name!r}; valid envs: {', '.join(envs.REGISTRY)}")


def config_from_flags(env: str, config_file, overrides: dict, **flags) -> Config:
    """The config a command line (or sweep.run) gives: `config_file` (default
    configs/<env>.yaml), then `overrides` (the parsed --set KEY=VALUE items), then the config
    keys of `flags` that were given (not None)."""
    given = {key: value for key, value in flags.items() if value is not None}
    return make_config(env, config_file, {**overrides, **given})


def config_from_args(a) -> tuple[Config, dict]:
    check_env(a.env)
    if a.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1; got {a.seeds}")
    if a.chunk is not None and a.chunk < 1:
        raise ConfigError(f"--chunk must be >= 1; got {a.chunk}")
    ks = a.k or None
    betas = a.beta or None
    config = config_from_flags(a.env, a.config, parse_overrides(a.set), method=a.method, algo=a.algo,
                               total_steps=a.total_steps, k=max(ks) if ks else None)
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
    fracs = a.pretrain_frac or None
    if fracs and not method.pretrain:
        raise ConfigError(f"--pretrain-frac has no effect with method {config.method}; "
                          "methods with one: " + ", ".join(m for m, v in METHODS.items() if v.pretrain))
    for f in fracs or []:
        if not 0 <= f <= 1:
            raise ConfigError(f"--pretrain-frac must be in [0, 1]; got {f}")
    grid = {name: values for name, values in (("k", ks), ("beta", betas), ("pretrain_frac", fracs)) if values}
    return config, grid


def print_plan(config: Config, agents: list[dict], chunk) -> int:
    print(plan_line(config, agents, chunk))
    return 0


def plan_line(config: Config, agents: list[dict], chunk) -> str:
    """The run's agents, the device memory each needs (an estimate from its shapes) and the groups
    they would run in on this device."""
    trainer = runner.TRAINERS[config.algo].make_train(config)
    per_agent = runner.agent_bytes(config, trainer)
    device = jax.devices()[0]
    try:
        size = runner.plan_chunks(config, trainer, len(agents), chunk)
        groups = f"{-(-len(agents) // size)} group(s) of up to {size} agents"
    except runner.MemoryTooSmall as e:
        groups = f"does not fit: {e}"
    return (f"{config.env} / {config.method} / {config.algo}: {len(agents)} agent(s), {config.total_steps:,} env "
            f"steps each; about {per_agent / 2**20:,.1f} MiB of device memory per agent; {device.device_kind} with "
            f"{runner.device_memory_bytes() / 2**30:,.1f} GiB: {groups}")


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        if a.resume:
            out = Path(a.resume)
            config, agents, chunk = load_run(out)
        else:
            if a.env is None and a.config:  # a config written by a run or a sweep names its env
                a.env = load_yaml(a.config).get("env")
            if a.env is None:
                raise ConfigError(f"--env is required; valid envs: {', '.join(envs.REGISTRY)}")
            config, grid = config_from_args(a)
            agents = agent_grid(config, grid, a.seeds, a.seed)
            chunk = a.chunk
            if a.dry_run:
                return print_plan(config, agents, chunk)
            out = Path(a.out or f"runs/{config.env}-{config.method}-{time.strftime('%Y%m%d-%H%M%S')}")
            refuse_existing_run(out, "psrl_jax.train")
            write_spec(out, config, agents, chunk)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{'resuming' if a.resume else 'training'} {len(agents)} agent(s) on {config.env} with {config.method} "
          f"({config.algo}), {config.total_steps:,} env steps each; compiling...", flush=True)
    result, code = execute_for_cli(config, agents, out, not a.no_progress, chunk, "psrl_jax.train")
    if code is not None:
        return code
    summary = summarise(result)
    print_summary(config, result, summary)
    write_outputs(out, config, result, summary)
    print(f"wrote {out}/: config.yaml run.json metrics.csv summary.json curves.png checkpoint/")
    return 0


if __name__ == "__main__":
    sys.exit(main())

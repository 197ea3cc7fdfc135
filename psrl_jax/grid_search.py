"""Sweeps of traced hyperparameters: every point of a grid, times seeds, in one vmapped program.

    rows = sweep("cartpole", {"lr": [1e-4, 3e-4]}, seeds=4)      # one row per grid point and seed
    rank(rows, ["lr"])[0]                                         # the best point, mean over seeds

Only the hyperparameters of config.HParams can be swept: they enter training as traced values, so
every agent shares one compiled program. AUC, the area under the learning curve, is the mean of an
agent's evaluation returns over its num_evals evaluations (equally spaced in env steps, the last at
the end): it rewards learning early as well as ending high.
"""

from __future__ import annotations

import difflib
from collections import defaultdict
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml

from psrl_jax import plots, runner
from psrl_jax.agents import agent_grid, point_label
from psrl_jax.config import FIELDS, Config, ConfigError, HParams, config_from_flags, make_config, to_dict
from psrl_jax.jaxpr_use import used_inputs
from psrl_jax.observers import Observer, Observers, RunResult
from psrl_jax.outputs import agent_scores, curve_scores, write_csv
from psrl_jax.run_folder import RunFolder, write_atomic, write_text
from psrl_jax.trainers import make_trainer


def sweepable() -> list[str]:
    """The keys a sweep may vary: the traced hyperparameters (config.HParams fields)."""
    return list(HParams.__dataclass_fields__)


def effective_keys(config: Config) -> list[str]:
    """The sweepable keys that the compiled program reads with this config; the others have no
    effect (PPO's clip under DDQN, beta without a supervised loss, ...). Found by tracing one
    evaluation segment and dropping dead code (jaxpr_use), so no list of which key matters where
    is kept."""
    names = sweepable()
    trainer = make_trainer(config)

    def program(key, *values):
        hp = HParams(**dict(zip(names, values)))
        return trainer.run(trainer.init(key, hp), hp, jnp.int32(0), 1)

    hp = HParams.from_config(config)
    used = used_inputs(jax.make_jaxpr(program)(jax.random.key(0), *[getattr(hp, n) for n in names]))
    return [n for n, u in zip(names, used[1:]) if u]  # used[0] is the PRNG key


def check_grid(config: Config, grid: dict) -> dict[str, list]:
    """The grid with every value checked and converted as a config value (so ranges come from
    config.py). Raises ConfigError for a key that is unknown, not traced (it changes shapes or
    is fixed at compile time), without effect under this config, or for a bad value."""
    keys = sweepable()
    if not grid:
        raise ConfigError(f"nothing to sweep: give --grid KEY=V1,V2,...; sweepable keys: {', '.join(keys)}")
    for key in grid:
        if key not in keys:
            close = difflib.get_close_matches(key, keys, n=1)
            why = (f"cannot sweep {key!r}: it is fixed when the program is compiled (a shape or a static setting)"
                   if key in FIELDS else f"unknown key {key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            raise ConfigError(f"{why}; sweepable keys: {', '.join(keys)}")
    checked = {}
    for key, values in grid.items():
        if not values:
            raise ConfigError(f"{key} has no values to sweep")
        values = [getattr(make_config(overrides={**to_dict(config), key: v}), key) for v in values]
        if len(set(values)) < len(values):
            raise ConfigError(f"{key} lists a value twice: {values}")
        checked[key] = values
    used = effective_keys(config)
    for key in checked:
        if key not in used:
            raise ConfigError(f"{key} has no effect on {config.env} with method {config.method} and algo "
                              f"{config.algo} (training never reads it); keys that do: {', '.join(used)}")
    return checked


def table(result: RunResult, keys: list[str]) -> list[dict]:
    """One row per agent: its values of the swept `keys`, seed, final_return (the last
    evaluation's), auc (the mean of its evaluation returns) and final_state_mse (raw units; NaN
    for methods without a state predictor)."""
    return [{**{n: a[n] for n in keys}, "seed": a["seed"], **agent_scores(result, i)}
            for i, a in enumerate(result.agents)]


def folder_table(folder: RunFolder, keys: list[str]) -> list[dict]:
    """`table`'s rows from a run folder's files (its agents, metrics.csv), checkpoints or not: a finished
    sweep read back without compiling."""
    evals = defaultdict(list)  # agent -> its (eval, return, state_mse)
    for row in folder.read_metrics():
        evals[int(row["agent"])].append((int(row["eval"]), float(row["return"]), float(row["state_mse"])))
    rows = []
    for i, a in enumerate(folder.read_agents()):
        _, returns, mse = zip(*sorted(evals[i]))
        rows.append({**{n: a[n] for n in keys}, "seed": a["seed"], **curve_scores(returns, mse)})
    return rows


def rank(rows: list[dict], keys: list[str]) -> list[dict]:
    """Grid points, best first by mean final return over seeds: the swept values, seeds,
    return_mean, return_std, auc_mean, auc_std, state_mse_mean (ties keep the agents' order)."""
    groups = defaultdict(list)
    for r in rows:
        groups[tuple(r[n] for n in keys)].append(r)
    points = []
    for point, rs in groups.items():
        ret, auc, mse = (np.array([r[c] for r in rs]) for c in ("final_return", "auc", "final_state_mse"))
        points.append({**dict(zip(keys, point)), "seeds": len(rs), "return_mean": float(ret.mean()),
                       "return_std": float(ret.std()), "auc_mean": float(auc.mean()), "auc_std": float(auc.std()),
                       "state_mse_mean": float(mse.mean())})
    return sorted(points, key=lambda p: -p["return_mean"])


def best_config(config: Config, ranking: list[dict], keys: list[str]) -> Config:
    """The sweep's config with the best grid point's values."""
    return config.replace(**{n: ranking[0][n] for n in keys})


def start_folder(folder: RunFolder, config: Config, grid: dict, agents: list[dict], chunk) -> None:
    """A new sweep's folder: the run's spec and sweep.json (the grid). Refuses a folder that already
    holds a run."""
    folder.refuse_existing("psrl_jax.sweep")
    folder.write_spec(config, agents, chunk)
    folder.write_sweep(grid)


class SweepWriter(Observer):
    """At the end of a sweep with a folder: sweep.csv (`table`), sweep.png (plots.sweep_figure) and
    best.yaml (the best point's resolved config)."""

    def __init__(self, folder: RunFolder, config: Config, grid: dict):
        self.folder, self.config, self.grid = folder, config, grid

    def on_done(self, result):
        if jax.process_index() != 0:
            return
        keys = list(self.grid)
        rows = table(result, keys)
        ranking = rank(rows, keys)
        write_csv([{**r, **{c: f"{r[c]:.6g}" for c in ("final_return", "auc", "final_state_mse")}} for r in rows],
                  list(rows[0]), self.folder.sweep_table_file)
        best = ranking[0]
        title = f"{self.config.env}: {self.config.method} ({self.config.algo}), {best['seeds']} seed(s)"
        write_atomic(self.folder.sweep_plot_file, lambda path: plots.sweep_figure(self.grid, ranking, path, title))
        header = (f"# best point of the sweep in {self.folder.path}: {point_label({n: best[n] for n in keys})}, "
                  f"final return {best['return_mean']:.1f} +- {best['return_std']:.1f} over {best['seeds']} seed(s)\n")
        resolved = yaml.safe_dump(to_dict(best_config(self.config, ranking, keys)), sort_keys=False)
        write_text(self.folder.best_config_file, header + resolved)


def format_ranking(config: Config, result: RunResult, ranking: list[dict], keys: list[str]) -> str:
    """The sweep's timing, then the grid points best first: values, seeds, final return, AUC, MSE."""
    widths = [max(8, len(n) + 1) for n in keys]
    lines = [f"\n{config.env} / {config.method} / {config.algo}: {len(ranking)} grid point(s), "
             f"{len(result.agents)} agents, {result.env_steps_per_agent:,} env steps each; compile "
             f"{result.compile_s:.1f} s, run {result.run_s:.1f} s, {result.env_steps_per_s:,.0f} env steps/s summed",
             f"{'rank':>4}" + "".join(f"{n:>{w}}" for n, w in zip(keys, widths))
             + f" {'seeds':>5}  {'final return':>20}  {'AUC':>8}  {'state MSE':>10}"]
    for i, p in enumerate(ranking, 1):
        lines.append(f"{i:>4}" + "".join(f"{p[n]:>{w}g}" for n, w in zip(keys, widths))
                     + f" {p['seeds']:>5}  {p['return_mean']:>10.1f} +- {p['return_std']:<7.1f}"
                     f"  {p['auc_mean']:>8.1f}  {p['state_mse_mean']:>10.4g}")
    return "\n".join(lines)


def sweep(env: str, grid: dict, seeds: int = 1, *, method: str | None = None, algo: str | None = None,
          total_steps: int | None = None, config_file: str | None = None, overrides: dict | None = None,
          base_seed: int = 0, out: str | Path | None = None, chunk: int | None = None,
          observer: Observer | None = None) -> list[dict]:
    """Sweep `grid` on `env` from Python (a notebook). -> the sweep table: a list of dicts, one
    per grid point and seed, {<swept key>: value, ..., "seed", "final_return", "auc",
    "final_state_mse"} (see `table`; `rank(rows, list(grid))` gives the ranked points).

    grid: sweepable key (see `sweepable()`) -> list of values, e.g. {"lr": [1e-4, 3e-4]};
    seeds per grid point, from base_seed. The config is make_config(env, config_file,
    overrides) with method, algo and total_steps set where given. With `out`, writes what
    the CLI writes there (and checkpoints, so an interrupted sweep resumes with
    `python -m psrl_jax.sweep --resume OUT`); without, nothing is written.
    Raises ConfigError (before anything compiles) for a bad key, value or option, or an `out`
    that already holds a run.
    """
    config = config_from_flags(env, config_file, overrides or {}, method=method, algo=algo, total_steps=total_steps)
    if seeds < 1:
        raise ConfigError(f"seeds must be >= 1; got {seeds}")
    grid = check_grid(config, grid)
    agents = agent_grid(config, grid, seeds, base_seed)
    folder = None if out is None else RunFolder(out)
    if folder is not None:
        start_folder(folder, config, grid, agents, chunk)
        observer = Observers([observer, SweepWriter(folder, config, grid)])
    result = runner.run_agents(config, agents, folder, observer, chunk)
    return table(result, list(grid))


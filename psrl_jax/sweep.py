"""Sweep traced hyperparameters: every point of a grid, times seeds, in one vmapped program.

    python -m psrl_jax.sweep --env cartpole --grid k=0,1,2,4 --grid beta=0,0.1,1,10 --grid lr=1e-4,3e-4 --seeds 8
    python -m psrl_jax.sweep --env pendulum --grid ent_coef=0,0.01,0.03 --seeds 4 --out runs/pendulum-ent
    python -m psrl_jax.sweep --resume runs/pendulum-ent

Only the hyperparameters of config.HParams can be swept: they enter training as traced
values, so every agent shares one compiled program (run in memory-sized groups, as by the
trainer). Writes to --out the trainer's outputs (config.yaml, run.json, metrics.csv,
summary.json, curves.png, checkpoint/; `python -m psrl_jax.train --resume DIR` continues an
interrupted sweep too), and sweep.json (the grid), sweep.csv (one row per grid point and
seed: the swept values, seed, final return, AUC, final state MSE), sweep.png (a heatmap of
the mean final return for two swept keys, lines for one, ranked bars otherwise) and
best.yaml (the best point's resolved config: `python -m psrl_jax.train --config
DIR/best.yaml` trains it).

AUC, the area under the learning curve, is the mean of an agent's evaluation returns over
its num_evals evaluations (equally spaced in env steps, the last at the end): it rewards
learning early as well as ending high.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
import yaml
from jax.interpreters import partial_eval as pe

from psrl_jax import plots, runner, train
from psrl_jax.config import FIELDS, Config, ConfigError, HParams, make_config, parse_overrides, to_dict

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

BARS = 25  # grid points shown in the ranked bar chart


def sweepable() -> list[str]:
    """The keys a sweep may vary: the traced hyperparameters (config.HParams fields)."""
    return list(HParams.__dataclass_fields__)


def effective_keys(config: Config) -> list[str]:
    """The sweepable keys that the compiled program reads with this config; the others have no
    effect (PPO's clip under DDQN, beta without a supervised loss, ...). Found by tracing one
    evaluation segment and dropping dead code, so no list of which key matters where is kept."""
    names = sweepable()
    trainer = runner.TRAINERS[config.algo].make_train(config)

    def program(key, *values):
        hp = HParams(**dict(zip(names, values)))
        return trainer.run(trainer.init(key, hp), hp, jnp.int32(0), 1)

    hp = HParams.from_config(config)
    jaxpr = jax.make_jaxpr(program)(jax.random.key(0), *[getattr(hp, n) for n in names]).jaxpr
    _, used = pe.dce_jaxpr(jaxpr, [True] * len(jaxpr.outvars))
    return [n for n, u in zip(names, used[1:]) if u]  # used[0] is the PRNG key


def parse_grid(items: list[str]) -> dict[str, list]:
    """['k=0,1', 'lr=1e-4,3e-4'] -> {'k': [0, 1], 'lr': [0.0001, 0.0003]} (values read as YAML, unchecked)."""
    grid = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--grid expects KEY=V1,V2,...; got {item!r}")
        if key in grid:
            raise ConfigError(f"--grid {key} is given twice; list its values in one --grid {key}=V1,V2,...")
        grid[key] = [parse_overrides([f"{key}={v}"])[key] for v in text.split(",") if v.strip()]
    return grid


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


def table(result, keys: list[str]) -> list[dict]:
    """One row per agent: its values of the swept `keys`, seed, final_return (the last
    evaluation's), auc (the mean of its evaluation returns) and final_state_mse (raw units; NaN
    for methods without a state predictor)."""
    m = result["metrics"]
    return [{**{n: a[n] for n in keys}, "seed": a["seed"], "final_return": float(m["return"][i, -1]),
             "auc": float(np.mean(m["return"][i])), "final_state_mse": float(m["state_mse"][i, -1])}
            for i, a in enumerate(result["agents"])]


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


def plot_sweep(grid: dict, ranking: list[dict], path: str | Path, title: str) -> Path:
    """Mean final return over the grid: a heatmap when two keys vary (cells labelled), mean
    +- std over seeds (and AUC) against the value when one does, else ranked bars of the
    best BARS points."""
    varying = [n for n, v in grid.items() if len(v) > 1]

    def point(**values):  # keys with one value are the same at every point
        return next(p for p in ranking if all(p[n] == v for n, v in values.items()))

    if len(varying) == 2:
        a, b = varying
        z = np.array([[point(**{a: u, b: v})["return_mean"] for v in grid[b]] for u in grid[a]])
        fig, ax = plt.subplots(figsize=(2.5 + 1.1 * len(grid[b]), 1.8 + 0.7 * len(grid[a])))
        image = ax.imshow(z, cmap="viridis", aspect="auto", origin="lower")
        middle = (z.min() + z.max()) / 2
        for (i, j), value in np.ndenumerate(z):
            ax.text(j, i, f"{value:.1f}", ha="center", va="center", color="k" if value > middle else "w", fontsize=8)
        ax.set_xticks(range(len(grid[b])), [f"{v:g}" for v in grid[b]])
        ax.set_yticks(range(len(grid[a])), [f"{v:g}" for v in grid[a]])
        ax.set_xlabel(b)
        ax.set_ylabel(a)
        fig.colorbar(image, ax=ax, label="mean final return")
    elif len(varying) == 1:
        (key,) = varying
        points = [point(**{key: v}) for v in grid[key]]
        x = np.arange(len(points))  # evenly spaced, labelled with the values (which may be 0 or span decades)
        fig, ax = plt.subplots(figsize=(6, 4))
        for stat, label in (("return", "final return"), ("auc", "AUC (mean evaluation return)")):
            mean, std = np.array([p[f"{stat}_mean"] for p in points]), np.array([p[f"{stat}_std"] for p in points])
            ax.plot(x, mean, marker="o", label=label)
            ax.fill_between(x, mean - std, mean + std, alpha=0.25)
        ax.set_xticks(x, [f"{v:g}" for v in grid[key]])
        ax.set_xlabel(key)
        ax.set_ylabel("return, mean +- std over seeds")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    else:
        top = ranking[:BARS]
        fig, ax = plt.subplots(figsize=(7, 1.5 + 0.3 * len(top)))
        y = np.arange(len(top))
        ax.barh(y, [p["return_mean"] for p in top], xerr=[p["return_std"] for p in top], alpha=0.8)
        ax.set_yticks(y, [train.point_label({n: p[n] for n in grid}) for p in top], fontsize=8)
        ax.invert_yaxis()  # best on top
        ax.set_xlabel("final return, mean +- std over seeds")
        ax.grid(alpha=0.3, axis="x")
        if len(ranking) > BARS:
            title += f" (best {BARS} of {len(ranking)} points)"
    ax.set_title(title, fontsize=10)
    return plots.save(fig, path)


def prepare(out: Path, config: Config, grid: dict, agents: list[dict], chunk) -> None:
    """What a resume needs, written before training: the trainer's config.yaml and run.json,
    and sweep.json (the grid). Refuses a folder that already holds a run."""
    train.refuse_existing_run(out, "psrl_jax.sweep")
    train.write_spec(out, config, agents, chunk)
    if jax.process_index() == 0:
        (out / "sweep.json").write_text(json.dumps({"grid": grid}, indent=1))


def write_outputs(out: Path, config: Config, grid: dict, result, rows: list[dict], ranking: list[dict]) -> None:
    """The trainer's metrics.csv, summary.json and curves.png, and sweep.csv, sweep.png, best.yaml."""
    if jax.process_index() != 0:  # one process of a multi-host run writes the files
        return
    keys = list(grid)
    train.write_outputs(out, config, result, train.summarise(result))
    train.write_csv([{**r, **{c: f"{r[c]:.6g}" for c in ("final_return", "auc", "final_state_mse")}} for r in rows],
                    list(rows[0]), out / "sweep.csv")
    best = ranking[0]
    title = f"{config.env}: {config.method} ({config.algo}), {best['seeds']} seed(s)"
    plot_sweep(grid, ranking, out / "sweep.png", title)
    header = (f"# best point of the sweep in {out}: {train.point_label({n: best[n] for n in keys})}, final return "
              f"{best['return_mean']:.1f} +- {best['return_std']:.1f} over {best['seeds']} seed(s)\n")
    resolved = yaml.safe_dump(to_dict(best_config(config, ranking, keys)), sort_keys=False)
    (out / "best.yaml").write_text(header + resolved)


def print_ranking(config: Config, result, ranking: list[dict], keys: list[str]) -> None:
    print(f"\n{config.env} / {config.method} / {config.algo}: {len(ranking)} grid point(s), "
          f"{len(result['agents'])} agents, {result['env_steps_per_agent']:,} env steps each; compile "
          f"{result['compile_s']:.1f} s, run {result['run_s']:.1f} s, "
          f"{result['env_steps_per_s']:,.0f} env steps/s summed")
    widths = [max(8, len(n) + 1) for n in keys]
    print(f"{'rank':>4}" + "".join(f"{n:>{w}}" for n, w in zip(keys, widths))
          + f" {'seeds':>5}  {'final return':>20}  {'AUC':>8}  {'state MSE':>10}")
    for i, p in enumerate(ranking, 1):
        print(f"{i:>4}" + "".join(f"{p[n]:>{w}g}" for n, w in zip(keys, widths))
              + f" {p['seeds']:>5}  {p['return_mean']:>10.1f} +- {p['return_std']:<7.1f}"
              f"  {p['auc_mean']:>8.1f}  {p['state_mse_mean']:>10.4g}")


def run(env: str, grid: dict, seeds: int = 1, *, method: str | None = None, algo: str | None = None,
        total_steps: int | None = None, config_file: str | None = None, overrides: dict | None = None,
        base_seed: int = 0, out: str | Path | None = None, chunk: int | None = None,
        progress: bool = True) -> list[dict]:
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
    config = train.config_from_flags(env, config_file, overrides or {}, method=method, algo=algo,
                                     total_steps=total_steps)
    if seeds < 1:
        raise ConfigError(f"seeds must be >= 1; got {seeds}")
    grid = check_grid(config, grid)
    agents = train.agent_grid(config, grid, seeds, base_seed)
    if out is not None:
        out = Path(out)
        prepare(out, config, grid, agents, chunk)
    result = train.execute(config, agents, out, progress, chunk)
    rows = table(result, list(grid))
    if out is not None:
        write_outputs(out, config, grid, result, rows, rank(rows, list(grid)))
    return rows


def build_parser() -> argparse.ArgumentParser:
    """The trainer's options (--k, --beta, ... sweep as in the trainer), plus --grid."""
    p = argparse.ArgumentParser(prog="python -m psrl_jax.sweep", description=__doc__.split("\n")[0],
                                parents=[train.build_parser()], conflict_handler="resolve")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help=f"values of a traced hyperparameter (repeatable; every combination is a grid point): "
                        f"{', '.join(sweepable())}")
    p.add_argument("--seeds", type=int, default=1, help="seeds per grid point, vmapped")
    p.add_argument("--out", default=None, help="output folder (default: runs/sweep-<env>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the interrupted sweep in DIR")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        if a.resume:
            out = Path(a.resume)
            if not (out / "sweep.json").is_file():
                raise ConfigError(f"--resume: {out} holds no sweep (no sweep.json)"
                                  + ("; continue a training run with python -m psrl_jax.train --resume"
                                     if (out / "run.json").is_file() else ""))
            config, agents, chunk = train.load_run(out)
            grid = json.loads((out / "sweep.json").read_text())["grid"]
        else:
            if a.env is None:
                raise ConfigError("--env is required; see --help")
            config, flags = train.config_from_args(a)  # the trainer's checks; its --k, --beta, ... sweep too
            extra = parse_grid(a.grid)
            twice = sorted(set(flags) & set(extra))
            if twice:
                raise ConfigError(f"{twice[0]} is given twice, as --{twice[0].replace('_', '-')} and in --grid; "
                                  "give it once")
            grid = check_grid(config, {**flags, **extra})
            agents = train.agent_grid(config, grid, a.seeds, a.seed)
            chunk = a.chunk
            if a.dry_run:
                return train.print_plan(config, agents, chunk)
            out = Path(a.out or f"runs/sweep-{config.env}-{time.strftime('%Y%m%d-%H%M%S')}")
            prepare(out, config, grid, agents, chunk)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    keys = list(grid)
    seeds = len({agent["seed"] for agent in agents})
    print(f"{'resuming' if a.resume else 'sweeping'} {', '.join(keys)}: {len(agents) // seeds} grid point(s) x "
          f"{seeds} seed(s) = {len(agents)} agent(s) on {config.env} with {config.method} "
          f"({config.algo}), {config.total_steps:,} env steps each; compiling...", flush=True)
    result, code = train.execute_for_cli(config, agents, out, not a.no_progress, chunk, "psrl_jax.sweep")
    if code is not None:
        return code
    rows = table(result, keys)
    ranking = rank(rows, keys)
    print_ranking(config, result, ranking, keys)
    write_outputs(out, config, grid, result, rows, ranking)
    print(f"wrote {out}/: config.yaml run.json sweep.json metrics.csv summary.json curves.png checkpoint/ "
          f"sweep.csv sweep.png best.yaml\nbest: {train.point_label({n: ranking[0][n] for n in keys})}; train it "
          f"with: python -m psrl_jax.train --config {out / 'best.yaml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

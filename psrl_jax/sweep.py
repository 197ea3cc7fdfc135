"""Sweep traced hyperparameters: every point of a grid, times seeds, in one vmapped program.

    python -m psrl_jax.sweep --env cartpole --grid k=0,1,2,4 --grid beta=0,0.1,1,10 --grid lr=1e-4,3e-4 --seeds 8
    python -m psrl_jax.sweep --env pendulum --grid ent_coef=0,0.01,0.03 --seeds 4 --out runs/pendulum-ent
    python -m psrl_jax.sweep --resume runs/pendulum-ent

Only the hyperparameters of config.HParams can be swept (grid_search.py): every agent shares one
compiled program, run in memory-sized groups as by the trainer. Writes to --out the trainer's
outputs (`python -m psrl_jax.train --resume DIR` continues an interrupted sweep too), and
sweep.json (the grid), sweep.csv (one row per grid point and seed: the swept values, seed, final
return, AUC, final state MSE), sweep.png (a heatmap of the mean final return for two swept keys,
lines for one, ranked bars otherwise) and best.yaml (the best point's resolved config:
`python -m psrl_jax.train --config DIR/best.yaml` trains it).
"""

from __future__ import annotations

import argparse
import sys

from psrl_jax import cli, grid_search, memory
from psrl_jax.agents import agent_grid, point_label
from psrl_jax.config import ConfigError
from psrl_jax.loggers import check_loggers
from psrl_jax.run_folder import RunFolder

COMMAND = "psrl_jax.sweep"


def build_parser():
    """The trainer's options (--k, --beta, ... sweep as in the trainer), plus --grid."""
    p = argparse.ArgumentParser(prog=f"python -m {COMMAND}", description=__doc__.split("\n")[0],
                                parents=[cli.training_parser(f"python -m {COMMAND}", "")], conflict_handler="resolve")
    # the parent's --version and --list-keys come along
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help=f"values of a traced hyperparameter (repeatable; every combination is a grid point): "
                        f"{', '.join(grid_search.sweepable())}")
    p.add_argument("--seeds", type=int, default=1, help="seeds per grid point, vmapped")
    p.add_argument("--out", default=None, help="output folder (default: runs/sweep-<env>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the interrupted sweep in DIR")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    with cli.compile_cache(a) as cache:
        return _sweep(a, cache)


def _sweep(a, cache: str) -> int:
    try:
        check_loggers(a.log)
        if a.resume:
            folder = RunFolder(a.resume)
            if not folder.holds_sweep():
                raise ConfigError(f"--resume: {a.resume} holds no sweep (no {folder.sweep_file.name})"
                                  + ("; continue a training run with python -m psrl_jax.train --resume"
                                     if folder.holds_run() else ""))
            config, agents, chunk = folder.load_spec()
            grid = folder.read_sweep()
        else:
            if a.env is None:
                raise ConfigError("--env is required; see --help")
            config, flags = cli.config_from_args(a)  # the trainer's checks; its --k, --beta, ... sweep too
            extra = cli.parse_grid(a.grid)
            twice = sorted(set(flags) & set(extra))
            if twice:
                raise ConfigError(f"{twice[0]} is given twice, as --{twice[0].replace('_', '-')} and in --grid; "
                                  "give it once")
            grid = grid_search.check_grid(config, {**flags, **extra})
            agents = agent_grid(config, grid, a.seeds, a.seed)
            chunk = a.chunk
            if a.dry_run:
                print(memory.plan_text(config, agents, chunk))
                print(cache)
                return 0
            folder = RunFolder(a.out or cli.default_out(f"sweep-{config.env}"))
            grid_search.start_folder(folder, config, grid, agents, chunk)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    keys = list(grid)
    seeds = len({agent["seed"] for agent in agents})
    print(f"{'resuming' if a.resume else 'sweeping'} {', '.join(keys)}: {len(agents) // seeds} grid point(s) x "
          f"{seeds} seed(s) = {len(agents)} agent(s) on {config.env} with {config.method} "
          f"({config.algo}), {config.total_steps:,} env steps each; {cache}; compiling...", flush=True)
    result, code = cli.run_for_shell(config, agents, folder, not a.no_progress, chunk, COMMAND,
                                     grid_search.SweepWriter(folder, config, grid), a.log)
    if code is not None:
        return code
    ranking = grid_search.rank(grid_search.table(result, keys), keys)
    print(grid_search.format_ranking(config, result, ranking, keys))
    print(f"wrote {folder.path}/: {folder.listing(sweep=True)}\nbest: {point_label({n: ranking[0][n] for n in keys})}; "
          f"train it with: python -m psrl_jax.train --config {folder.best_config_file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

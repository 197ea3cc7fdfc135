"""Reproduce the paper's experiments: every method on every env, Figures 2-5, Table 1, a report.

    python -m psrl_jax.reproduce                                  # six envs, 8 seeds, configs/<env>.yaml budgets
    python -m psrl_jax.reproduce --envs cartpole,pendulum --seeds 4 --out results/
    python -m psrl_jax.reproduce --envs cartpole --seeds 2 --total-steps 20000 --set image_size=32
    python -m psrl_jax.reproduce --envs reacher --cells psrl     # one cell first: Table 1's, probed
    python -m psrl_jax.reproduce --dry-run --out results/       # what a run would skip, resume and train
    python -m psrl_jax.reproduce --merge machine-a/results machine-b/results --out results/   # parts made one
    python -m psrl_jax.reproduce --unmarked --out results/      # both CartPoles again, frames without the marker

Per env, six cells (experiment.py; `--cells` picks some), each one compiled program vmapped over
seeds (and its grid), each a training run folder out/<env>/<cell>/ as `psrl_jax.train` writes it.
A finished cell (summary.json) is skipped on a rerun, an interrupted one resumed from its
checkpoints; a folder holding another config or grid is refused. Then, from the cells' own
files (so a rerun that trains nothing writes them again), writes (the figures, table and
report by `psrl_jax.report`):
    out/<env>/psrl/probe.json   Table 1's per-agent numbers: test MSE of g(o) for PSRL-0 and
                                E2E-(0+n), and a linear probe of each g (state_probe.py)
    out/figures/fig2_ddqn.png, fig3_ppo.png              the paper's Figures 2 and 3: return
        against env steps, mean and +- std over seeds; a row per env, columns PSRL-0 and the
        baselines, PSRL-K over K, E2E-(K+n) beside PSRL-K
    out/figures/fig4_ablations_ddqn.png, fig5_ablations_ppo.png    Figures 4 and 5: PSRL-0,
        repr-first and policy-first; a row per env, a column per pretrain_frac
    out/table1.csv, out/table1.md   Table 1, mean +- std over seeds, beside the paper's
    out/report.md                   the paper's claims env by env, each with our numbers and
                                    a verdict computed from them
    out/timing.json                 wall, compile and run time per cell and per env
Figures and rows cover every env folder under out, not only the envs of this invocation.
`--merge DIR ...` trains nothing: it copies the finished cells of other results folders into out
(reproduction.merge), then writes the figures, table and report of everything there.
`--unmarked` runs (or merges) the grid of the envs whose configs set last_action (both CartPoles)
again without the marker, as the paper observes them, into out/unmarked/, a results folder of its
own; out/report.md then sets it beside the marked grid.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax

from psrl_jax import cli, reproduction
from psrl_jax.config import ConfigError
from psrl_jax.experiment import CELLS, ENVS, SEEDS, marked_envs
from psrl_jax.report import write_results
from psrl_jax.run_folder import ResultsFolder


def build_parser() -> argparse.ArgumentParser:
    p = cli.experiment_parser("python -m psrl_jax.reproduce", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=None, help=f"seeds per method and grid point, vmapped (default {SEEDS})")
    p.add_argument("--out", default="results", help="output folder (default results/)")
    p.add_argument("--cells", default=None, help=f"comma list of cells to run (default all: {', '.join(CELLS)}; "
                   "adqn is the DDQN envs', appo the PPO envs')")
    p.add_argument("--dry-run", action="store_true",
                   help="print what a run would do with each cell (skip, resume, train; agents, memory), or which "
                        "cells --merge would copy, and exit")
    p.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                   help="train nothing: copy the finished cells of these results folders (of --envs and --cells) "
                        "into --out, then write the results of everything there")
    p.add_argument("--unmarked", action="store_true",
                   help="the grid without the last-action marker (last_action=false) into OUT/unmarked/, of the "
                        f"envs whose configs set it (default: {', '.join(marked_envs())}); out/report.md sets it "
                        "beside the marked grid")
    return p


def unmarked_overrides(names: list[str], overrides: dict) -> dict:
    """--unmarked's override, last_action=false, for envs whose configs set the marker. Raises ConfigError."""
    if "last_action" in overrides:
        raise ConfigError("--unmarked sets last_action=false itself; leave it out of --set")
    marked = marked_envs()
    for name in names:
        if name not in marked:
            raise ConfigError(f"--unmarked: {name}'s config shows no last-action marker, so its grid is the "
                              f"paper's already; envs with the marker: {', '.join(marked)}")
    return {"last_action": False}


def main(argv=None) -> int:
    return cli.run_experiment_command(build_parser(), argv, _reproduce, saved="cells")


def _reproduce(a, cache: str) -> int:
    names, overrides = cli.experiment_args(a, marked_envs() if a.unmarked else ENVS)
    cells = None if a.cells is None else [c.strip() for c in a.cells.split(",")]
    seeds = SEEDS if a.seeds is None else a.seeds  # None tells --merge that none was given
    grid = ResultsFolder(a.out).unmarked if a.unmarked else Path(a.out)  # the folder this run fills
    t0 = time.perf_counter()
    if a.merge is not None:
        if overrides or a.seeds is not None:
            raise ConfigError("--merge trains nothing: it takes --envs, --cells and --out, "
                              "not --seeds, --set or --total-steps")
        reproduction.check_cells(cells or [])
        merged = reproduction.merge(a.merge, grid, names, cells, copy=not a.dry_run)
        if a.dry_run:
            print(f"would merge {len(merged)} cell(s) into {grid}/: {', '.join(merged)}")
            return 0
        done = f"merged {len(merged)} cell(s) ({', '.join(merged)})"
    else:
        if a.unmarked:
            overrides = {**overrides, **unmarked_overrides(names, overrides)}
        if a.dry_run:
            print(reproduction.format_cells(reproduction.experiment_cells(names, seeds, grid, overrides, cells), grid))
            return 0
        print(cache, flush=True)
        reproduction.run_experiment(names, seeds, grid, overrides, cells, not a.no_progress)
        done = f"{len(names)} env(s) in {time.perf_counter() - t0:.0f} s"
    if jax.process_index() != 0:  # one process of a multi-host run writes the files
        return 0
    results = ResultsFolder(grid)
    written = write_results(a.out)  # a cell's file that does not read (files.BrokenFile): ConfigError, one line
    print(f"{done}; wrote {a.out}/: " + ", ".join(str(p.relative_to(a.out)) for p in [results.timing_file, *written]))
    failed = [(env, cell) for env, e in results.load_timing()["envs"].items()
              for cell, t in e["cells"].items() if t["status"] == "failed"]
    if failed:
        print("error: failed cells: " + ", ".join(f"{e}/{c}" for e, c in failed), file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Tune every method of Figures 2 and 3 with the same budget, and choose each one's values by AUC.

    python -m psrl_jax.tune --envs cartpole,pendulum                 # into results/tuning/
    python -m psrl_jax.tune --envs acrobot --methods e2e,psrl --seeds 2 --total-steps 200000
    python -m psrl_jax.tune --envs cartpole --write-configs          # the choices into configs/cartpole.yaml
    python -m psrl_jax.tune --dry-run                                # each sweep's agents and memory

Per env, each of true-state, e2e, e2e-bottleneck (E2E-(0+n)), adqn or appo, and psrl (PSRL-0) sweeps
the learning rate at a third, one and three times the config's, times one key of its algorithm at two
values (tuning.py), with 3 seeds per point from seed 100 (the grid's seeds start at 0): one sweep
folder out/<env>/<method>/ each, resumed when interrupted and read back when finished. Writes
out/tuning.json (every point's mean AUC and final return), out/tuning.md (a table per env) and
out/<env>-methods.yaml (the chosen `methods:` section); --write-configs puts that section in the env's
config, where `psrl_jax.reproduce` reads it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax

from psrl_jax import cli, memory, tuning
from psrl_jax.config import METHOD_SECTION, env_config_path, load_yaml
from psrl_jax.experiment import TUNE_SEEDS
from psrl_jax.run_folder import write_text


def build_parser() -> argparse.ArgumentParser:
    p = cli.experiment_parser("python -m psrl_jax.tune", description=__doc__.split("\n")[0])
    p.add_argument("--methods", default=None, help="comma list of methods to tune (default all five of each env's)")
    p.add_argument("--seeds", type=int, default=TUNE_SEEDS, help=f"seeds per point (default {TUNE_SEEDS})")
    p.add_argument("--out", default="results/tuning", help="output folder (default results/tuning/)")
    p.add_argument("--write-configs", action="store_true",
                   help="write each env's chosen values into the methods: section of its config file")
    p.add_argument("--dry-run", action="store_true", help="print each sweep's agents and memory plan, and exit")
    return p


def main(argv=None) -> int:
    return cli.run_experiment_command(build_parser(), argv, _tune, saved="sweeps")


def _tune(a, cache: str) -> int:
    names, overrides = cli.experiment_args(a)
    methods = None if a.methods is None else [m.strip() for m in a.methods.split(",") if m.strip()]
    if a.dry_run:
        for env, name, config, _, agents, folder in tuning.plan(names, a.out, a.seeds, overrides, methods):
            print(f"{env} / {name} -> {folder.path}: {memory.plan_text(config, agents, None)}")
        return 0
    print(cache, flush=True)
    result = tuning.tune(names, a.out, a.seeds, overrides, methods, not a.no_progress)
    if jax.process_index() != 0:
        return 0
    written = [Path(a.out) / tuning.TUNING_FILE, Path(a.out) / tuning.TUNING_TABLE]
    for env in names:
        chosen = tuning.sections(result, env)
        write_text(Path(a.out) / f"{env}-methods.yaml", tuning.section_yaml(chosen))
        written.append(Path(a.out) / f"{env}-methods.yaml")
        if a.write_configs:
            path = env_config_path(env)
            kept = load_yaml(path).get(METHOD_SECTION) or {}
            tuning.write_section(path, {**kept, **chosen})
            written.append(path)
    print(tuning.tuning_markdown(result))
    print("wrote " + ", ".join(map(str, written)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

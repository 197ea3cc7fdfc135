"""Watch trained agents: one episode each, as the agent saw it, with g(o) against s.

    python -m psrl_jax.watch runs/make-train                      # agent 0 of the run
    python -m psrl_jax.watch runs/cartpole --agent 0 3 --seed 1 --out runs/cartpole/watch

RUN is a run's folder with checkpoints, finished or not; each agent asked for (indices into
RUN/run.json, as metrics.csv's `agent`) plays one episode of its evaluation policy, and OUT
(default RUN/watch) gets agent-NNN.gif, .png and .npz (episode.py says what each holds).
"""

from __future__ import annotations

import argparse
import math
import sys

from psrl_jax import cli
from psrl_jax.config import ConfigError
from psrl_jax.episode import record_episodes
from psrl_jax.run_folder import unfinished


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m psrl_jax.watch", description=__doc__.split("\n")[0])
    p.add_argument("run", help="a run's folder (train's or sweep's --out, a reproduce cell), finished or not")
    p.add_argument("--agent", type=int, nargs="+", default=[0], help="agents to watch (metrics.csv's agent)")
    p.add_argument("--seed", type=int, default=0, help="picks the episode")
    p.add_argument("--out", default=None, help="folder to write to (default: RUN/watch)")
    p.add_argument("--scale", type=int, default=4, help="pixel enlargement of the GIF")
    return p


def main(argv=None) -> int:
    return cli.run_command(build_parser(), argv, _watch)


def _watch(a) -> int:
    if a.scale < 1:
        raise ConfigError(f"--scale must be >= 1; got {a.scale}")
    rows = record_episodes(a.run, a.agent, a.seed, a.out, a.scale)
    for row in rows:
        mse = "" if math.isnan(row["state_mse"]) else f", MSE of g {row['state_mse']:.4g}"
        when = unfinished(row["evals_done"], row["num_evals"])
        when = f" ({when})" if when else ""
        print(f"agent {row['agent']}{when}: return {row['return']:g} in {row['steps']} steps{mse}; "
              f"wrote {', '.join(row['files'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

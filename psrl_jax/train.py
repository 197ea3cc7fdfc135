"""Train PSRL-K agents from pixels, all seeds (and all K, beta) in one jitted program.

    python -m psrl_jax.train --env pendulum --k 0 --seeds 8
    python -m psrl_jax.train --env cartpole --k 0,1,2,4 --beta 0,1 --seeds 4 --out runs/cartpole
    python -m psrl_jax.train --env acrobot --method true-state --set lr=1e-3 --set total_steps=200000

Writes to --out (run_folder.py): config.yaml (resolved), run.json, metrics.csv (every evaluation of
every agent; from the first checkpoint on, the evaluations so far), summary.json (final return and
state MSE per K and beta, mean +- std over seeds), curves.png, and checkpoint/ (orbax, the latest
TrainState of every agent).
"""

from __future__ import annotations

import sys

import yaml

from psrl_jax import cli, envs, memory
from psrl_jax.agents import agent_grid
from psrl_jax.config import ConfigError, load_yaml, non_default
from psrl_jax.loggers import check_loggers
from psrl_jax.outputs import format_summary, summarise
from psrl_jax.run_folder import RunFolder

COMMAND = "psrl_jax.train"


def build_parser():
    return cli.training_parser(f"python -m {COMMAND}", __doc__.split("\n")[0])


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    with cli.compile_cache(a) as cache:
        return _train(a, cache)


def _train(a, cache: str) -> int:
    try:
        check_loggers(a.log)
        if a.resume:
            folder, config, agents, chunk = cli.load_resumed(a.resume)
        else:
            if a.env is None and a.config:  # a config written by a run or a sweep names its env
                a.env = load_yaml(a.config).get("env")
            if a.env is None:
                raise ConfigError(f"--env is required; valid envs: {', '.join(envs.REGISTRY)}")
            config, grid = cli.config_from_args(a)
            agents = agent_grid(config, grid, a.seeds, a.seed)
            chunk = a.chunk
            if a.dry_run:
                print(memory.plan_text(config, agents, chunk))
                print(cache)
                source = a.config or f"the committed config of {config.env}"
                print(f"config from {source}, --set and the flags; the keys that differ from the defaults:\n"
                      + yaml.safe_dump(non_default(config), sort_keys=False, default_flow_style=None).rstrip())
                return 0
            folder = RunFolder(a.out or cli.default_out(f"{config.env}-{config.method}"))
            folder.refuse_existing(COMMAND)
            folder.write_spec(config, agents, chunk)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{'resuming' if a.resume else 'training'} {len(agents)} agent(s) on {config.env} with {config.method} "
          f"({config.algo}), {config.total_steps:,} env steps each; {cache}; compiling...", flush=True)
    result, code = cli.run_for_shell(config, agents, folder, not a.no_progress, chunk, COMMAND, log=a.log)
    if code is not None:
        return code
    print(format_summary(config, result, summarise(result)))
    print(f"wrote {folder.path}/: {folder.listing()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The agents of a run: one dict per agent, its seed and its traced hyperparameters.

    agents = agent_grid(config, {"k": [0, 1]}, seeds=2)
    # [{"seed": 0, "k": 0, "beta": 1.0}, {"seed": 1, "k": 0, "beta": 1.0}, {"seed": 0, "k": 1, ...}, ...]
"""

from __future__ import annotations

import itertools

import jax
import numpy as np

from psrl_jax.config import Config, HParams
from psrl_jax.methods import METHODS


def agent_grid(config: Config, grid: dict | None = None, seeds: int = 1, base_seed: int = 0) -> list[dict]:
    """Every point of `grid` for every seed -> one dict per agent, {"seed": int, "k": ..., "beta":
    ..., and every other key of `grid`}.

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


def point_label(point: dict) -> str:
    """{"k": 0, "beta": 1.0} -> "K=0, beta=1"."""
    return ", ".join(f"{'K' if n == 'k' else n}={v:g}" for n, v in point.items())


def agent_label(agent: dict) -> str:
    """{"seed": 3, "k": 0, "beta": 1.0} -> "seed 3, k=0, beta=1"."""
    return ", ".join([f"seed {agent['seed']}"] + [f"{n}={v:g}" for n, v in agent.items() if n != "seed"])


def agent_hparams(config: Config, agent: dict) -> HParams:
    """An agent's traced hyperparameters: the config's, with the agent's own values."""
    return HParams.from_config(config, **{n: v for n, v in agent.items() if n != "seed"})


def stacked_hparams(config: Config, agents: list[dict]) -> HParams:
    """The agents' hyperparameters as one HParams of host arrays with a leading [len(agents)] axis."""
    return jax.tree.map(lambda *xs: np.stack(xs), *[agent_hparams(config, a) for a in agents])

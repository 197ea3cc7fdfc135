"""The trainers by algorithm name: `make_trainer(config)` -> the config's `loop.Trainer`."""

from __future__ import annotations

from psrl_jax import ddqn, ppo
from psrl_jax.config import Config
from psrl_jax.loop import Trainer

TRAINERS = {"ddqn": ddqn.make_train, "ppo": ppo.make_train}


def make_trainer(config: Config, progress=None) -> Trainer:
    """The Trainer of `config.algo` for `config` (progress as in loop.make_loop)."""
    return TRAINERS[config.algo](config, progress)

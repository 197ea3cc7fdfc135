"""The state of one agent's training, shared by DDQN and PPO.

A pytree: `train` carries it through `lax.scan`, and `vmap` over agents stacks every leaf
on a leading axis, so one checkpoint holds a whole sweep.
"""

from __future__ import annotations

from typing import Any

import jax
from flax import struct


@struct.dataclass
class TrainState:
    params: Any  # network parameters
    target_params: Any  # DDQN's target network; None for PPO
    opt_state: Any  # optax state
    env_state: Any  # the agent's num_envs environments (leaves [E, ...])
    obs: jax.Array  # their current observations [E, ...]
    buffer: Any  # DDQN's replay buffer (replay.ReplayState); None for PPO, whose rollouts live in one update
    key: jax.Array  # PRNG key
    env_steps: jax.Array  # int32: environment steps taken
    updates: jax.Array  # int32: gradient updates made
    episode_return: jax.Array  # f32[E]: undiscounted return of each env's running episode
    explore: Any = None  # DDQN's random actions being held (exploration.Hold, leaves [E]); None for PPO
    eval_key: jax.Array | None = None  # PRNG key of the held-out evaluation episodes (set by the loop)

"""The state of one agent's training, shared by DDQN and PPO.

A pytree: `train` carries it through `lax.scan`, and `vmap` over agents stacks every leaf
on a leading axis, so one checkpoint holds a whole sweep.
"""

from __future__ import annotations

from typing import Any

import jax
import optax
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


def make_optimizer(max_grad_norm: float, total_steps: int, adam_eps: float = 1e-8):
    """-> optimizer(hp, env_steps): the gradient transformation of `TrainState.opt_state`,
    global-norm clipping then Adam at `hp.learning_rate(env_steps / total_steps)`. It is built
    per update because the step size is traced (it may differ per agent under vmap and decays
    with training); its state does not depend on the step size, so `init` at any step works."""

    def optimizer(hp, env_steps) -> optax.GradientTransformation:
        lr = hp.learning_rate(env_steps / total_steps)
        return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(lr, eps=adam_eps))

    return optimizer

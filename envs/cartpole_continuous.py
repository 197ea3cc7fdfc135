"""Continuous CartPole: CartPole-v1's dynamics with force = force_mag * u, u in [-1, 1].

There is no official version; this is the common `ContinuousCartPoleEnv` (reward +1 a step,
CartPole-v1's termination and 500-step limit) with force_mag = 10, the discrete env's.
"""

from __future__ import annotations

import jax.numpy as jnp
from gymnax.environments import spaces

from .cartpole import CartPole


class ContinuousCartPole(CartPole):
    name = "cartpole-continuous"

    def step_state(self, key, state, action, params):
        u = jnp.clip(jnp.reshape(jnp.asarray(action, jnp.float32), ()), -1.0, 1.0)
        # gymnax's CartPole applies force_mag * (2a - 1); a = (u + 1) / 2 makes it force_mag * u.
        return super().step_state(key, state, (u + 1.0) / 2.0, params)

    def action_space(self, params=None):
        return spaces.Box(-1.0, 1.0, (1,), jnp.float32)

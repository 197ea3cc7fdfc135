"""DDQN's exploration: epsilon-greedy whose random actions may be held for several steps.

Plain epsilon-greedy rarely drives a car up Mountain Car's hill: uniformly random actions
change direction every step and build no momentum. ez-greedy (Dabney, Ostrovski and Barreto,
"Temporally-extended epsilon-greedy exploration", ICLR 2021) holds each random action for a
duration n drawn from a zeta distribution, P(n) proportional to n^-mu, here cut to
1 <= n <= max_duration. With max_duration 1 it is plain epsilon-greedy, step for step.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp


class Hold(NamedTuple):
    """Per env: the random action being held (int32[E]; read only while left > 0) and the steps
    it is still held for (left, int32[E])."""

    action: jax.Array
    left: jax.Array

    @classmethod
    def none(cls, num_envs: int) -> "Hold":
        return cls(jnp.zeros(num_envs, jnp.int32), jnp.zeros(num_envs, jnp.int32))


def duration_probs(mu: float, max_duration: int) -> jnp.ndarray:
    """f32[max_duration]: P(n) for n = 1 .. max_duration, proportional to n^-mu."""
    p = jnp.arange(1, max_duration + 1, dtype=jnp.float32) ** -mu
    return p / jnp.sum(p)


def ez_greedy(k_start: jax.Array, k_action: jax.Array, q: jax.Array, eps, hold: Hold, mu: float, max_duration: int):
    """One step of (temporally-extended) epsilon-greedy actions for E envs.

    An env holding a random action takes it; any other starts, with probability eps, a new
    random action held for n ~ duration_probs(mu, max_duration) steps (this one included), and
    else acts greedily on q.
    k_start: draws which envs start a random action, and its duration; k_action: the random
    actions; q: f32[E, A]; eps: f32[]; hold: Hold -> (action int32[E], Hold after this step).
    Reset the hold of an env whose episode ends (`Hold.left` to 0).
    """
    chex.assert_rank(q, 2)
    E, A = q.shape
    holding = hold.left > 0
    start = ~holding & (jax.random.uniform(k_start, (E,)) < eps)
    random_action = jax.random.randint(k_action, (E,), 0, A)
    if max_duration == 1:  # every hold is this step alone: no draw on the hot path of plain epsilon-greedy
        n = 1
    else:  # a key of its own, so that the other draws are those of plain epsilon-greedy
        n = 1 + jax.random.categorical(jax.random.fold_in(k_start, 1), jnp.log(duration_probs(mu, max_duration)),
                                       shape=(E,))
    action = jnp.where(holding, hold.action, jnp.where(start, random_action, jnp.argmax(q, -1))).astype(jnp.int32)
    left = jnp.where(start, n - 1, jnp.maximum(hold.left - 1, 0)).astype(jnp.int32)
    return action, Hold(action, left)

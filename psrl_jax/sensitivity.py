"""Which inputs a policy reads: per input dimension i, the mean over visited inputs of
|d score / d x_i| times the spread (standard deviation) of x_i over them.

    sens = sensitivity(lambda x: decide(params, hparams, steps, x).score, x, mask)   # f32[m]

The score is what the decision turns on: the greedy action's margin over the next best (DDQN),
or the mean action (PPO; averaged over action dimensions). Multiplying by the spread puts every
dimension in the same terms, the change of the score over the range the states take; a
dimension the policy ignores, or one that never moves, scores 0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import chex
import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax.plots import plt, save


def weighted_spread(x: jax.Array, mask: jax.Array) -> jax.Array:
    """The standard deviation of each column of x f32[N, m] over the rows where mask f32[N] is 1 -> f32[m]."""
    w = mask / jnp.sum(mask)
    mean = jnp.sum(w[:, None] * x, 0)
    return jnp.sqrt(jnp.sum(w[:, None] * jnp.square(x - mean), 0))


def sensitivity(score: Callable, x: jax.Array, mask: jax.Array) -> dict[str, jax.Array]:
    """score(x f32[B, m]) -> f32[B] or f32[B, A], row by row; x f32[N, m] the visited inputs, mask
    f32[N] (1 for rows to count) -> {"sensitivity": f32[m], "slope": the mean |d score / d x_i|
    f32[m], "spread": f32[m]}."""
    chex.assert_rank(x, 2)
    chex.assert_shape(mask, (x.shape[0],))

    def one(xi):
        return jnp.atleast_1d(score(xi[None])[0])  # f32[A]

    slopes = jnp.abs(jax.vmap(jax.jacrev(one))(x)).mean(1)  # [N, A, m] -> [N, m]
    slope = jnp.sum(mask[:, None] * slopes, 0) / jnp.sum(mask)
    spread = weighted_spread(x, mask)
    return {"sensitivity": slope * spread, "slope": slope, "spread": spread}


def draw_sensitivity(values: np.ndarray, names: list[str], is_state: np.ndarray, path: str | Path,
                     title: str, score_name: str) -> Path:
    """A bar per input, most read on top: values f[m], names [m], is_state bool[m] (the state's
    dimensions, or g's, in one colour; latents and features in another)."""
    order = np.argsort(-np.asarray(values), kind="stable")
    fig, ax = plt.subplots(figsize=(6, 1.2 + 0.32 * len(order)))
    y = np.arange(len(order))
    colours = ["tab:blue" if is_state[i] else "tab:grey" for i in order]
    ax.barh(y, np.asarray(values)[order], color=colours)
    ax.set_yticks(y, [names[i] for i in order], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel(f"mean |d {score_name} / d input| x spread of the input")
    ax.grid(alpha=0.3, axis="x")
    ax.set_title(title, fontsize=9)
    return save(fig, path)

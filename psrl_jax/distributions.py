"""The two policy distributions PPO needs, as pure functions of the actor's outputs.

Categorical: `actor` is logits f32[..., A], actions int32[...].
Gaussian (diagonal): `actor` is the mean f32[..., A], `log_std` f32[A], actions f32[..., A].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def sample(key, actor, log_std, discrete: bool):
    if discrete:
        return jax.random.categorical(key, actor)
    return actor + jnp.exp(log_std) * jax.random.normal(key, actor.shape)


def mode(actor, discrete: bool):
    return jnp.argmax(actor, axis=-1) if discrete else actor


def log_prob(actor, log_std, action, discrete: bool):
    """-> f32[...] log density (Gaussian) or log probability (categorical) of `action`."""
    if discrete:
        logp = jax.nn.log_softmax(actor)
        return jnp.take_along_axis(logp, action[..., None].astype(jnp.int32), axis=-1)[..., 0]
    z = (action - actor) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * np.log(2 * np.pi), axis=-1)


def entropy(actor, log_std, discrete: bool):
    """-> f32[...]"""
    if discrete:
        logp = jax.nn.log_softmax(actor)
        return -jnp.sum(jnp.exp(logp) * logp, axis=-1)
    return jnp.broadcast_to(jnp.sum(log_std + 0.5 * np.log(2 * np.pi * np.e)), actor.shape[:-1])

"""The outer loop shared by the trainers: train a segment, evaluate, report, repeat."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp


def make_loop(init: Callable, update: Callable, updates_per_eval: int, evaluate: Callable, num_evals: int,
              progress: Callable | None = None):
    """-> train(key, hparams) -> (TrainState, metrics), one `lax.scan` over evaluations.

    init(key, hparams) -> TrainState; update(state, hparams) -> (state, metrics of f32[]), with
    "ret_sum" and "ended" (returns and count of the training episodes that ended);
    evaluate(params, hparams, key) -> metrics. Between evaluations `updates_per_eval` updates
    run in a `lax.scan`; their metrics are averaged and "train_return" is the mean return of
    the training episodes that ended (NaN if none). Every metric gains a leading [num_evals]
    axis. progress(i, metrics) is called on the host after evaluation i (once per agent under vmap).
    """

    def segment(state, hparams):
        state, m = jax.lax.scan(lambda s, _: update(s, hparams), state, None, updates_per_eval)
        ended = jnp.sum(m.pop("ended"))
        train_return = jnp.where(ended > 0, jnp.sum(m.pop("ret_sum")) / jnp.maximum(ended, 1), jnp.nan)
        return state, {**jax.tree.map(jnp.mean, m), "train_return": train_return}

    def train(key, hparams):
        k_init, k_eval = jax.random.split(key)
        state = init(k_init, hparams)

        def body(state, i):
            state, train_metrics = segment(state, hparams)
            metrics = {**evaluate(state.params, hparams, jax.random.fold_in(k_eval, i)),
                       **train_metrics, "env_steps": state.env_steps}
            if progress is not None:
                jax.debug.callback(progress, i, metrics)
            return state, metrics

        return jax.lax.scan(body, state, jnp.arange(num_evals))

    return train

"""The outer loop shared by the trainers: train a segment, evaluate, report, repeat."""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp


class Trainer(NamedTuple):
    """One agent's training as pure functions; `vmap` any of them over agents.

    fresh(key, hparams) -> TrainState before any env step; prefill(state, hparams) -> TrainState
        after the steps taken before learning starts (DDQN fills its replay buffer; PPO takes none).
    init(key, hparams) = prefill(fresh(key, hparams), hparams). The runner compiles the two
        separately: with the fresh buffer an argument, XLA keeps its layout, where one `init`
        program on the GPU chose an agent-minor buffer and a transposed copy of it (twice the memory).
    run(state, hparams, start, count) -> (state, metrics): evaluations start .. start + count - 1
        (`count` static, `start` may be traced), every metric with a leading [count] axis.
    policy(params, hparams, env_steps) -> act(obs [B, ...], s f32[B, n]) -> (env action [B, ...],
        g f32[B, n] in units of s / state_scale): the evaluation policy (greedy or mean action)
        after env_steps steps of training (the two-stage methods act differently per phase).
    trainer(key, hparams) = run(init(key, hparams), hparams, 0, num_evals): the whole training.
    Running the evaluations in several `run` calls gives the same result as one call, which is
    what checkpointing between calls relies on.
    """

    fresh: Callable
    prefill: Callable
    run: Callable
    num_evals: int
    updates_per_eval: int
    policy: Callable

    def init(self, key, hparams):
        return self.prefill(self.fresh(key, hparams), hparams)

    def __call__(self, key, hparams):
        return self.run(self.init(key, hparams), hparams, 0, self.num_evals)


def make_loop(init: Callable, update: Callable, updates_per_eval: int, policy: Callable, episodes: Callable,
              num_evals: int, progress: Callable | None = None, prefill: Callable | None = None,
              act_on: Callable | None = None) -> Trainer:
    """Build the Trainer from an algorithm's pieces.

    init(key, hparams) -> TrainState (Trainer.fresh); prefill as Trainer.prefill (default: none);
    update(state, hparams) -> (state, metrics of f32[]), with
    "ret_sum" and "ended" (returns and count of the training episodes that ended);
    policy as Trainer.policy; episodes(act, key) -> metrics (evaluate.make_evaluate). Between evaluations `updates_per_eval` updates
    run in a `lax.scan`; their metrics are averaged and "train_return" is the mean return of
    the training episodes that ended (NaN if none). progress(i, metrics) is called on the host
    after evaluation i (once per agent under vmap), through `jax.debug.callback`: for a whole
    training run as one program. The runner passes none and reports between its calls, since
    JAX's persistent cache keeps no program with a host callback.
    act_on(params, hparams, state_input) -> act, for policy-first (whose policy reads s while it
    pretrains): its evaluations score pi~ on g(o) throughout, and on s beside it ("return_on_s",
    the same episodes), so that its return is always that of acting from pixels.
    """

    def evaluate(params, hparams, env_steps, key):
        if act_on is None:
            return episodes(policy(params, hparams, env_steps), key)
        on_s = episodes(act_on(params, hparams, True), key)["return"]
        return {**episodes(act_on(params, hparams, False), key), "return_on_s": on_s}

    def init_state(key, hparams):
        k_init, k_eval = jax.random.split(key)
        return init(k_init, hparams).replace(eval_key=k_eval)

    def segment(state, hparams):
        state, m = jax.lax.scan(lambda s, _: update(s, hparams), state, None, updates_per_eval)
        ended = jnp.sum(m.pop("ended"))
        train_return = jnp.where(ended > 0, jnp.sum(m.pop("ret_sum")) / jnp.maximum(ended, 1), jnp.nan)
        return state, {**jax.tree.map(jnp.mean, m), "train_return": train_return}

    def run(state, hparams, start, count: int):
        def body(state, i):
            state, train_metrics = segment(state, hparams)
            metrics = {**evaluate(state.params, hparams, state.env_steps, jax.random.fold_in(state.eval_key, i)),
                       **train_metrics, "env_steps": state.env_steps}
            if progress is not None:
                jax.debug.callback(progress, i, metrics)
            return state, metrics

        return jax.lax.scan(body, state, start + jnp.arange(count))

    return Trainer(init_state, prefill or (lambda state, hparams: state), run, num_evals, updates_per_eval, policy)

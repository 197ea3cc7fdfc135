"""Evaluation on held-out episodes: mean return and the state predictor's test error."""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp


class Step(NamedTuple):
    """One step t of a rollout's B episodes, as `record` sees it: what the policy saw and did,
    and the reward the step gave. alive is 1 for the episodes still running at t (before the
    step ends any); the rest are running their next episode, which is not recorded."""

    alive: jax.Array  # f32[B]
    obs: jax.Array  # [B, ...], the observation before the step
    s: jax.Array  # f32[B, n], the true state before the step
    pred: jax.Array  # f32[B, n], the policy's state prediction, in units of s / state_scale
    action: jax.Array  # [B, ...], the env action taken
    reward: jax.Array  # f32[B]


def make_rollout(env, episodes: int):
    """Build rollout(policy, key, acc, record) -> acc: `episodes` fresh episodes, each run until
    it ends (at most the env's episode length); the loop stops when every episode has ended.

    policy(obs [B, ...], s f32[B, n]) -> (env action [B, ...], prediction f32[B, n]);
    record(acc, t, step: Step) -> acc is called at every step t.
    """
    max_steps = int(env.default_params.max_steps_in_episode)

    def rollout(policy: Callable, key, acc, record: Callable):
        key, k_reset = jax.random.split(key)
        obs, state = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))

        def step(carry):
            t, key, obs, state, alive, acc = carry
            key, k_env = jax.random.split(key)
            s = jax.vmap(env.true_state)(state)
            action, pred = policy(obs, s)
            next_obs, state, reward, terminated, truncated, _ = jax.vmap(env.step)(
                jax.random.split(k_env, episodes), state, action)
            acc = record(acc, t, Step(alive, obs, s, pred, action, reward))
            alive = alive * (1.0 - jnp.logical_or(terminated, truncated))
            return t + 1, key, next_obs, state, alive, acc

        def running(carry):  # stop once every episode has ended
            return jnp.logical_and(carry[0] < max_steps, jnp.any(carry[4] > 0))

        return jax.lax.while_loop(running, step, (0, key, obs, state, jnp.ones(episodes), acc))[-1]

    return rollout


def make_trace(env, episodes: int, read: Callable):
    """Build trace(policy, key) -> read(step) at every step t of `episodes` fresh episodes,
    stacked on a leading [T] axis (T the env's episode length), the episodes stepped as
    make_rollout steps them. read(step: Step) -> a pytree of arrays picks what to keep; rows
    after the last episode has ended hold zeros, and Step.alive tells the rest apart.
    """
    max_steps = int(env.default_params.max_steps_in_episode)
    rollout = make_rollout(env, episodes)

    def record(acc, t, step: Step):
        return jax.tree.map(lambda a, x: a.at[t].set(x), acc, read(step))

    def trace(policy: Callable, key):
        def first_step():  # only its shapes are used: they size the trace
            obs, state = jax.vmap(env.reset)(jax.random.split(key, episodes))
            s = jax.vmap(env.true_state)(state)
            action, pred = policy(obs, s)
            return read(Step(jnp.ones(episodes), obs, s, pred, action, jnp.zeros(episodes)))

        acc = jax.tree.map(lambda x: jnp.zeros((max_steps, *x.shape), x.dtype), jax.eval_shape(first_step))
        return rollout(policy, key, acc, record)

    return trace


def make_evaluate(env, episodes: int, state_scale, has_state_head: bool):
    """Build evaluate(policy, key) -> metrics for `episodes` fresh episodes.

    policy(obs[B, ...], s f32[B, n]) -> (env action [B, ...], state prediction f32[B, n] in
    units of s / state_scale); it may read s only where the method acts on the true state
    (true-state, policy-first while it pretrains). The episodes run as make_rollout runs
    them; steps after an episode's end are masked out.
    Metrics: "return" f32[] (mean over episodes), and, for methods with a state head,
    "state_mse" f32[] and "state_mse_dims" f32[n], the mean squared error of g(o) against s
    in raw units over every step of the episodes (NaN for methods without g).
    """
    scale = jnp.asarray(state_scale, jnp.float32)
    rollout = make_rollout(env, episodes)

    def record(acc, t, step: Step):
        ret, sq_err, steps = acc
        alive = step.alive
        return (ret + alive * step.reward, sq_err + alive[:, None] * jnp.square(step.pred * scale - step.s),
                steps + alive)

    def evaluate(policy: Callable, key):
        zeros = jnp.zeros(episodes)
        ret, sq_err, steps = rollout(policy, key, (zeros, jnp.zeros((episodes, env.state_size)), zeros), record)
        dims = jnp.sum(sq_err, axis=0) / jnp.sum(steps)
        if not has_state_head:
            dims = jnp.full_like(dims, jnp.nan)
        return {"return": jnp.mean(ret), "state_mse": jnp.mean(dims), "state_mse_dims": dims}

    return evaluate

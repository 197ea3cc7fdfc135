"""PPO with PSRL-K, from pixels: one jitted `lax.scan`, vmappable over agents.

make_train(config)(key, hparams) -> (TrainState, metrics). Each update collects a rollout
of `rollout_len` steps from `num_envs` envs, computes GAE, and takes `epochs` passes of
`minibatches` minibatches over it, minimising
    ppo_loss + beta * supervised_loss(g(o), s / state_scale)
with actor and critic on one torso. Continuous actions are a diagonal Gaussian in [-1, 1]
units, clipped and scaled to the env's bounds; discrete ones a categorical.
At a time-limit truncation the next frames belong to the next episode, so the last
observation's own value stands in for the missing next value (no extra render).
For appo the critic reads the true state too, V(o, s); the two-stage methods weight and
freeze parts as `methods.phase` says.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from psrl_jax import distributions, losses, methods
from psrl_jax.config import Config
from psrl_jax.evaluate import make_evaluate
from psrl_jax.loop import make_loop
from psrl_jax.methods import METHODS
from psrl_jax.networks import ActorCritic, Torso, keep_frozen
from psrl_jax.train_state import TrainState, make_optimizer


def budget(config: Config) -> dict:
    """Static loop sizes derived from the config (env steps per agent)."""
    per_update = config.num_envs * config.rollout_len
    return {"updates_per_eval": max(config.total_steps // (per_update * config.num_evals), 1)}


def make_train(config: Config, progress=None):
    method = METHODS[config.method]
    env = config.make_env(method.pixels)
    space = env.action_space()
    discrete = hasattr(space, "n")
    action_dim = space.n if discrete else space.shape[0]
    torso = Torso.from_config(config, method, env.state_size)
    scale = jnp.asarray(torso.state_scale, jnp.float32)
    net = ActorCritic(torso, action_dim)
    E, T = config.num_envs, config.rollout_len
    batch_size = E * T
    mb_size = batch_size // config.minibatches
    sizes = budget(config)

    def to_env(action):
        return action if discrete else jnp.clip(action, -1.0, 1.0) * space.high

    optimizer = make_optimizer(config.max_grad_norm, config.total_steps, adam_eps=1e-5)

    def phase(hp, env_steps) -> methods.Phase:
        return methods.phase(method, hp.pretrain_frac, env_steps / config.total_steps)

    def rollout_step(ts: TrainState, hp, ph):
        key, k_act, k_env = jax.random.split(ts.key, 3)
        s = jax.vmap(env.true_state)(ts.env_state)  # the state behind the current frames
        out = net.apply(ts.params, ts.obs, hp.k, s, ph.state_input)
        action = distributions.sample(k_act, out["actor"], out["log_std"], discrete)
        logp = distributions.log_prob(out["actor"], out["log_std"], action, discrete)
        obs, env_state, reward, terminated, truncated, _ = jax.vmap(env.step)(
            jax.random.split(k_env, E), ts.env_state, to_env(action))
        ret = ts.episode_return + reward
        done = jnp.logical_or(terminated, truncated)
        step = {"obs": ts.obs, "action": action, "logp": logp, "value": out["value"], "state": s,
                "reward": reward * config.reward_scale, "terminated": terminated, "done": done,
                "ret_sum": jnp.sum(jnp.where(done, ret, 0.0)), "ended": jnp.sum(done)}
        ts = ts.replace(obs=obs, env_state=env_state, key=key, env_steps=ts.env_steps + E,
                        episode_return=jnp.where(done, 0.0, ret))
        return ts, step

    def loss_fn(params, mb, hp, ph):
        out = net.apply(params, mb["obs"], hp.k, mb["state"], ph.state_input)
        logp = distributions.log_prob(out["actor"], out["log_std"], mb["action"], discrete)
        entropy = distributions.entropy(out["actor"], out["log_std"], discrete)
        rl = losses.ppo_loss(logp, mb["logp"], entropy, out["value"], mb["value"], mb["advantage"],
                             mb["return"], hp.clip, config.vf_coef, hp.ent_coef)
        sup = losses.supervised_loss(out["state"], mb["state"] / scale)
        return losses.psrl_loss(rl, sup, hp.beta * ph.supervised, ph.rl)

    def update(ts: TrainState, hp):
        ph = phase(hp, ts.env_steps)
        ts, traj = jax.lax.scan(lambda t, _: rollout_step(t, hp, ph), ts, None, T)  # leaves [T, E, ...]
        last_value = net.apply(ts.params, ts.obs, hp.k, jax.vmap(env.true_state)(ts.env_state), ph.state_input)["value"]
        next_value = jnp.concatenate([traj["value"][1:], last_value[None]])
        truncated = jnp.logical_and(traj["done"], ~traj["terminated"])
        next_value = jnp.where(truncated, traj["value"], next_value)
        adv, ret = losses.gae(traj["reward"], traj["value"], next_value, traj["terminated"], traj["done"],
                              hp.gamma, config.gae_lambda)
        data = {k: traj[k].reshape(batch_size, *traj[k].shape[2:]) for k in ("obs", "action", "logp", "value", "state")}
        data.update(advantage=adv.reshape(-1), **{"return": ret.reshape(-1)})
        tx = optimizer(hp, ts.env_steps)

        def minibatch(carry, mb):
            params, opt_state = carry
            grads, aux = jax.grad(loss_fn, has_aux=True)(params, mb, hp, ph)
            updates, opt_state = tx.update(grads, opt_state, params)
            new = keep_frozen(optax.apply_updates(params, updates), params, ph.freeze_torso, ph.freeze_heads)
            return (new, opt_state), aux

        def epoch(carry, key):
            perm = jax.random.permutation(key, batch_size)
            mbs = jax.tree.map(lambda x: x[perm].reshape(config.minibatches, mb_size, *x.shape[1:]), data)
            return jax.lax.scan(minibatch, carry, mbs)

        key, k_perm = jax.random.split(ts.key)
        (params, opt_state), aux = jax.lax.scan(epoch, (ts.params, ts.opt_state),
                                                jax.random.split(k_perm, config.epochs))
        ts = ts.replace(params=params, opt_state=opt_state, key=key,
                        updates=ts.updates + config.epochs * config.minibatches)
        aux = {f"train_{k}": jnp.mean(v) for k, v in aux.items() if k != "state_mse_dims"}
        return ts, {**aux, "ret_sum": jnp.sum(traj["ret_sum"]), "ended": jnp.sum(traj["ended"])}

    def init(key, hp):
        k_env, k_net, key = jax.random.split(key, 3)
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_env, E))
        params = net.init(k_net, obs[:1], hp.k, jax.vmap(env.true_state)(env_state)[:1])
        return TrainState(params=params, target_params=None, opt_state=optimizer(hp, 0).init(params),
                          env_state=env_state, obs=obs, buffer=None, key=key, env_steps=jnp.int32(0),
                          updates=jnp.int32(0), episode_return=jnp.zeros(E))

    def act_on(params, hp, state_input):
        def mode(obs, s):
            out = net.apply(params, obs, hp.k, s, state_input)
            return to_env(distributions.mode(out["actor"], discrete)), out["state"]

        return mode

    def policy(params, hp, env_steps):
        return act_on(params, hp, phase(hp, env_steps).state_input)

    episodes = make_evaluate(env, config.eval_envs, scale, method.bottleneck)
    return make_loop(init, update, sizes["updates_per_eval"], policy, episodes, config.num_evals, progress,
                     act_on=act_on if method.pretrain == "policy" else None)

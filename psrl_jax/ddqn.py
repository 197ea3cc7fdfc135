"""Double DQN with PSRL-K, from pixels: one jitted `lax.scan`, vmappable over agents.

make_train(config)(key, hparams) -> (TrainState, metrics). Each agent steps `num_envs`
envs with epsilon-greedy actions (each random action held for a random number of steps
if `eps_duration_max` > 1: `psrl_jax.exploration`), keeps a replay buffer of frames and
true states on the device (`psrl_jax.replay`, which rebuilds frame stacks as it samples), and after
`train_every` vector steps takes one gradient step on
    ddqn_loss (adqn_loss for adqn) + beta * supervised_loss(g(o), s / state_scale),
copying the online network to the target every `target_every` env steps. The buffer is
first filled with `learning_starts` steps of random actions (epsilon 1). The two-stage
methods weight and freeze parts as `methods.phase` says; for repr-first the epsilon schedule
starts when RL does, so its pretraining data come from random actions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from psrl_jax import exploration, losses, methods
from psrl_jax.config import Config
from psrl_jax.evaluate import make_evaluate
from psrl_jax.loop import make_loop
from psrl_jax.methods import METHODS
from psrl_jax.networks import QNetwork, Torso, keep_frozen
from psrl_jax.replay import make_replay
from psrl_jax.train_state import TrainState, make_optimizer


def budget(config: Config) -> dict:
    """Static loop sizes derived from the config (env steps per agent)."""
    prefill = -(-config.learning_starts // config.num_envs)
    per_update = config.num_envs * config.train_every
    updates_per_eval = (config.total_steps - prefill * config.num_envs) // (per_update * config.num_evals)
    return {"prefill_iters": prefill, "updates_per_eval": max(updates_per_eval, 1),
            "target_period": max(1, config.target_every // per_update)}


def make_train(config: Config, progress=None):
    method = METHODS[config.method]
    env = config.make_env(method.pixels)
    num_actions = env.action_space().n
    torso = Torso.from_config(config, method, env.state_size)
    scale = jnp.asarray(torso.state_scale, jnp.float32)
    net = QNetwork(torso, num_actions)
    E = config.num_envs
    sizes = budget(config)
    buffer = make_replay(config.buffer_size, E, config.batch_size, config.frame_stack if method.pixels else None,
                         config.keep_terminal)

    optimizer = make_optimizer(config.max_grad_norm, config.total_steps)

    def phase(hp, env_steps) -> methods.Phase:
        return methods.phase(method, hp.pretrain_frac, env_steps / config.total_steps)

    def epsilon(hp, env_steps, ph):
        frac = jnp.clip((env_steps - ph.rl_start * config.total_steps) / hp.eps_decay_steps, 0.0, 1.0)
        return config.eps_start + frac * (hp.eps_end - config.eps_start)

    def env_step(ts: TrainState, hp, eps, ph):
        """One step of the E envs with (ez-)epsilon-greedy actions; the transition goes to the buffer."""
        key, k_explore, k_random, k_env = jax.random.split(ts.key, 4)
        s = jax.vmap(env.true_state)(ts.env_state)  # the state behind the current frames
        q = net.apply(ts.params, ts.obs, hp.k, s, ph.state_input)["q"]
        action, hold = exploration.ez_greedy(k_explore, k_random, q, eps, ts.explore, config.eps_duration_mu,
                                             config.eps_duration_max)
        obs, env_state, reward, terminated, truncated, _ = jax.vmap(env.step)(
            jax.random.split(k_env, E), ts.env_state, action)
        transition = {"obs": ts.obs, "action": action, "reward": reward * config.reward_scale,
                      "terminated": terminated, "truncated": truncated, "state": s}
        ret = ts.episode_return + reward
        done = jnp.logical_or(terminated, truncated)
        ts = ts.replace(obs=obs, env_state=env_state, buffer=buffer.add(ts.buffer, transition), key=key,
                        env_steps=ts.env_steps + E, episode_return=jnp.where(done, 0.0, ret),
                        explore=hold._replace(left=jnp.where(done, 0, hold.left)))
        return ts, (jnp.sum(jnp.where(done, ret, 0.0)), jnp.sum(done))

    def apply(params, x, hp, ph):
        return net.apply(params, x["obs"], hp.k, x["state"], ph.state_input)

    def targets(ts: TrainState, first, second, hp, ph):
        """The values the loss regresses onto; they need no gradient. Their two forward passes
        run as one, with a leading axis of 2 (fewer, larger kernels): ddqn's online and target
        networks on o', stacked; adqn's target network on o and o', side by side in the batch."""
        if method.asymmetric:
            both = {k: jnp.concatenate([first[k], second[k]]) for k in ("obs", "state")}  # what `apply` reads
            out = apply(ts.target_params, both, hp, ph)
            q, critic = (out[k].reshape(2, -1, *out[k].shape[1:]) for k in ("q", "critic_q"))
            return {"q_next": q[1], "critic_next": critic[1], "critic": critic[0]}
        stacked = jax.tree.map(lambda a, b: jnp.stack([a, b]), ts.params, ts.target_params)
        q = jax.vmap(lambda p: apply(p, second, hp, ph)["q"])(stacked)
        return {"q_next": q[1], "q_next_online": q[0]}

    def loss_fn(params, first, y, hp, ph):
        out = apply(params, first, hp, ph)
        # A truncated step's next frames belong to the next episode: leave it out.
        mask = 1.0 - jnp.logical_and(first["truncated"], ~first["terminated"])
        common = (first["action"], first["reward"], first["terminated"], hp.gamma, mask)
        if method.asymmetric:
            rl = losses.adqn_loss(out["q"], out["critic_q"], y["critic"], y["q_next"], y["critic_next"], *common,
                                  hp.huber_delta)
        else:
            rl = losses.ddqn_loss(out["q"], y["q_next_online"], y["q_next"], *common, hp.huber_delta)
        sup = losses.supervised_loss(out["state"], first["state"] / scale)
        return losses.psrl_loss(rl, sup, hp.beta * ph.supervised, ph.rl)

    def update(ts: TrainState, hp):
        ph = phase(hp, ts.env_steps)
        eps = epsilon(hp, ts.env_steps, ph)
        ts, (ret_sum, ended) = jax.lax.scan(lambda t, _: env_step(t, hp, eps, ph), ts, None, config.train_every)
        key, k_sample = jax.random.split(ts.key)
        batch = buffer.sample(ts.buffer, k_sample)
        y = targets(ts, batch.first, batch.second, hp, ph)
        grads, aux = jax.grad(loss_fn, has_aux=True)(ts.params, batch.first, y, hp, ph)
        updates, opt_state = optimizer(hp, ts.env_steps).update(grads, ts.opt_state, ts.params)
        params = keep_frozen(optax.apply_updates(ts.params, updates), ts.params, ph.freeze_torso, ph.freeze_heads)
        copy = (ts.updates + 1) % sizes["target_period"] == 0
        target = jax.tree.map(lambda p, t: jnp.where(copy, p, t), params, ts.target_params)
        ts = ts.replace(params=params, target_params=target, opt_state=opt_state, key=key, updates=ts.updates + 1)
        aux = {f"train_{k}": v for k, v in aux.items() if k != "state_mse_dims"}
        return ts, {**aux, "epsilon": eps, "ret_sum": jnp.sum(ret_sum), "ended": jnp.sum(ended)}

    def init(key, hp):
        k_env, k_net, key = jax.random.split(key, 3)
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_env, E))
        params = net.init(k_net, obs[:1], hp.k, jax.vmap(env.true_state)(env_state)[:1])
        example = {"obs": obs[0], "action": jnp.int32(0), "reward": jnp.float32(0), "terminated": jnp.bool_(False),
                   "truncated": jnp.bool_(False), "state": jnp.zeros(env.state_size, jnp.float32)}
        ts = TrainState(params=params, target_params=params, opt_state=optimizer(hp, 0).init(params),
                        env_state=env_state, obs=obs, buffer=buffer.init(example), key=key,
                        env_steps=jnp.int32(0), updates=jnp.int32(0), episode_return=jnp.zeros(E),
                        explore=exploration.Hold.none(E))
        return ts

    def prefill(ts: TrainState, hp):
        """Fill the buffer with random actions (epsilon = 1) before learning starts."""
        return jax.lax.scan(lambda t, _: env_step(t, hp, 1.0, phase(hp, t.env_steps)), ts, None, sizes["prefill_iters"])[0]

    def act_on(params, hp, state_input):
        def greedy(obs, s):
            out = net.apply(params, obs, hp.k, s, state_input)
            return jnp.argmax(out["q"], -1), out["state"]

        return greedy

    def policy(params, hp, env_steps):
        return act_on(params, hp, phase(hp, env_steps).state_input)

    episodes = make_evaluate(env, config.eval_envs, scale, method.bottleneck)
    return make_loop(init, update, sizes["updates_per_eval"], policy, episodes, config.num_evals, progress, prefill,
                     act_on=act_on if method.pretrain == "policy" else None)

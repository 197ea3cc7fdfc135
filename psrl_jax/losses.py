"""Pure losses over arrays, importable on their own (no networks, no envs).

Each returns (loss f32[], aux dict of f32[] diagnostics). Shapes: B is a batch axis (any
leading axes broadcast the same way), A the number of actions, n the state size, T time.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax


def _masked_mean(x, mask):
    if mask is None:
        return jnp.mean(x)
    return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def supervised_loss(pred, target):
    """Mean squared error of a state prediction: pred, target f32[B, n] -> (loss, aux).

    aux["state_mse"] is the loss; aux["state_mse_dims"] f32[n] is the error per dimension.
    """
    err = jnp.square(pred - target)
    return jnp.mean(err), {"state_mse": jnp.mean(err), "state_mse_dims": jnp.mean(err.reshape(-1, err.shape[-1]), 0)}


def td_penalty(td, huber_delta=0.0):
    """td^2, or where huber_delta (f32[], may be traced) > 0 the Huber penalty scaled to match it
    near zero: td^2 for |td| <= delta, 2 delta |td| - delta^2 beyond (gradients bounded by 2 delta)."""
    return jnp.where(huber_delta > 0, 2.0 * optax.huber_loss(td, delta=huber_delta), jnp.square(td))


def ddqn_loss(q, q_next_online, q_next_target, action, reward, terminated, gamma, mask=None, huber_delta=0.0):
    """Double DQN: the online net picks a' = argmax Q(o', .), the target net values it.

    q, q_next_online, q_next_target: f32[B, A]; action int32[B]; reward f32[B];
    terminated bool[B] (no bootstrap; truncation is not termination); gamma f32[];
    mask f32[B] or None (weights of the transitions, e.g. 0 for truncated ones).
    y = r + gamma * (1 - terminated) * Q_target(o', argmax_a Q_online(o', a));
    loss = mean td_penalty(Q(o, a) - y, huber_delta) (the squared error by default).
    """
    best = jnp.argmax(q_next_online, axis=-1)
    next_value = jnp.take_along_axis(q_next_target, best[..., None], axis=-1)[..., 0]
    target = jax.lax.stop_gradient(reward + gamma * (1.0 - terminated) * next_value)
    q_taken = jnp.take_along_axis(q, action[..., None].astype(jnp.int32), axis=-1)[..., 0]
    loss = _masked_mean(td_penalty(q_taken - target, huber_delta), mask)
    return loss, {"td_loss": loss, "q_mean": _masked_mean(q_taken, mask)}


def adqn_loss(q, critic_q, critic_target, q_next_target, critic_next_target, action, reward, terminated,
              gamma, mask=None, huber_delta=0.0):
    """Asymmetric DQN (Baisero, Daley & Amato 2022): a critic Qbar(o, s, a) that sees the true
    state, and the acting Q(o, a) regressed onto it.

    q, critic_q: f32[B, A], online Q(o, .) and Qbar(o, s, .); critic_target f32[B, A], the
    target network's Qbar(o, s, .); q_next_target, critic_next_target f32[B, A], the target
    network's Q(o', .) and Qbar(o', s', .); action int32[B]; reward f32[B]; terminated bool[B];
    gamma f32[]; mask f32[B] or None (weights of the critic's transitions, e.g. 0 where truncated).
    critic: y = r + gamma * (1 - terminated) * Qbar_target(o', s', argmax_a Q_target(o', a)),
            loss td_penalty(Qbar(o, s, a) - y, huber_delta);
    actor:  (Q(o, .) - Qbar_target(o, s, .))^2 over every action (needs no o', so no mask);
    loss = mean of the two.
    """
    critic, critic_aux = ddqn_loss(critic_q, q_next_target, critic_next_target, action, reward, terminated,
                                   gamma, mask, huber_delta)
    actor = jnp.mean(jnp.square(q - jax.lax.stop_gradient(critic_target)))
    return 0.5 * (critic + actor), {"td_loss": critic, "actor_loss": actor, "q_mean": critic_aux["q_mean"]}


def gae(reward, value, next_value, terminated, done, gamma, lam):
    """Generalised advantage estimation, time-major: all inputs f32/bool[T, ...].

    next_value[t] is the value of what follows step t (the next observation, or a stand-in
    at a truncation); terminated[t] stops bootstrapping; done[t] (terminated or truncated)
    stops the advantage from flowing back across the episode boundary.
    -> (advantages f32[T, ...], returns = advantages + value).
    """
    delta = reward + gamma * (1.0 - terminated) * next_value - value

    def back(carry, x):
        d, end = x
        carry = d + gamma * lam * (1.0 - end) * carry
        return carry, carry

    _, adv = jax.lax.scan(back, jnp.zeros_like(delta[0]), (delta, done.astype(delta.dtype)), reverse=True)
    return adv, adv + value


def ppo_loss(logp, logp_old, entropy, value, value_old, advantages, returns, clip, vf_coef, ent_coef):
    """Clipped PPO (CleanRL / PureJaxRL): all inputs f32[B] except the scalar coefficients.

    Advantages are normalised over the batch; the value loss is clipped around value_old.
    loss = -min(r A, clip(r, 1 +- clip) A) + vf_coef * value_loss - ent_coef * entropy.
    """
    adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    ratio = jnp.exp(logp - logp_old)
    policy = -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip, 1.0 + clip) * adv))
    v_clipped = value_old + jnp.clip(value - value_old, -clip, clip)
    value_loss = 0.5 * jnp.mean(jnp.maximum(jnp.square(value - returns), jnp.square(v_clipped - returns)))
    ent = jnp.mean(entropy)
    loss = policy + vf_coef * value_loss - ent_coef * ent
    aux = {"policy_loss": policy, "value_loss": value_loss, "entropy": ent,
           "clip_frac": jnp.mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32))}
    return loss, aux


def psrl_loss(rl, supervised, beta, rl_weight=1.0):
    """PSRL: an RL loss plus beta times the supervised loss on g; each a (loss, aux) pair.

    The RL loss's gradient reaches g as well (the paper trains g and pi jointly); beta = 0
    leaves the same architecture trained by RL alone (E2E-(K+n)). rl_weight (f32[], 1 for
    PSRL) lets the two-stage ablations switch the RL loss off while they pretrain.
    """
    (rl_value, rl_aux), (sup_value, sup_aux) = rl, supervised
    return rl_weight * rl_value + beta * sup_value, {**rl_aux, **sup_aux, "rl_loss": rl_value}

"""The pure losses against hand computations and direct loops."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from psrl_jax import distributions, losses


def test_supervised_loss_is_the_mean_squared_error():
    pred = jnp.array([[1.0, 2.0], [0.0, -1.0]])
    target = jnp.array([[0.0, 2.0], [2.0, 1.0]])
    loss, aux = losses.supervised_loss(pred, target)
    assert float(loss) == pytest.approx((1 + 0 + 4 + 4) / 4)
    np.testing.assert_allclose(aux["state_mse_dims"], [(1 + 4) / 2, (0 + 4) / 2])


def test_ddqn_loss_by_hand():
    q = jnp.array([[1.0, 2.0], [0.5, -1.0], [3.0, 0.0]])
    q_next_online = jnp.array([[0.0, 1.0], [2.0, 1.0], [5.0, 4.0]])  # argmax: 1, 0, 0
    q_next_target = jnp.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]])
    action = jnp.array([1, 0, 1])
    reward = jnp.array([1.0, -1.0, 0.5])
    terminated = jnp.array([False, False, True])
    gamma = 0.9
    # Targets: 1 + 0.9 * 20, -1 + 0.9 * 30, 0.5 (terminated: no bootstrap).
    targets = np.array([19.0, 26.0, 0.5])
    taken = np.array([2.0, 0.5, 0.0])
    loss, aux = losses.ddqn_loss(q, q_next_online, q_next_target, action, reward, terminated, gamma)
    assert float(loss) == pytest.approx(np.mean((taken - targets) ** 2))
    mask = jnp.array([1.0, 0.0, 1.0])
    masked, _ = losses.ddqn_loss(q, q_next_online, q_next_target, action, reward, terminated, gamma, mask)
    assert float(masked) == pytest.approx(((2 - 19) ** 2 + (0 - 0.5) ** 2) / 2)
    # The target is a constant: the gradient is 2 (Q - y) / B on the taken actions only.
    grad = jax.grad(lambda q: losses.ddqn_loss(q, q_next_online, q_next_target, action, reward,
                                               terminated, gamma)[0])(q)
    expected = np.zeros((3, 2))
    expected[[0, 1, 2], [1, 0, 1]] = 2 * (taken - targets) / 3
    np.testing.assert_allclose(grad, expected, rtol=1e-6)


def test_adqn_loss_by_hand():
    q = jnp.array([[1.0, 2.0], [0.0, -1.0]])  # acting Q(o, .)
    critic_q = jnp.array([[3.0, 1.0], [2.0, 0.0]])  # Qbar(o, s, .)
    critic_target = jnp.array([[2.0, 2.0], [1.0, -3.0]])  # target Qbar(o, s, .)
    q_next_target = jnp.array([[0.0, 5.0], [7.0, 1.0]])  # target Q(o', .): argmax 1, 0
    critic_next_target = jnp.array([[10.0, 20.0], [30.0, 40.0]])  # target Qbar(o', s', .)
    action, reward, terminated = jnp.array([0, 1]), jnp.array([1.0, 2.0]), jnp.array([False, True])
    # Critic targets: 1 + 0.5 * 20 = 11; 2 (terminated). Taken critic values: 3, 0.
    critic = ((3 - 11) ** 2 + (0 - 2) ** 2) / 2
    # Actor: every action of Q(o, .) against the target critic.
    actor = ((1 - 2) ** 2 + (2 - 2) ** 2 + (0 - 1) ** 2 + (-1 + 3) ** 2) / 4
    loss, aux = losses.adqn_loss(q, critic_q, critic_target, q_next_target, critic_next_target, action, reward,
                                 terminated, 0.5)
    assert float(loss) == pytest.approx((critic + actor) / 2)
    assert float(aux["td_loss"]) == pytest.approx(critic) and float(aux["actor_loss"]) == pytest.approx(actor)
    # The mask drops a transition from the critic's term only (the actor's needs no o').
    masked, aux = losses.adqn_loss(q, critic_q, critic_target, q_next_target, critic_next_target, action, reward,
                                   terminated, 0.5, jnp.array([0.0, 1.0]))
    assert float(masked) == pytest.approx((4 + actor) / 2)
    # Targets are constants: the actor's gradient is (Q - Qbar_target) / (B A), the critic's
    # (Qbar - y) / B on the taken actions, each halved by the mean of the two terms.
    gq, gc = jax.grad(lambda q, c: losses.adqn_loss(q, c, critic_target, q_next_target, critic_next_target, action,
                                                    reward, terminated, 0.5)[0], argnums=(0, 1))(q, critic_q)
    np.testing.assert_allclose(gq, 0.5 * 2 * (q - critic_target) / 4, rtol=1e-6)
    np.testing.assert_allclose(gc, [[0.5 * 2 * (3 - 11) / 2, 0.0], [0.0, 0.5 * 2 * (0 - 2) / 2]], rtol=1e-6)


def test_gae_matches_a_direct_loop():
    rng = np.random.default_rng(0)
    T, E = 13, 3
    reward = rng.normal(size=(T, E)).astype(np.float32)
    value = rng.normal(size=(T, E)).astype(np.float32)
    next_value = rng.normal(size=(T, E)).astype(np.float32)
    terminated = rng.random((T, E)) < 0.15
    done = terminated | (rng.random((T, E)) < 0.15)
    gamma, lam = 0.97, 0.9
    adv, ret = losses.gae(jnp.asarray(reward), jnp.asarray(value), jnp.asarray(next_value),
                          jnp.asarray(terminated), jnp.asarray(done), gamma, lam)
    expected = np.zeros((T, E))
    for e in range(E):
        running = 0.0
        for t in reversed(range(T)):
            delta = reward[t, e] + gamma * (not terminated[t, e]) * next_value[t, e] - value[t, e]
            running = delta + gamma * lam * (not done[t, e]) * running
            expected[t, e] = running
    np.testing.assert_allclose(adv, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, expected + value, rtol=1e-5, atol=1e-5)


def test_ppo_loss_by_hand():
    logp_old = np.log(np.array([0.5, 0.2, 0.4, 0.1]))
    logp = np.log(np.array([0.55, 0.1, 0.4, 0.3]))  # ratios 1.1, 0.5, 1, 3
    advantages = np.array([1.0, -2.0, 0.5, 3.0])
    value_old = np.array([0.0, 1.0, 2.0, 3.0])
    value = np.array([0.5, 0.9, 2.5, 2.0])
    returns = np.array([1.0, 1.0, 1.0, 1.0])
    entropy = np.array([1.0, 2.0, 3.0, 4.0])
    clip, vf, ent = 0.2, 0.5, 0.01
    loss, aux = losses.ppo_loss(*map(jnp.asarray, (logp, logp_old, entropy, value, value_old, advantages, returns)),
                                clip, vf, ent)
    adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    ratio = np.exp(logp - logp_old)
    policy = -np.mean(np.minimum(ratio * adv, np.clip(ratio, 0.8, 1.2) * adv))
    v_clip = value_old + np.clip(value - value_old, -clip, clip)  # 0.2, 0.9, 2.2, 2.8
    value_loss = 0.5 * np.mean(np.maximum((value - returns) ** 2, (v_clip - returns) ** 2))
    assert float(aux["policy_loss"]) == pytest.approx(policy, rel=1e-5)
    assert float(aux["value_loss"]) == pytest.approx(value_loss, rel=1e-5)
    assert float(aux["clip_frac"]) == pytest.approx(0.5)  # 0.5 and 3 are outside [0.8, 1.2]
    assert float(loss) == pytest.approx(policy + vf * value_loss - ent * 2.5, rel=1e-5)


def test_psrl_loss_adds_beta_times_the_supervised_loss():
    rl = (jnp.float32(2.0), {"td_loss": jnp.float32(2.0)})
    sup = (jnp.float32(0.5), {"state_mse": jnp.float32(0.5)})
    total, aux = losses.psrl_loss(rl, sup, 3.0)
    assert float(total) == 3.5 and float(aux["rl_loss"]) == 2.0 and float(aux["state_mse"]) == 0.5


def test_psrl_loss_rl_weight_switches_the_rl_loss_off():
    loss, aux = losses.psrl_loss((jnp.float32(3.0), {}), (jnp.float32(2.0), {}), 0.5, rl_weight=0.0)
    assert float(loss) == pytest.approx(1.0) and float(aux["rl_loss"]) == pytest.approx(3.0)


def test_gaussian_log_prob_and_entropy():
    mean, log_std = jnp.array([[0.5, -1.0]]), jnp.array([0.1, -0.3])
    action = jnp.array([[1.0, 0.0]])
    std = np.exp(np.asarray(log_std))
    expected = np.sum(-0.5 * ((np.asarray(action) - np.asarray(mean)) / std) ** 2 - np.log(std * np.sqrt(2 * np.pi)))
    assert float(distributions.log_prob(mean, log_std, action, False)[0]) == pytest.approx(expected, rel=1e-6)
    assert float(distributions.entropy(mean, log_std, False)[0]) == pytest.approx(
        np.sum(0.5 * np.log(2 * np.pi * np.e * std ** 2)), rel=1e-6)


def test_categorical_log_prob_and_entropy():
    logits = jnp.array([[0.0, np.log(3.0)]])  # probabilities 1/4, 3/4
    assert float(distributions.log_prob(logits, None, jnp.array([1]), True)[0]) == pytest.approx(np.log(0.75))
    h = -(0.25 * np.log(0.25) + 0.75 * np.log(0.75))
    assert float(distributions.entropy(logits, None, True)[0]) == pytest.approx(h, rel=1e-6)


def test_huber_td_penalty_by_hand():
    """Squared within delta, then linear with the same value and slope at |td| = delta."""
    td = jnp.array([0.5, -2.0, 3.0])
    np.testing.assert_allclose(losses.td_penalty(td, 1.0), [0.25, 2 * 2 - 1, 2 * 3 - 1], rtol=1e-6)
    np.testing.assert_allclose(losses.td_penalty(td, 0.0), [0.25, 4.0, 9.0], rtol=1e-6)  # 0: squared
    np.testing.assert_allclose(jax.grad(lambda x: losses.td_penalty(x, 1.0).sum())(td), [1.0, -2.0, 2.0], rtol=1e-6)
    q, q_next = jnp.array([[0.0, 0.0]]), jnp.array([[0.0, 10.0]])
    loss, _ = losses.ddqn_loss(q, q_next, q_next, jnp.array([0]), jnp.array([1.0]), jnp.array([False]), 0.5,
                               huber_delta=2.0)
    assert float(loss) == pytest.approx(2 * 2 * 6 - 4)  # td = 0 - (1 + 0.5 * 10) = -6

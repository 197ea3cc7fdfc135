"""ez-greedy exploration: its durations against the zeta law computed by hand, holding, and
DDQN's random actions held in the replay buffer."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax import ddqn
from psrl_jax.config import HParams, make_config
from psrl_jax.exploration import Hold, ez_greedy

E, A = 100_000, 3


def _q(key):
    return jax.random.normal(key, (E, A))


def test_durations_follow_the_cut_zeta_law():
    mu, cap = 2.0, 6
    _, hold = ez_greedy(jax.random.key(0), jax.random.key(1), _q(jax.random.key(2)), 1.0, Hold.none(E), mu, cap)
    n = np.asarray(hold.left) + 1  # every env started: the hold counts this step
    expected = np.array([1, 1 / 4, 1 / 9, 1 / 16, 1 / 25, 1 / 36])
    expected /= expected.sum()  # 1 / 1.4914
    observed = np.bincount(n, minlength=cap + 1)[1:] / E
    np.testing.assert_allclose(observed, expected, atol=0.005)


def test_a_held_action_is_taken_until_its_hold_ends_whatever_q_and_eps():
    q = _q(jax.random.key(3))
    held = (jnp.argmax(q, -1) + 1) % A  # never the greedy action
    hold = Hold(held.astype(jnp.int32), jnp.full(E, 2, jnp.int32))
    for left, eps in ((1, 0.0), (0, 1.0)):
        action, hold = ez_greedy(jax.random.key(4), jax.random.key(5), q, eps, hold, 2.0, 10)
        np.testing.assert_array_equal(action, held)
        np.testing.assert_array_equal(hold.left, left)
    # The hold over: eps 0 acts greedily.
    action, hold = ez_greedy(jax.random.key(6), jax.random.key(7), q, 0.0, hold, 2.0, 10)
    np.testing.assert_array_equal(action, jnp.argmax(q, -1))
    np.testing.assert_array_equal(hold.left, 0)


def test_max_duration_1_is_plain_epsilon_greedy():
    q = _q(jax.random.key(8))
    action, hold = ez_greedy(jax.random.key(9), jax.random.key(10), q, 0.3, Hold.none(E), 2.0, 1)
    np.testing.assert_array_equal(hold.left, 0)
    # A random action is the greedy one 1 time in 3: 0.3 * 2 / 3 of actions are not greedy.
    assert abs(np.mean(np.asarray(action) != np.asarray(jnp.argmax(q, -1))) - 0.2) < 0.005


def test_ddqn_prefill_holds_random_actions():
    """With mu 0 the durations are uniform on 1..8 (mean 4.5), so a random action repeats the one
    before far more often than the 1 in 3 of actions drawn afresh each step."""
    base = {"method": "true-state", "num_envs": 4, "learning_starts": 400, "buffer_size": 400, "batch_size": 8,
            "total_steps": 800, "num_evals": 1, "eval_envs": 1}
    repeats = {}
    for cap in (1, 8):
        config = make_config("mountaincar", overrides={**base, "eps_duration_max": cap, "eps_duration_mu": 0.0})
        trainer = ddqn.make_train(config)
        hp = HParams.from_config(config)
        state = jax.jit(trainer.init)(jax.random.key(0), hp)
        actions = np.asarray(state.buffer.data["action"])  # [C = 100, E]
        repeats[cap] = np.mean(actions[1:] == actions[:-1])
    # Drawn afresh: 1/3. Held (ignoring episode ends, none in 100 steps of Mountain Car's 200):
    # a step starts a new hold with probability 1 / 4.5, and then repeats with 1/3.
    assert abs(repeats[1] - 1 / 3) < 0.06
    assert abs(repeats[8] - (1 - (1 / 4.5) * (2 / 3))) < 0.06

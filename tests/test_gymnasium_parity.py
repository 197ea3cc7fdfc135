"""Dynamics against Gymnasium, step by step from identical states and actions.

At every step Gymnasium's env is put in our current state (and its TimeLimit at our step
count), both envs take the same action, and the true state reached, the reward, and the
terminated / truncated flags must agree. Gymnasium's observation of these envs is exactly
our true-state definition, so it checks `true_state` too. Episodes are steered so that
terminations and time-limit truncations both occur (asserted), and our auto-reset carries
on into the next episode.
"""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from psrl_jax import envs

STEPS = 1500


def _cartpole_state(s):
    return np.array([s.x, s.x_dot, s.theta, s.theta_dot], np.float64)


def _balance(s, rng):  # a PD controller on even steps, random actions on odd ones
    if int(s.time) % 2 == 1 or rng.random() < 0.1:
        return int(rng.integers(2))
    return int(s.theta + 0.5 * s.theta_dot + 0.02 * s.x + 0.1 * s.x_dot > 0)


def _acrobot_action(s, rng):  # pump energy: torque with the second joint's velocity
    if rng.random() < 0.2:
        return int(rng.integers(3))
    return 2 if s.velocity_2 > 0 else 0


def _mountaincar_action(s, rng):  # push with the velocity
    if rng.random() < 0.2:
        return int(rng.integers(3))
    return 2 if s.velocity >= 0 else 0


CASES = {
    # env: (gymnasium id, our state -> gymnasium's internal state, policy)
    "cartpole": ("CartPole-v1", _cartpole_state, _balance),
    "acrobot": (
        "Acrobot-v1",
        lambda s: np.array([s.joint_angle1, s.joint_angle2, s.velocity_1, s.velocity_2], np.float64),
        _acrobot_action,
    ),
    "mountaincar": ("MountainCar-v0", lambda s: np.array([s.position, s.velocity], np.float64), _mountaincar_action),
    "pendulum": (
        "Pendulum-v1",
        lambda s: np.array([s.theta, s.theta_dot], np.float64),
        lambda s, rng: rng.uniform(-2.5, 2.5, size=(1,)).astype(np.float32),  # beyond the bounds: clipped
    ),
}


def _time_limit(env):
    while not isinstance(env, gymnasium.wrappers.TimeLimit):
        env = env.env
    return env


def run_parity(name, gym_env, to_gym, set_force, policy, seed=0):
    """Step our env and Gymnasium's side by side; return counts of (terminations, truncations)."""
    ours = envs.make(name, pixels=False)
    params = ours.default_params
    limit = params.max_steps_in_episode
    assert gymnasium.spec(gym_env.spec.id).max_episode_steps == limit
    reset, step = jax.jit(ours.reset), jax.jit(ours.step)
    rng = np.random.default_rng(seed)
    gym_env.reset(seed=seed)
    time_limit = _time_limit(gym_env)
    key = jax.random.key(seed)
    _, state = reset(key)
    counts = np.zeros(2, int)
    for t in range(STEPS):
        if int(state.time) == 0 and rng.random() < 0.5:
            # Jump near the time limit now and then, so that truncation is exercised often.
            state = state.replace(time=jnp.int32(limit - rng.integers(1, 20)))
        gym_env.unwrapped.state = to_gym(jax.device_get(state))
        if hasattr(gym_env.unwrapped, "steps_beyond_terminated"):  # CartPole's "already terminated" mark
            gym_env.unwrapped.steps_beyond_terminated = None
        time_limit._elapsed_steps = int(state.time)
        action = policy(jax.device_get(state), rng)
        gym_action = set_force(gym_env, action) if set_force else action
        g_obs, g_rew, g_term, g_trunc, _ = gym_env.step(gym_action)
        key, k = jax.random.split(key)
        _, state, rew, term, trunc, info = step(k, state, action)
        where = f"{name} step {t}"
        np.testing.assert_allclose(np.asarray(info["state"]), g_obs, rtol=2e-5, atol=2e-5, err_msg=where)
        np.testing.assert_allclose(float(rew), g_rew, rtol=2e-5, atol=2e-5, err_msg=where)
        assert bool(term) == g_term, where
        assert bool(trunc) == g_trunc, where
        counts += [g_term, g_trunc]
    return counts


@pytest.mark.parametrize("name", list(CASES))
def test_matches_gymnasium(name):
    gym_id, to_gym, policy = CASES[name]
    terminations, truncations = run_parity(name, gymnasium.make(gym_id), to_gym, None, policy)
    assert truncations >= 3, "too few truncations to test the time limit"
    if name != "pendulum":  # Pendulum never terminates
        assert terminations >= 3, "too few terminations to test termination"


def test_continuous_cartpole_matches_gymnasium_with_scaled_force():
    """Reference: Gymnasium's CartPole with force_mag set to 10 |u| and the push direction of u."""

    def set_force(gym_env, u):
        u = float(np.clip(u[0], -1.0, 1.0))
        gym_env.unwrapped.force_mag = 10.0 * abs(u)
        return int(u > 0)

    def policy(s, rng):
        if int(s.time) % 2 == 1 or rng.random() < 0.1:  # beyond [-1, 1] sometimes: clipped
            return rng.uniform(-1.2, 1.2, size=(1,)).astype(np.float32)
        return np.array([np.tanh(3 * (s.theta + 0.5 * s.theta_dot + 0.02 * s.x + 0.1 * s.x_dot))], np.float32)

    terminations, truncations = run_parity(
        "cartpole-continuous", gymnasium.make("CartPole-v1"), _cartpole_state, set_force, policy
    )
    assert terminations >= 3 and truncations >= 3


@pytest.mark.parametrize("name,gym_id", [("cartpole", "CartPole-v1"), ("acrobot", "Acrobot-v1"),
                                         ("mountaincar", "MountainCar-v0"), ("pendulum", "Pendulum-v1")])
def test_reset_distribution_matches_gymnasium(name, gym_id):
    """Per-dimension range and mean of 2000 reset true states, ours against Gymnasium's."""
    ours = envs.make(name, pixels=False)
    obs, _ = jax.vmap(ours.reset)(jax.random.split(jax.random.key(1), 2000))
    gym_env = gymnasium.make(gym_id)
    theirs = np.stack([gym_env.reset(seed=i)[0] for i in range(2000)])
    obs = np.asarray(obs)
    spread = theirs.max(0) - theirs.min(0) + 1e-6
    np.testing.assert_allclose(obs.min(0), theirs.min(0), atol=0.02 * spread.max())
    np.testing.assert_allclose(obs.max(0), theirs.max(0), atol=0.02 * spread.max())
    np.testing.assert_allclose(obs.mean(0), theirs.mean(0), atol=0.05 * spread.max())

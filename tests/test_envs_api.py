"""The env API: registry errors, spaces, episode lengths, auto-reset, jit and vmap."""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from psrl_jax import envs

GYM_IDS = {"cartpole": "CartPole-v1", "cartpole-continuous": "CartPole-v1", "acrobot": "Acrobot-v1",
           "mountaincar": "MountainCar-v0", "pendulum": "Pendulum-v1"}
STATE_SIZES = {"cartpole": 4, "cartpole-continuous": 4, "acrobot": 6, "mountaincar": 2, "pendulum": 3}


def test_registry_names_every_classic_env():
    assert set(GYM_IDS) <= set(envs.names())


def test_unknown_env_names_the_valid_choices():
    with pytest.raises(ValueError, match="unknown env 'cartpol'.*cartpole, cartpole-continuous, acrobot"):
        envs.make("cartpol")


def test_unknown_option_names_the_valid_options():
    with pytest.raises(ValueError, match="'imagesize'.*image_size.*frame_stack.*pixels.*last_action"):
        envs.make("cartpole", imagesize=32)


@pytest.mark.parametrize("options", [{"image_size": 4}, {"image_size": 32.0}, {"frame_stack": 0},
                                     {"frame_stack": True}, {"pixels": "yes"}, {"last_action": 1}])
def test_bad_option_values_are_rejected(options):
    (key,) = options
    with pytest.raises(ValueError, match=key):
        envs.make("pendulum", **options)


@pytest.mark.parametrize("name", list(GYM_IDS))
def test_spaces_match_gymnasium(name):
    gym_env = gymnasium.make(GYM_IDS[name])
    env = envs.make(name, image_size=32, frame_stack=3)
    assert env.state_size == STATE_SIZES[name] == gym_env.observation_space.shape[0]
    assert env.observation_space().shape == (3, 32, 32) and env.observation_space().dtype == jnp.uint8
    state_space = envs.make(name, pixels=False).observation_space()
    np.testing.assert_allclose(state_space.low, gym_env.observation_space.low, rtol=1e-6)
    np.testing.assert_allclose(state_space.high, gym_env.observation_space.high, rtol=1e-6)
    space = env.action_space()
    if name == "cartpole-continuous":
        assert space.shape == (1,) and float(space.low) == -1.0 and float(space.high) == 1.0
    elif isinstance(gym_env.action_space, gymnasium.spaces.Discrete):
        assert space.n == gym_env.action_space.n
    else:
        assert space.shape == gym_env.action_space.shape
        np.testing.assert_allclose(space.high, gym_env.action_space.high)


@pytest.mark.parametrize("name", list(GYM_IDS))
def test_truncation_at_gymnasium_episode_length(name):
    env = envs.make(name, pixels=False)
    limit = gymnasium.spec(GYM_IDS[name]).max_episode_steps
    assert env.default_params.max_steps_in_episode == limit
    _, state = env.reset(jax.random.key(0))
    action = env.action_space().sample(jax.random.key(1))
    for t, expected in [(limit - 2, False), (limit - 1, True)]:
        _, after, _, _, truncated, _ = env.step(jax.random.key(2), state.replace(time=jnp.int32(t)), action)
        assert bool(truncated) == expected
    assert int(after.time) == 0  # auto-reset


def test_auto_reset_reports_the_state_before_the_reset():
    env = envs.make("cartpole", pixels=False)
    _, state = env.reset(jax.random.key(0))
    falling = state.replace(theta=jnp.float32(0.2094), theta_dot=jnp.float32(2.0))
    obs, new, reward, terminated, truncated, info = env.step(jax.random.key(1), falling, 1)
    assert bool(terminated) and not bool(truncated) and float(reward) == 1.0
    assert float(info["state"][2]) > 0.2094  # the pole angle past the threshold
    assert int(new.time) == 0 and np.all(np.abs(np.asarray(obs)) <= 0.05)  # a fresh episode
    np.testing.assert_array_equal(obs, env.true_state(new))


def test_vmap_and_jit_give_independent_envs():
    env = envs.make("acrobot", image_size=16)
    keys = jax.random.split(jax.random.key(0), 8)
    obs, state = jax.jit(jax.vmap(env.reset))(keys)
    assert obs.shape == (8, 4, 16, 16) and obs.dtype == jnp.uint8
    s = jax.vmap(env.true_state)(state)
    assert s.shape == (8, 6) and s.dtype == jnp.float32
    assert len(np.unique(np.asarray(s[:, 4]))) == 8  # different random starts
    actions = jnp.arange(8) % 3
    obs, state, reward, terminated, truncated, info = jax.jit(jax.vmap(env.step))(keys, state, actions)
    assert reward.shape == terminated.shape == truncated.shape == (8,) and info["state"].shape == (8, 6)
    # One state and key, three torques: three different second-joint velocities.
    same = jax.tree.map(lambda x: jnp.broadcast_to(x[0], (3, *x.shape[1:])), state)
    _, _, _, _, _, info = jax.vmap(env.step)(keys[:3], same, jnp.arange(3))
    assert len(np.unique(np.asarray(info["state"][:, 5]))) == 3

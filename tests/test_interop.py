"""gymnax and Gymnasium interop: step's info keys, render, channels_last, and every env through
gymnax's purerl wrappers, gymnax.make and Gymnasium's make / make_vec (`envs.register`).

Each check compares with an independent path: returns summed by hand, a stack built from the
previous observation and a frame drawn from the physics, gymnax's own step, a transpose."""

from __future__ import annotations

import warnings

import gymnasium
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper

from psrl_jax import envs
from psrl_jax.envs import base

SMALL = {"image_size": 16, "frame_stack": 2}
EPISODE = 3  # a time limit short enough that every env ends episodes in a few steps
# the wrappers are the same for every env; the Reacher (an MJX compile of tens of seconds on a CPU) goes
# through one of them, test_gymnasium_make_reset_step_render
CLASSIC = [name for name in envs.names() if name != "reacher"]


def short(env):
    return env.default_params.replace(max_steps_in_episode=EPISODE)


def committed(tree):
    """A reset's outputs committed to the device, as a step's are: else jit compiles each step
    twice, once for the reset state and once for the next (the Reacher's costs seconds)."""
    return jax.device_put(tree, jax.devices()[0])


@pytest.fixture(scope="module")
def registered():
    return envs.register()


# ---- step's info ---------------------------------------------------------------------------



def _same_frames(a, b):
    """Frames drawn by two differently compiled programs: equal but for a grey level at a few pixels,
    where a coverage rounds to .5 (XLA may fuse the float arithmetic otherwise)."""
    a, b = np.asarray(a, np.int32), np.asarray(b, np.int32)
    assert a.shape == b.shape and np.abs(a - b).max() <= 1 and np.mean(a != b) <= 0.01, np.abs(a - b).max()

def test_info_keys_match_gymnax_own_step_on_an_episode_that_ends():
    # State observations: our CartPole against gymnax's CartPole-v1 itself, step by step, with
    # a constant push until the pole falls. gymnax's info["final_observation"] is the
    # observation before its auto-reset.
    ours, theirs = envs.make("cartpole", pixels=False), gymnax.make("CartPole-v1")[0]
    params = theirs.default_params
    _, state = ours.reset(jax.random.key(0))
    ended = False
    for t in range(100):
        key = jax.random.key(t + 1)
        obs, new, _, terminated, truncated, info = jax.jit(ours.step)(key, state, 1)
        g = theirs.step(key, state, 1, params)
        assert {"terminated", "truncated", "final_observation"} <= set(g[5]) and "state" in info
        np.testing.assert_allclose(info["final_observation"], g[5]["final_observation"], rtol=1e-6, atol=1e-6)
        assert bool(info["terminated"]) == bool(g[5]["terminated"]) == bool(terminated)
        assert bool(info["truncated"]) == bool(g[5]["truncated"]) == bool(truncated)
        np.testing.assert_array_equal(info["final_observation"], info["state"])
        state = new
        if terminated:
            ended = True
            assert not np.allclose(info["final_observation"], obs)  # obs is the reset one
            break
        np.testing.assert_array_equal(info["final_observation"], obs)
    assert ended and t > 3


@pytest.mark.parametrize("ring", [False, True], ids=["shift", "ring"])
def test_pixel_final_observation_is_the_stack_before_the_reset(ring, monkeypatch):
    monkeypatch.setattr(base, "shifts_stack", lambda: not ring)
    env = envs.make("cartpole", image_size=16, frame_stack=3)
    step = jax.jit(env.step)
    obs, state = env.reset(jax.random.key(0))
    for t in range(100):
        # The state a step without reset reaches: CartPole's physics ignores the key.
        reached = env.env.dynamics.step_env(jax.random.key(0), state.env_state, 1, env.default_params)[1]
        expected = np.concatenate([obs[1:], env.render_env_state(reached)[None]])
        new_obs, state, _, terminated, truncated, info = step(jax.random.key(t + 1), state, 1)
        np.testing.assert_array_equal(info["final_observation"], expected, err_msg=f"step {t}")
        assert bool(info["terminated"]) == bool(terminated) and bool(info["truncated"]) == bool(truncated)
        if terminated:
            assert not np.array_equal(new_obs, expected)  # the new episode's first frames
            assert all(np.array_equal(new_obs[i], new_obs[0]) for i in range(3))
            break
        np.testing.assert_array_equal(info["final_observation"], new_obs)
        obs = new_obs
    assert terminated and t > 3


# ---- render ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", envs.names())
def test_render_takes_the_envs_own_state(name):
    pixel, plain = envs.make(name, **SMALL), envs.make(name, pixels=False, image_size=16)
    obs, state = jax.jit(jax.vmap(pixel.reset))(jax.random.split(jax.random.key(0), 3))
    _, plain_state = jax.jit(jax.vmap(plain.reset))(jax.random.split(jax.random.key(0), 3))
    frames = jax.jit(jax.vmap(pixel.render))(state)
    assert frames.shape == (3, 16, 16) and frames.dtype == jnp.uint8
    np.testing.assert_array_equal(frames, obs[:, -1])
    _same_frames(jax.jit(jax.vmap(plain.render))(plain_state), obs[:, -1])  # from the physics
    assert len({np.asarray(f).tobytes() for f in frames}) == 3  # three different states drawn


def test_render_reads_the_newest_slot_of_the_ring(monkeypatch):
    monkeypatch.setattr(base, "shifts_stack", lambda: False)  # the ring: its newest slot moves
    pixel, plain = envs.make("cartpole", **SMALL), envs.make("cartpole", pixels=False, image_size=16)
    obs, state = committed(jax.jit(pixel.reset)(jax.random.key(0)))
    step, render = jax.jit(pixel.step), jax.jit(pixel.render)
    for t in range(3):
        obs, state, *_ = step(jax.random.key(t + 1), state, t % 2)
        np.testing.assert_array_equal(render(state), obs[-1])
        _same_frames(plain.render(state.env_state), obs[-1])
        _same_frames(pixel.render_env_state(state.env_state), obs[-1])
        assert not np.array_equal(render(state), obs[0])
    assert int(state.head) != 1  # the ring wrapped: render read the newest slot, not the last


# ---- channels_last ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["cartpole", "pendulum"])
def test_channels_last_is_the_default_transposed(name):
    first, last = envs.make(name, **SMALL), envs.make(name, channels_last=True, **SMALL)
    assert last.observation_space().shape == (16, 16, 2) and first.observation_space().shape == (2, 16, 16)
    params = short(first)
    obs_f, s_f = committed(first.reset(jax.random.key(0), params))
    obs_l, s_l = committed(last.reset(jax.random.key(0), params))
    np.testing.assert_array_equal(obs_l, np.transpose(obs_f, (1, 2, 0)))
    space, step_f, step_l, ended = first.action_space(), jax.jit(first.step), jax.jit(last.step), False
    for t in range(EPISODE + 2):
        key, action = jax.random.key(t + 1), space.sample(jax.random.key(50 + t))
        obs_f, s_f, r_f, _, trunc, info_f = step_f(key, s_f, action, params)
        obs_l, s_l, r_l, _, _, info_l = step_l(key, s_l, action, params)
        assert obs_l.shape == (16, 16, 2) and bool(last.observation_space().contains(obs_l))
        np.testing.assert_array_equal(obs_l, np.transpose(obs_f, (1, 2, 0)))
        np.testing.assert_array_equal(info_l["final_observation"], np.transpose(info_f["final_observation"], (1, 2, 0)))
        assert r_l == r_f
        ended |= bool(trunc)
    assert ended  # an episode ended on the way, and the next one began


def test_channels_last_is_validated():
    with pytest.raises(ValueError, match="channels_last"):
        envs.make("cartpole", channels_last=1)
    with pytest.raises(ValueError, match="'channel_last'.*channels_last"):
        envs.make("cartpole", channel_last=True)


# ---- gymnax ----------------------------------------------------------------------------------


def test_register_is_explicit_and_harmless_twice(registered):
    assert registered == [f"psrl/{n}" for n in envs.names()]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # Gymnasium warns when it overrides an id
        assert envs.register() == registered
    assert set(registered) <= set(gymnax.registered_envs) and set(registered) <= set(gymnasium.registry)
    env, params = gymnax.make("psrl/cartpole", image_size=16)
    assert isinstance(env, envs.PixelEnv) and env.observation_space(params).shape == (4, 16, 16)
    assert params == env.default_params and env.num_actions == 2
    obs, state = env.reset(jax.random.key(0), params)
    assert obs.shape == (4, 16, 16) and env.step(jax.random.key(1), state, 0, params)[0].shape == (4, 16, 16)


@pytest.mark.parametrize("name", CLASSIC)
def test_gymnax_log_and_flatten_wrappers(name):
    env = envs.make(name, **SMALL)
    params, space, B, T = short(env), env.action_space(), 2, 2 * EPISODE + 1
    logged = LogWrapper(FlattenObservationWrapper(env))
    assert logged.observation_space(params).shape == (2 * 16 * 16,)

    @jax.jit
    def step(key, state):
        k_act, k_step = jax.random.split(key)
        actions = jax.vmap(space.sample)(jax.random.split(k_act, B))
        return jax.vmap(logged.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, B), state, actions, params)

    def stack(state):  # the unflattened observation: the frames the PixelState holds, oldest first
        return np.asarray(jax.vmap(base.ordered_stack)(state.env_state))

    obs, state = committed(jax.vmap(logged.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), B), params))
    np.testing.assert_array_equal(obs, stack(state).reshape(B, -1))
    returns, lengths, ends = np.zeros(B), np.zeros(B, int), 0
    for t in range(T):
        prev = stack(state)
        obs, state, reward, terminated, truncated, info = step(jax.random.key(t + 1), state)
        np.testing.assert_array_equal(obs, stack(state).reshape(B, -1), err_msg=f"{name} step {t}")
        final = np.asarray(info["final_observation"]).reshape(prev.shape)
        np.testing.assert_array_equal(final[:, :-1], prev[:, 1:])  # the stack the step reached
        returns, lengths = returns + np.asarray(reward, np.float64), lengths + 1
        done = np.asarray(terminated | truncated)
        np.testing.assert_array_equal(info["returned_episode"], done)
        for i in range(B):
            if done[i]:  # an episode's return and length, by hand
                np.testing.assert_allclose(info["returned_episode_returns"][i], returns[i], rtol=1e-5, atol=1e-5)
                assert info["returned_episode_lengths"][i] == lengths[i]
                assert not np.array_equal(final[i], stack(state)[i])  # obs is the new episode's
                returns[i], lengths[i], ends = 0.0, 0, ends + 1
            else:
                np.testing.assert_array_equal(final[i].reshape(-1), obs[i])
    assert ends >= B  # every env ended an episode


# ---- Gymnasium -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", envs.names())
def test_gymnasium_make_reset_step_render(name, registered):
    before = dict(gymnasium.Env.metadata)
    pixel = envs.make(name, **SMALL)  # an independent env to draw the same states
    draw = jax.jit(pixel.render_env_state)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g = gymnasium.make(f"psrl/{name}", render_mode="rgb_array", params=short(pixel), **SMALL)
        obs, info = g.reset(seed=1)
        assert isinstance(obs, np.ndarray) and obs.shape == (2, 16, 16) and obs in g.observation_space
        ended = 0
        for t in range(EPISODE + 1):
            obs, reward, terminated, truncated, info = g.step(g.action_space.sample())
            assert isinstance(obs, np.ndarray) and obs in g.observation_space
            assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
            frame = g.render()
            assert frame.shape == (16, 16, 3) and frame.dtype == np.uint8
            assert np.array_equal(frame[..., 0], frame[..., 1]) and np.array_equal(frame[..., 0], frame[..., 2])
            state = g.unwrapped.env_state.env_state
            if terminated or truncated:  # Gymnasium's last observation; the env has reset itself
                ended += 1
                np.testing.assert_array_equal(obs, info["final_observation"])
                np.testing.assert_array_equal(frame[..., 0], obs[-1])
                assert not np.array_equal(obs, np.asarray(g.unwrapped.env_state.ring))
                obs, _ = g.reset()
            else:
                _same_frames(frame[..., 0], draw(state))
                np.testing.assert_array_equal(frame[..., 0], obs[-1])
    assert ended == 1
    # gymnax's wrapper writes its metadata into the class's dict (gymnasium.Env's for its own class)
    assert gymnasium.Env.metadata == before and type(g.unwrapped).metadata["name"] == "psrl"
    assert g.unwrapped.metadata["name"] == name and g.unwrapped.metadata["render_modes"] == ["rgb_array"]
    assert not [str(w.message) for w in caught if "WARN:" in str(w.message)]  # Gymnasium's checker


@pytest.mark.parametrize("name", CLASSIC)
def test_gymnasium_make_vec(name, registered):
    n, pixel = 3, envs.make(name, **SMALL)
    draw = jax.jit(pixel.render_env_state)
    v = gymnasium.make_vec(f"psrl/{name}", num_envs=n, render_mode="rgb_array", params=short(pixel), **SMALL)
    assert v.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    assert v.single_observation_space.shape == (2, 16, 16) and v.observation_space.shape == (n, 2, 16, 16)
    obs, _ = v.reset(seed=[4, 4, 5])
    assert obs.shape == (n, 2, 16, 16) and obs.dtype == np.uint8
    np.testing.assert_array_equal(obs[0], obs[1])  # one seed per env
    assert not np.array_equal(obs[0], obs[2])
    for t in range(EPISODE):
        prev = obs
        obs, reward, terminated, truncated, info = v.step(v.action_space.sample())
        assert obs.shape == (n, 2, 16, 16) and reward.shape == terminated.shape == (n,)
        frames = v.render()
        assert len(frames) == n and all(f.shape == (16, 16, 3) and f.dtype == np.uint8 for f in frames)
        for i in range(n):
            s = jax.tree.map(lambda x: x[i], v.unwrapped.env_state.env_state)
            _same_frames(frames[i][..., 2], draw(s))
            np.testing.assert_array_equal(frames[i][..., 0], obs[i, -1])
    # Same-step autoreset: the last step of the episode hands back the new episode's first stack,
    # and the one it ended in Gymnasium's final_obs.
    assert truncated.all() and info["_final_obs"].all()
    np.testing.assert_array_equal(info["final_obs"][:, 0], prev[:, 1])
    assert all(np.array_equal(obs[i, 0], obs[i, 1]) for i in range(n))
    assert not np.array_equal(info["final_obs"], obs)
    v.close()

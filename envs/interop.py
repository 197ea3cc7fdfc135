"""psrl-jax envs in gymnax's and Gymnasium's registries, as "psrl/<name>".

    from psrl_jax import envs
    envs.register()                                   # explicit: importing registers nothing
    env, params = gymnax.make("psrl/pendulum", image_size=32)
    env = gymnasium.make("psrl/pendulum", render_mode="rgb_array")
    vec = gymnasium.make_vec("psrl/pendulum", num_envs=8)

gymnax gets the env itself (`envs.make(name, **options)`), so gymnax's wrappers (LogWrapper,
FlattenObservationWrapper, ...) apply to it. Gymnasium gets gymnax's own wrappers,
`GymnaxToGymWrapper` and `GymnaxToVectorGymWrapper`, adapted to Gymnasium 1.x:

- they return NumPy arrays, Python floats and bools, and jit the env's functions;
- `render()` gives RGB frames, uint8[H, W, 3] (the grey frame in each channel): the only
  render mode is "rgb_array";
- gymnax's wrapper writes its metadata into `self.metadata`, which without an instance copy
  is `gymnasium.Env.metadata`, shared by every Gymnasium env: each env here has its own;
- the single env keeps Gymnasium's meaning of a step that ends an episode: it returns the
  episode's last observation (`info["final_observation"]`), and `render()` shows that last
  state, where gymnax's wrapper returns the next episode's first one. The env has already
  reset itself: call `reset()` as Gymnasium asks;
- the vector env auto-resets in the same step (`metadata["autoreset_mode"]` is
  `AutoresetMode.SAME_STEP`): the last observations are in `info["final_obs"]`, where
  `info["_final_obs"]` marks the envs whose episode ended, as Gymnasium's vector envs put
  them; `reset(seed=[...])` takes one seed per env; `render()` gives one frame per env.
"""

from __future__ import annotations

import functools

import gymnasium
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnax.wrappers.gym import GymnaxToGymWrapper, GymnaxToVectorGymWrapper

from . import make, names
from .base import PixelEnv

PREFIX = "psrl/"
# Frames per second of each env's time step (Gymnasium's own render_fps where it has one).
RENDER_FPS = {"cartpole": 50, "cartpole-continuous": 50, "acrobot": 15, "mountaincar": 30, "pendulum": 30,
              "reacher": 50}


def env_id(name: str) -> str:
    """The registered id of an env: "psrl/<name>"."""
    return PREFIX + name


def register() -> list[str]:
    """Register every env of `names()` with gymnax and Gymnasium; -> their ids. Idempotent."""
    ids = []
    for name in names():
        eid = env_id(name)
        if eid not in gymnax.registered_envs:
            gymnax.register(eid, functools.partial(make, name))
        if eid not in gymnasium.registry:
            gymnasium.register(eid, entry_point=f"{__name__}:GymnasiumEnv",
                               vector_entry_point=f"{__name__}:GymnasiumVectorEnv", kwargs={"name": name})
        ids.append(eid)
    return ids


def rgb(frame) -> np.ndarray:
    """Grey frames uint8[..., H, W] -> RGB uint8[..., H, W, 3], the grey in every channel."""
    frame = np.asarray(frame)
    return np.repeat(frame[..., None], 3, axis=-1)


def _newest_frame(env, obs) -> jax.Array:
    """The newest frame uint8[H, W] of a pixel observation in `env`'s layout."""
    return obs[..., -1] if env.channels_last else obs[-1]


def _step_and_frame(env):
    """-> step(key, state, action, params): `env.step`'s six values and the frame uint8[H, W] of
    the state the step reached, before any reset."""

    def step(key, state, action, params):
        if isinstance(env, PixelEnv):
            out = env.step(key, state, action, params)
            return (*out, _newest_frame(env, out[5]["final_observation"]))
        *out, reached = env.step_with_final_state(key, state, action, params)
        return (*out, env.render(reached))

    return step


def _as_stepped(state, like):
    """A state from reset typed as `step` returns it (`like`, its jax.eval_shape): strong
    dtypes where gymnax's resets leave weak ones (Pendulum's last_u = 0.0), and committed to the
    device (the Reacher's model enters its step as a committed argument). The host loop's jit
    then compiles `step` once, not again for the second step."""

    def one(x, aval):
        weak = getattr(x, "weak_type", False) and not aval.weak_type
        return jax.lax.convert_element_type(x, aval.dtype) if weak else x

    state = jax.tree.map(one, state, like)
    return jax.device_put(state, jax.config.jax_default_device or jax.devices()[0])


def _metadata(name: str, **extra) -> dict:
    return {"name": name, "render_modes": ["rgb_array"], "render_fps": RENDER_FPS.get(name, 30), **extra}


def _check_render_mode(render_mode):
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")


class GymnasiumEnv(GymnaxToGymWrapper):
    """`gymnasium.make("psrl/<name>", render_mode=None, seed=None, params=None, **options)`:
    one env of `envs.make(name, **options)` as a Gymnasium env (see the module's notes)."""

    metadata = _metadata("psrl")

    def __init__(self, name: str, render_mode: str | None = None, seed: int | None = None, params=None,
                 **options):
        _check_render_mode(render_mode)
        self.metadata = _metadata(name)  # gymnax's __init__ updates it in place: this instance's
        env = make(name, **options)
        super().__init__(env, params, seed)
        self.metadata = _metadata(name)  # gymnax lists "human", which would need a window
        self.render_mode = render_mode
        self._jit_reset = jax.jit(self._env.reset)
        self._jit_step = jax.jit(_step_and_frame(self._env))
        self._jit_render = jax.jit(self._env.render)
        self._frame = None  # the frame of the state the last step reached, if it ended an episode
        self._stepped = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed(seed)
        if options is not None:
            self.env_params = options.get("env_params", self.env_params)
        self.key, reset_key = jax.random.split(self.key)
        obs, state = self._jit_reset(reset_key, self.env_params)
        if self._stepped is None:  # the types of the state step returns, traced once
            action = self._env.action_space(self.env_params).sample(reset_key)
            self._stepped = jax.eval_shape(self._jit_step, reset_key, state, action, self.env_params)[1]
        self.env_state, self._frame = _as_stepped(state, self._stepped), None
        return np.array(obs), {}

    def step(self, action):
        self.key, step_key = jax.random.split(self.key)
        obs, self.env_state, reward, terminated, truncated, info, frame = self._jit_step(
            step_key, self.env_state, action, self.env_params
        )
        info = jax.device_get(info)
        done = bool(terminated) or bool(truncated)
        # The env has reset itself; Gymnasium's step returns the episode's last observation.
        self._frame = frame if done else None
        obs = info["final_observation"] if done else obs
        return np.array(obs), float(reward), bool(terminated), bool(truncated), info

    def render(self):
        """The current frame as RGB, uint8[H, W, 3]; None (with a warning) without render_mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() needs render_mode='rgb_array' in gymnasium.make")
            return None
        return rgb(self._frame if self._frame is not None else self._jit_render(self.env_state))


class GymnasiumVectorEnv(GymnaxToVectorGymWrapper):
    """`gymnasium.make_vec("psrl/<name>", num_envs, render_mode=None, seed=None, params=None,
    **options)`: num_envs envs of `envs.make(name, **options)`, vmapped and jitted as one
    Gymnasium vector env (see the module's notes)."""

    metadata = _metadata("psrl", autoreset_mode=AutoresetMode.SAME_STEP)

    def __init__(self, name: str, num_envs: int = 1, render_mode: str | None = None, seed=None, params=None,
                 **options):
        _check_render_mode(render_mode)
        super().__init__(make(name, **options), num_envs, params, seed)
        self.metadata = _metadata(name, autoreset_mode=AutoresetMode.SAME_STEP)
        self.render_mode = render_mode
        self._jit_render = jax.jit(jax.vmap(self._env.render))
        self._stepped = None

    def _seed(self, seed=None):
        """One key per env: from one seed, split; from a sequence of num_envs seeds, one each."""
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"reset: {len(seed)} seeds for {self.num_envs} envs")
            self.key = jax.vmap(jax.random.key)(jnp.asarray(seed, jnp.uint32))
        else:
            super()._seed(seed)

    def reset(self, *, seed=None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        if self._stepped is None:  # the types of the state step returns, traced once
            keys = self._batched_key_split(self.key)[1]
            actions = jax.vmap(self._env.action_space(self.env_params).sample)(keys)
            self._stepped = jax.eval_shape(self._env.step, keys, self.env_state, actions, self.env_params)[1]
        self.env_state = _as_stepped(self.env_state, self._stepped)
        return np.array(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(jnp.asarray(action))
        info = jax.device_get(info)
        info["final_obs"], info["_final_obs"] = info["final_observation"], np.logical_or(terminated, truncated)
        return np.array(obs), np.array(reward), np.array(terminated), np.array(truncated), info

    def render(self):
        """One RGB frame uint8[H, W, 3] per env, a tuple; None (with a warning) without render_mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() needs render_mode='rgb_array' in gymnasium.make_vec")
            return None
        return tuple(rgb(self._jit_render(self.env_state)))

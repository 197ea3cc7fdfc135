"""The environment API shared by every psrl-jax env, and the one pixel wrapper.

`Env` is a gymnax-style functional environment whose observation is the true state
s = `true_state(state)`; each env file subclasses it with its dynamics, its true state and
its drawing. `PixelEnv` wraps any `Env`: it renders the state with the SDF rasteriser and
keeps a stack of the last L frames, so the observation becomes uint8[L, H, W] (or [H, W, L]
with `channels_last`) while the true state stays available through `true_state` and
`info["state"]`.

Both follow gymnax >= 1.0: `reset(key, params) -> (obs, state)` and
`step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)`,
auto-resetting when an episode ends, with gymnax's info keys `terminated`, `truncated` and
`final_observation` (the observation reached before the reset) beside `state`; `render(state,
params)` draws a state's frame, uint8[H, W]. Everything is pure, jittable and vmappable.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import spaces

from . import render


class Env:
    """Base of the state-observation envs. Subclasses define the abstract methods.

    Subclass contract (all pure):
      default_params                          -> params pytree with `max_steps_in_episode`
      reset_state(key, params)                -> env state (with an int `time` field)
      step_state(key, state, action, params)  -> (state, reward f32[], terminated bool[])
      true_state(state)                       -> float32[state_size], its entries named by state_names
      action_space(params), state_bounds(params) -> gymnax spaces / (low, high)
      canvas(size)                            -> render.Canvas
      background(canvas)                      -> float32[H, W] static layers (computed once)
      draw(state, canvas, background)         -> float32[H, W] in [0, 1]
    """

    name: str
    state_names: tuple[str, ...]  # what each entry of true_state is, in order
    render_size: int = 64  # H = W of `render`'s frames; `envs.make` sets it to image_size

    @property
    def state_size(self) -> int:
        return len(self.state_names)

    @property
    def num_actions(self) -> int:
        """gymnax's count: n for a Discrete action space, the action's size for a Box."""
        space = self.action_space()
        return int(space.n) if isinstance(space, spaces.Discrete) else int(np.prod(space.shape))

    @property
    def default_params(self):
        raise NotImplementedError

    def reset_state(self, key: chex.PRNGKey, params) -> Any:
        raise NotImplementedError

    def step_state(self, key: chex.PRNGKey, state, action, params):
        raise NotImplementedError

    def true_state(self, state) -> jax.Array:
        raise NotImplementedError

    def action_space(self, params=None):
        raise NotImplementedError

    def state_bounds(self, params) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def canvas(self, size: int) -> render.Canvas:
        raise NotImplementedError

    def background(self, canvas: render.Canvas) -> np.ndarray:
        raise NotImplementedError

    def draw(self, state, canvas: render.Canvas, background) -> jax.Array:
        raise NotImplementedError

    # ---- the public API, shared by every env -------------------------------------------

    def observation_space(self, params=None) -> spaces.Box:
        """Box of the true state, float32[state_size]."""
        low, high = self.state_bounds(params or self.default_params)
        return spaces.Box(low, high, (self.state_size,), jnp.float32)

    def reset(self, key: chex.PRNGKey, params=None) -> tuple[jax.Array, Any]:
        """-> (obs float32[n], state)."""
        params = self.default_params if params is None else params
        state = self.reset_state(key, params)
        return self.true_state(state), state

    def step(self, key: chex.PRNGKey, state, action, params=None):
        """One transition with auto-reset.

        Returns (obs, state, reward f32[], terminated bool[], truncated bool[], info).
        `truncated` is the time limit (Gymnasium's TimeLimit: it may be set together with
        `terminated`); `obs`/`state` are the reset ones when the episode ended. info, as
        gymnax's: "state" the true state reached by this step, before any reset;
        "terminated" and "truncated" as returned; "final_observation" the observation of the
        state reached before the reset (here the true state again).
        """
        return self.step_with_final_state(key, state, action, params)[:6]

    def step_with_final_state(self, key: chex.PRNGKey, state, action, params=None):
        """`step`'s six values and a seventh: the env state reached before any reset."""
        params = self.default_params if params is None else params
        key_step, key_reset = jax.random.split(key)
        next_state, reward, terminated = self.step_state(key_step, state, action, params)
        truncated = next_state.time >= params.max_steps_in_episode
        reached = self.true_state(next_state)
        done = jnp.logical_or(terminated, truncated)
        reset_state = self.reset_state(key_reset, params)
        state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, next_state)
        obs = self.true_state(state)
        reward = jnp.asarray(reward, jnp.float32)
        terminated = jnp.asarray(terminated, jnp.bool_)
        info = {"state": reached, "terminated": terminated, "truncated": truncated, "final_observation": reached}
        return obs, state, reward, terminated, truncated, info, next_state

    def render(self, state, params=None) -> jax.Array:
        """The frame of a state (what reset/step return): uint8[render_size, render_size]."""
        del params  # the drawing depends on the state alone
        canvas, background = self.render_layers(self.render_size)
        return render.to_uint8(self.draw(state, canvas, background))

    def render_layers(self, size: int) -> tuple[render.Canvas, np.ndarray]:
        """(canvas, static background float32[size, size]) at `size`, drawn once per size and kept:
        the background enters every frame as a constant."""
        cache = self.__dict__.setdefault("_layers", {})
        if size not in cache:
            with jax.ensure_compile_time_eval():  # concrete even when first called under jit
                canvas = self.canvas(size)
                cache[size] = canvas, np.asarray(self.background(canvas), dtype=np.float32)
        return cache[size]


class GymnaxEnv(Env):
    """An `Env` whose dynamics are a gymnax environment's `reset_env` / `step_env`."""

    def __init__(self, dynamics):
        self.dynamics = dynamics

    @property
    def default_params(self):
        return self.dynamics.default_params

    def reset_state(self, key, params):
        return self.dynamics.reset_env(key, params)[1]

    def step_state(self, key, state, action, params):
        _, state, reward, terminated, _ = self.dynamics.step_env(key, state, action, params)
        return state, reward, terminated

    def action_space(self, params=None):
        return self.dynamics.action_space(params or self.default_params)


@struct.dataclass
class PixelState:
    """State of a `PixelEnv`: the wrapped env's state and the last L frames as a ring.

    ring uint8[L, H, W] holds the newest frame in slot `head` (int32[]) and older ones behind
    it; `age` (int32[], at most L - 1) counts the frames of this episode before the newest, so
    slots older than the episode show its first frame instead (`ordered_stack`).
    """

    env_state: Any
    ring: jax.Array
    head: jax.Array
    age: jax.Array


def ordered_stack(state: PixelState) -> jax.Array:
    """The observation of a ring: uint8[L, H, W], oldest first, newest last."""
    L = state.ring.shape[0]
    back = jnp.minimum(jnp.arange(L - 1, -1, -1), state.age)  # how many frames back slot j shows
    return state.ring[(state.head - back) % L]


def push_frame(frames: jax.Array, frame: jax.Array, reset: jax.Array) -> jax.Array:
    """Shift an ordered stack by one: uint8[L, H, W], uint8[H, W], bool[] -> uint8[L, H, W].

    The newest frame goes last; on `reset` every slot takes the new frame.
    """
    older = jnp.where(reset, frame[None], frames[1:])
    return jnp.concatenate([older, frame[None]], axis=0)


def marker_side(image_size: int) -> int:
    """Side in pixels of the square that shows one action dimension (`PixelEnv.last_action`)."""
    return max(2, image_size // 16)


def shifts_stack() -> bool:
    """Whether `PixelEnv.step` shifts the stack (on the CPU) instead of writing the ring in place."""
    return jax.default_backend() == "cpu"


class PixelEnv:
    """Pixel observations for any `Env`: uint8[frame_stack, image_size, image_size], or
    uint8[image_size, image_size, frame_stack] with `channels_last`."""

    def __init__(self, env: Env, image_size: int, frame_stack: int, last_action: bool = False,
                 channels_last: bool = False):
        self.env = env
        self.image_size = image_size
        self.frame_stack = frame_stack
        self.last_action = last_action
        self.channels_last = channels_last
        self.canvas, self._background = env.render_layers(image_size)

    name = property(lambda self: self.env.name)
    state_size = property(lambda self: self.env.state_size)
    state_names = property(lambda self: self.env.state_names)
    default_params = property(lambda self: self.env.default_params)
    num_actions = property(lambda self: self.env.num_actions)

    def action_space(self, params=None):
        return self.env.action_space(params)

    def observation_space(self, params=None) -> spaces.Box:
        L, S = self.frame_stack, self.image_size
        return spaces.Box(0, 255, (S, S, L) if self.channels_last else (L, S, S), jnp.uint8)

    def true_state(self, state: PixelState) -> jax.Array:
        """float32[state_size] true state of the current frame."""
        return self.env.true_state(state.env_state)

    def render(self, state, params=None) -> jax.Array:
        """The frame of a state that reset/step returned: its newest frame, uint8[H, W], the last
        one of its observation (with `last_action`, its marker too); `render_env_state` draws the
        wrapped env's state."""
        del params
        return state.ring[state.head]

    def render_env_state(self, env_state) -> jax.Array:
        """One frame drawn from the wrapped env's state: uint8[H, W]; with `last_action` it shows
        no action, as an episode's first frame does (`step` draws the action that led to each
        later frame)."""
        return self._frame(env_state, self.action_marks() if self.last_action else None)

    def _observe(self, stack: jax.Array) -> jax.Array:
        """An ordered stack uint8[L, H, W] in the observation's layout."""
        return jnp.moveaxis(stack, 0, -1) if self.channels_last else stack

    def _frame(self, env_state, marks) -> jax.Array:
        img = self.env.draw(env_state, self.canvas, self._background)
        if marks is not None:  # one side x side square of grey marks[j] per action dimension j
            side = marker_side(self.image_size)
            img = img.at[:side, :side * marks.shape[0]].set(jnp.repeat(marks, side)[None, :])
        return render.to_uint8(img)

    def action_marks(self, action=None) -> jax.Array:
        """The grey levels that show an action: float32[D], D its dimensions (1 for a discrete one).
        Discrete a in 0..n-1 shows as (a + 1) / (n + 1); a Box action u as 0.5 + 0.45 u', u' its
        position in [-1, 1] between the bounds; no action (the first frame of an episode) as 0."""
        space = self.env.action_space()
        discrete = isinstance(space, spaces.Discrete)
        if action is None:
            return jnp.zeros((1 if discrete else int(np.prod(space.shape)),), jnp.float32)
        if discrete:
            return jnp.reshape((jnp.asarray(action, jnp.float32) + 1.0) / (space.n + 1.0), (1,))
        low, high = (np.broadcast_to(np.asarray(b, np.float32), space.shape).ravel() for b in (space.low, space.high))
        u = 2.0 * (jnp.ravel(jnp.asarray(action, jnp.float32)) - low) / (high - low) - 1.0
        return 0.5 + 0.45 * jnp.clip(u, -1.0, 1.0)

    def reset(self, key: chex.PRNGKey, params=None) -> tuple[jax.Array, PixelState]:
        """-> (obs uint8[L, H, W] or, channels_last, [H, W, L]; state); the stack holds L copies
        of the first frame."""
        _, env_state = self.env.reset(key, params)
        frame = self.render_env_state(env_state)
        ring = jnp.broadcast_to(frame, (self.frame_stack, *frame.shape))
        last = jnp.int32(self.frame_stack - 1)
        return self._observe(ring), PixelState(env_state, ring, last, last)

    def step(self, key: chex.PRNGKey, state: PixelState, action, params=None):
        """As `Env.step`, with obs uint8[L, H, W]; after an auto-reset every slot shows the new
        episode's first frame, so an episode never sees frames of the one before.
        info["final_observation"] is the stack the step reached before the reset: the last L
        frames of the episode that ended (the observation itself when none ended). It costs a
        second frame per step where it is used; XLA drops it where it is not."""
        _, env_state, reward, terminated, truncated, info, reached = self.env.step_with_final_state(
            key, state.env_state, action, params
        )
        done = jnp.logical_or(terminated, truncated)
        step_marks = self.action_marks(action) if self.last_action else None
        # After an auto-reset the frame is the new episode's first: it shows no action.
        marks = jnp.where(done, self.action_marks(), step_marks) if self.last_action else None
        frame = self._frame(env_state, marks)
        final = jnp.concatenate([ordered_stack(state)[1:], self._frame(reached, step_marks)[None]])
        obs, state = self._push(state, env_state, frame, done)
        info = {**info, "final_observation": self._observe(jnp.where(done, final, obs))}
        return self._observe(obs), state, reward, terminated, truncated, info

    def _push(self, state: PixelState, env_state, frame: jax.Array, done: jax.Array):
        """-> (ordered stack uint8[L, H, W], PixelState) after `frame`, the step's newest one."""
        last = self.frame_stack - 1
        if shifts_stack():
            # Shifting the ordered stack (head = age = L - 1 for good) is faster on the CPU; the
            # ring's one-frame write in place is faster on a GPU (docs/performance.md).
            # ordered_stack is the ring itself here, and puts a ring from another backend (a
            # resumed checkpoint) in order.
            frames = push_frame(ordered_stack(state), frame, done)
            newest = jnp.full_like(state.head, last)
            return frames, PixelState(env_state, frames, newest, newest)
        head = (state.head + 1) % self.frame_stack
        ring = jax.lax.dynamic_update_slice(state.ring, frame[None], (head, 0, 0))
        state = PixelState(env_state, ring, head, jnp.where(done, 0, jnp.minimum(state.age + 1, last)))
        return ordered_stack(state), state

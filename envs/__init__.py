"""Pixel environments in JAX (five classic-control tasks and an MJX Reacher), each exposing
its true state: `psrl_jax.envs` (the folder envs/ of the repository).

    from psrl_jax import envs
    env = envs.make("cartpole")                 # uint8[4, 64, 64] observations
    env = envs.make("pendulum", pixels=False)   # the true state as observation
    obs, state = env.reset(key)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action)
    s = env.true_state(state)                   # float32[env.state_size], entries named by env.state_names
    frame = env.render(state)                   # uint8[64, 64], the frame of that state

`register()` makes every env known to gymnax (`gymnax.make("psrl/cartpole")`) and Gymnasium
(`gymnasium.make("psrl/cartpole")`, `gymnasium.make_vec`); nothing is registered on import.
"""

from __future__ import annotations

import importlib

from .base import Env, PixelEnv, PixelState

# name -> ".module:Class" of this package, imported on first use so importing it stays light.
REGISTRY = {
    "cartpole": ".cartpole:CartPole",
    "cartpole-continuous": ".cartpole_continuous:ContinuousCartPole",
    "acrobot": ".acrobot:Acrobot",
    "mountaincar": ".mountaincar:MountainCar",
    "pendulum": ".pendulum:Pendulum",
    "reacher": ".reacher:Reacher",
}
OPTIONS = {"image_size": 64, "frame_stack": 4, "pixels": True, "last_action": False, "channels_last": False}
MIN_IMAGE_SIZE = 8


def names() -> list[str]:
    """The registered env names."""
    return list(REGISTRY)


def _check_int(key: str, value, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"envs.make: {key} must be an integer >= {low}, got {value!r}")


def make(name: str, **options) -> Env | PixelEnv:
    """Build a registered env.

    Options: image_size (int, H = W, default 64), frame_stack (int L, default 4),
    pixels (bool, default True; False gives the true state float32[n] as observation),
    last_action (bool, default False; each frame shows the action that led to it in its top-left
    corner, `PixelEnv.action_marks`: a frame fixes positions, so without it a stack of frames
    shows the state one step late, missing the last action's effect on the velocities),
    channels_last (bool, default False; True gives observations uint8[H, W, L], the layout of
    flax's and brax's vision networks, instead of uint8[L, H, W]).
    With pixels=False, `render` still draws frames of image_size.
    Raises ValueError naming the valid choices for an unknown name or option.
    """
    if name not in REGISTRY:
        raise ValueError(f"unknown env {name!r}; valid envs: {', '.join(REGISTRY)}")
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        valid = ", ".join(f"{k} (default {v!r})" for k, v in OPTIONS.items())
        raise ValueError(f"unknown option(s) {', '.join(map(repr, unknown))} for envs.make; valid options: {valid}")
    opts = {**OPTIONS, **options}
    _check_int("image_size", opts["image_size"], MIN_IMAGE_SIZE)
    _check_int("frame_stack", opts["frame_stack"], 1)
    for flag in ("pixels", "last_action", "channels_last"):
        if not isinstance(opts[flag], bool):
            raise ValueError(f"envs.make: {flag} must be True or False, got {opts[flag]!r}")
    module, cls = REGISTRY[name].split(":")
    env = getattr(importlib.import_module(module, __package__), cls)()
    env.render_size = opts["image_size"]
    if not opts["pixels"]:
        return env
    return PixelEnv(env, opts["image_size"], opts["frame_stack"], opts["last_action"], opts["channels_last"])


def register() -> list[str]:
    """Register every env with gymnax and Gymnasium as "psrl/<name>"; -> those ids.

    `gymnax.make("psrl/pendulum", **options)` then returns (env, env.default_params), and
    `gymnasium.make("psrl/pendulum", render_mode="rgb_array", **options)` and
    `gymnasium.make_vec("psrl/pendulum", num_envs)` wrap it with gymnax's Gymnasium wrappers
    (`interop`). Registering again does nothing.
    """
    from . import interop

    return interop.register()


__all__ = ["Env", "PixelEnv", "PixelState", "REGISTRY", "OPTIONS", "make", "names", "register"]

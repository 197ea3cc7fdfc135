"""The policy's head pi~ as a function of what it reads, in the units an explanation speaks.

    x = read(params, hparams, env_steps, obs, s)      # f32[B, m]: the head's input, in the units of s
    decision = decide(params, hparams, env_steps, x)  # Decision: the env action at x, and its score

x is the head's input z with g(o) put back in the units of s: [g(o) * state_scale, h(o)] for the
methods with g (psrl, e2e-bottleneck, repr-first, policy-first; [s, h] while policy-first reads
s), s for true-state, and the CNN's features for e2e, adqn and appo. `decide` runs the run's own
network on x with its torso skipped, so any x, visited or not, can be asked.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax import methods
from psrl_jax.config import Config
from psrl_jax.methods import METHODS
from psrl_jax.networks import ActorCritic, QNetwork, Torso


class HeadInput(NamedTuple):
    """What the head of one agent reads: a name per dimension of x, and which dimensions are which."""

    names: tuple[str, ...]  # one per dimension of x
    state: int  # the leading dimensions that hold g(o) or s (0: the head reads CNN features)
    named: bool  # whether those are the state's own dimensions (g trained on s, or s): their names mean something
    active: np.ndarray  # bool[m]: the dimensions the head reads (latents past K are masked to 0)
    reads: str  # "g(o)", "s", "an unsupervised bottleneck" or "CNN features"


class Decision(NamedTuple):
    """The head's decision at a batch of inputs."""

    action: jax.Array  # int32[B] (discrete) or f32[B, A] (continuous, clipped to the action space)
    score: jax.Array  # f32[B]: the margin of the greedy action over the next best (Q or logits), or
    #                   f32[B, A]: the mean action, unclipped, in the env's units


def is_discrete(config: Config) -> bool:
    return hasattr(config.make_env(pixels=False).action_space(), "n")


def head_input(config: Config, k: int, beta: float, reads_true_state: bool) -> HeadInput:
    """The HeadInput of an agent with K = k and supervised weight beta (0: g learns from RL alone)."""
    method = METHODS[config.method]
    names = tuple(config.make_env(pixels=False).state_names)
    n = len(names)
    if not method.pixels:
        return HeadInput(names, n, True, np.ones(n, bool), "s")
    if not method.bottleneck:
        return HeadInput(tuple(f"f{i + 1}" for i in range(config.hidden)), 0, False,
                         np.ones(config.hidden, bool), "CNN features")
    latents = tuple(f"h{i + 1}" for i in range(config.k_max))
    active = np.arange(n + config.k_max) < n + k
    if reads_true_state:
        return HeadInput(names + latents, n, True, active, "s")
    if method.supervised and beta > 0:
        return HeadInput(names + latents, n, True, active, "g(o)")
    return HeadInput(tuple(f"z{i + 1}" for i in range(n)) + latents, n, False, active, "an unsupervised bottleneck")


def input_scale(config: Config) -> np.ndarray:
    """f32[m]: x = z * input_scale, z the head's input (g and s are learnt in units of s / state_scale)."""
    method = METHODS[config.method]
    n = config.make_env(pixels=False).state_size
    scale = np.asarray(config.scale_for(n), np.float32)
    if not method.pixels:
        return scale
    if not method.bottleneck:
        return np.ones(config.hidden, np.float32)
    return np.concatenate([scale, np.ones(config.k_max, np.float32)])


def network(config: Config) -> nn.Module:
    """The network the config's trainer builds (ddqn.py, ppo.py)."""
    method = METHODS[config.method]
    env = config.make_env(method.pixels)
    torso = Torso.from_config(config, method, env.state_size)
    space = env.action_space()
    if config.algo == "ddqn":
        return QNetwork(torso, space.n)
    return ActorCritic(torso, space.n if hasattr(space, "n") else space.shape[0])


def _state_input(config: Config, hparams, env_steps):
    """Whether the head reads s in place of g(o) at env_steps (policy-first before its switch), as the trainers."""
    return methods.phase(METHODS[config.method], hparams.pretrain_frac, env_steps / config.total_steps).state_input


def make_reader(config: Config):
    """Build read(params, hparams, env_steps, obs [B, ...], s f32[B, n]) -> x f32[B, m]: the head's
    input at these observations, in the units of s (module docstring)."""
    method = METHODS[config.method]
    torso = Torso.from_config(config, method, config.make_env(pixels=False).state_size)
    scale = jnp.asarray(input_scale(config))

    def read(params, hparams, env_steps, obs, s):
        chex.assert_rank(s, 2)
        z, _, _ = torso.apply({"params": params["params"].get("torso", {})}, obs, hparams.k, s,
                              _state_input(config, hparams, env_steps))
        return z * scale

    return read


def make_decide(config: Config):
    """Build decide(params, hparams, env_steps, x f32[B, m]) -> Decision: the head of the run's network
    at inputs x (as make_reader gives them), the action as the evaluation picks it: greedy (DDQN,
    discrete PPO) or the mean, clipped and scaled to the action space (continuous PPO)."""
    net = network(config)
    scale = jnp.asarray(input_scale(config))
    n = config.make_env(pixels=False).state_size
    space = config.make_env(pixels=False).action_space()
    discrete = hasattr(space, "n")

    def decide(params, hparams, env_steps, x):
        chex.assert_rank(x, 2)
        chex.assert_axis_dimension(x, 1, scale.shape[0])
        z = x / scale
        batch = x.shape[0]

        def torso_gives_z(next_fun, args, kwargs, context):  # the head reads x, whatever the observation
            if isinstance(context.module, Torso) and context.method_name == "__call__":
                return z, z[:, :n], z[:, n:]
            return next_fun(*args, **kwargs)

        with nn.intercept_methods(torso_gives_z):
            out = net.apply(params, jnp.zeros((batch, 1, 1, 1), jnp.uint8), hparams.k, jnp.zeros((batch, n)),
                            _state_input(config, hparams, env_steps))
        if config.algo == "ddqn" or discrete:
            logits = out["q"] if config.algo == "ddqn" else out["actor"]
            top = jax.lax.top_k(logits, 2)[0]
            return Decision(jnp.argmax(logits, -1), top[:, 0] - top[:, 1])
        mean = out["actor"] * space.high
        return Decision(jnp.clip(out["actor"], -1.0, 1.0) * space.high, mean)

    return decide

"""Run configuration: one flat, frozen dataclass, read from YAML, overridden, validated.

Every check lives here and runs before anything is compiled, so a bad value fails with a
one-line `ConfigError` naming the key and what is allowed. `HParams` holds the values a
sweep may vary: they enter `train` as traced arrays, so many agents share one program.
"""

from __future__ import annotations

import dataclasses
import difflib
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import yaml
from flax import struct

from psrl_jax import envs  # envs know nothing of training; the config asks their registry and builds its env
from psrl_jax.errors import BrokenFile, ConfigError  # ConfigError: a bad value, its message names the key
from psrl_jax.files import read_yaml
from psrl_jax.methods import METHODS

ALGOS = ("ddqn", "ppo")
METHOD_SECTION = "methods"  # a config file's values per method, over its top level: methods: {e2e: {lr: 1.0e-3}}
# The paper's algorithm per env: DDQN where actions are few, PPO where they are continuous.
DEFAULT_ALGO = {"cartpole": "ddqn", "acrobot": "ddqn", "mountaincar": "ddqn",
                "pendulum": "ppo", "cartpole-continuous": "ppo", "reacher": "ppo"}


def _field(default, low=None, high=None, choices=None, doc=""):
    return dataclasses.field(default=default, metadata={"low": low, "high": high, "choices": choices, "doc": doc})


@dataclasses.dataclass(frozen=True)
class Config:
    env: str = _field("cartpole", doc="environment name (envs.names())")
    method: str = _field("psrl", choices=tuple(METHODS), doc=", ".join(METHODS))
    algo: str = _field("ddqn", choices=ALGOS, doc="ddqn (discrete actions) or ppo")
    image_size: int = _field(64, low=8, doc="frame height = width, pixels")
    frame_stack: int = _field(4, low=1, doc="frames per observation")
    last_action: bool = _field(False, doc="each frame shows the action that led to it (envs.make): frames alone "
                                          "fix the state one step late, without the last action's effect")
    # budget and evaluation
    total_steps: int = _field(200_000, low=1, doc="env steps per agent")
    num_envs: int = _field(16, low=1, doc="parallel envs per agent")
    num_evals: int = _field(10, low=1, doc="evaluations during training (the last at the end)")
    eval_envs: int = _field(16, low=1, doc="held-out episodes per evaluation")
    checkpoint_every: int = _field(5, low=1, doc="evaluations between checkpoints (and one at the end, and on a signal)")
    # PSRL and shared hyperparameters (the traced ones are in HParams)
    k: int = _field(0, low=0, doc="latent features h used (0..k_max)")
    k_max: int = _field(4, low=0, doc="width of the latent head; K is masked to its first k")
    beta: float = _field(1.0, low=0.0, doc="weight of the supervised loss on g")
    lr: float = _field(2.5e-4, low=0.0, doc="Adam learning rate (at the start: see lr_decay)", high=1.0)
    lr_decay: float = _field(0.0, low=0.0, high=1.0,
                             doc="the learning rate falls linearly by this fraction of lr over training (1: to 0)")
    gamma: float = _field(0.99, low=0.0, high=1.0, doc="discount")
    max_grad_norm: float = _field(10.0, low=0.0, doc="global-norm gradient clipping")
    reward_scale: float = _field(1.0, low=0.0, doc="rewards are multiplied by this for learning")
    pretrain_frac: float = _field(0.5, low=0.0, high=1.0, doc="repr-first, policy-first: fraction of training before the switch")
    # network
    conv: tuple = _field(((32, 8, 4), (64, 4, 2), (64, 3, 1)), doc="CNN layers as (channels, kernel, stride)")
    hidden: int = _field(256, low=1, doc="width of the encoder's dense layer and of the heads")
    cnn_dtype: str = _field("float32", choices=("float32", "bfloat16"),
                            doc="compute dtype of the CNN encoder (parameters and heads stay float32)")
    conv_impl: str = _field("im2col", choices=("im2col", "xla"),
                            doc="convolutions as matrix products and slices (im2col_conv) or XLA's convolution")
    deterministic: bool = _field(False, doc="compile with XLA's deterministic GPU kernels (xla_gpu_deterministic_ops), "
                                            "so that a run repeats bit for bit in another process; the CPU's are already")
    state_scale: tuple = _field((), doc="per-dimension scale of s: g predicts s / state_scale (default 1)")
    # DDQN
    buffer_size: int = _field(50_000, low=1, doc="replay capacity in transitions, per agent")
    batch_size: int = _field(128, low=1, doc="replay minibatch")
    learning_starts: int = _field(5_000, low=0, doc="env steps before the first update")
    train_every: int = _field(1, low=1, doc="vector env steps between gradient steps")
    keep_terminal: int = _field(0, low=0, doc="newest terminal transitions kept in a store of their own, which the replay "
                                "buffer does not overwrite (sampled with the rest; at least num_envs, or 0: none)")
    huber_delta: float = _field(0.0, low=0.0, doc="TD errors beyond this are penalised linearly (Huber); 0: squared")
    target_every: int = _field(1_000, low=1, doc="env steps between target-network copies")
    eps_start: float = _field(1.0, low=0.0, high=1.0, doc="initial exploration rate")
    eps_end: float = _field(0.05, low=0.0, high=1.0, doc="final exploration rate")
    eps_decay_steps: int = _field(50_000, low=1, doc="env steps of the linear epsilon decay")
    eps_duration_max: int = _field(1, low=1, doc="longest hold of a random action (ez-greedy, psrl_jax.exploration); "
                                   "1: plain epsilon-greedy")
    eps_duration_mu: float = _field(2.0, low=0.0, doc="a random action is held n steps with P(n) ~ n^-mu, n <= eps_duration_max")
    # PPO
    rollout_len: int = _field(128, low=1, doc="steps per env per rollout")
    epochs: int = _field(4, low=1, doc="passes over each rollout")
    minibatches: int = _field(4, low=1, doc="minibatches per epoch")
    gae_lambda: float = _field(0.95, low=0.0, high=1.0, doc="GAE lambda")
    clip: float = _field(0.2, low=0.0, doc="PPO ratio clip")
    ent_coef: float = _field(0.01, low=0.0, doc="entropy bonus")
    vf_coef: float = _field(0.5, low=0.0, doc="value-loss weight")

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)

    def make_env(self, pixels: bool = True):
        """The env this config trains on: its pixel observations (or the true state)."""
        return envs.make(self.env, image_size=self.image_size, frame_stack=self.frame_stack, pixels=pixels,
                         last_action=self.last_action)

    def scale_for(self, state_size: int) -> tuple:
        """state_scale with its default filled in: 1 for each of the env's `state_size` dims."""
        return tuple(self.state_scale or (1.0,) * state_size)


FIELDS = {f.name: f for f in dataclasses.fields(Config)}


@struct.dataclass
class HParams:
    """Traced hyperparameters of one agent (scalars; a sweep stacks them on a leading axis)."""

    k: jnp.ndarray  # int32
    beta: jnp.ndarray
    lr: jnp.ndarray
    lr_decay: jnp.ndarray
    gamma: jnp.ndarray
    huber_delta: jnp.ndarray
    eps_end: jnp.ndarray
    eps_decay_steps: jnp.ndarray
    ent_coef: jnp.ndarray
    clip: jnp.ndarray
    pretrain_frac: jnp.ndarray

    @classmethod
    def from_config(cls, config: Config, **overrides) -> "HParams":
        values = {name: overrides.get(name, getattr(config, name)) for name in cls.__dataclass_fields__}
        if not METHODS[config.method].supervised:
            values["beta"] = 0.0
        dtype = {"k": jnp.int32}
        return cls(**{n: jnp.asarray(v, dtype.get(n, jnp.float32)) for n, v in values.items()})

    def learning_rate(self, progress: jnp.ndarray) -> jnp.ndarray:
        """Adam's step size at `progress` (env steps / total_steps, float[]): lr, decayed linearly
        by lr_decay (against DDQN's late collapse on CartPole: docs/results.md)."""
        return self.lr * (1.0 - self.lr_decay * jnp.clip(progress, 0.0, 1.0))


def _suggest(key: str) -> str:
    close = difflib.get_close_matches(key, FIELDS, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _coerce(key: str, value: Any) -> Any:
    """Convert a YAML/CLI value to the field's type, or raise ConfigError."""
    if key not in FIELDS:
        raise ConfigError(f"unknown config key {key!r}{_suggest(key)}; valid keys: {', '.join(FIELDS)}")
    kind = type(FIELDS[key].default)
    if kind is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key {key!r} must be a list, got {value!r}")
        return tuple(tuple(v) if isinstance(v, (list, tuple)) else v for v in value)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if not isinstance(value, kind) or isinstance(value, bool) != (kind is bool):
        raise ConfigError(f"config key {key!r} must be {kind.__name__}, got {value!r}")
    return value


def load_yaml(path, fix: str = "") -> dict:
    """A config file's keys and values (path: a file, or a committed config of psrl_jax.configs).
    errors.BrokenFile, naming the file, for one that is missing, not YAML, not a mapping, or holds a
    key this version does not know or a value of another type; `fix` says what to do then."""
    path = path if isinstance(path, Traversable) else Path(path)
    name = f"config file {str(path)!r}"
    if not path.is_file():
        raise BrokenFile(name, "not found", fix)
    values = read_yaml(path, fix, name)
    try:
        for key, value in values.items():
            if key == METHOD_SECTION:
                check_methods(value)
            else:
                _coerce(str(key), value)
    except ConfigError as e:
        raise BrokenFile(name, f"is not a valid config: {e}", fix) from None
    return values


def check_methods(section: Any) -> None:
    """ConfigError unless `section` maps method names to mappings of config keys (not method or env)."""
    if not isinstance(section, dict):
        raise ConfigError(f"{METHOD_SECTION!r} must map methods to their values, got {section!r}")
    for method, values in section.items():
        if method not in METHODS:
            raise ConfigError(f"{METHOD_SECTION}: unknown method {method!r}; valid methods: {', '.join(METHODS)}")
        if not isinstance(values, dict):
            raise ConfigError(f"{METHOD_SECTION}: {method}'s values must be a mapping of keys, got {values!r}")
        for key, value in values.items():
            if key in ("method", "env"):
                raise ConfigError(f"{METHOD_SECTION}: {method} cannot set {key!r}")
            _coerce(str(key), value)


def method_keys(env: str) -> set[str]:
    """The keys that `env`'s committed config sets per method (its METHOD_SECTION): its cells may differ in them."""
    section = load_yaml(env_config_path(env)).get(METHOD_SECTION) or {}
    return {key for values in section.values() for key in values}


def parse_overrides(items: list[str]) -> dict:
    """['lr=1e-3', 'conv=[[16,8,4]]'] -> {'lr': 0.001, 'conv': [[16, 8, 4]]} (values read as YAML)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        value = yaml.safe_load(text)
        if isinstance(value, str):  # YAML reads 5e-4 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        out[key.strip()] = value
    return out


def committed_configs() -> dict[str, Traversable]:
    """The configs that ship with psrl-jax (psrl_jax.configs, the folder configs/): name -> file."""
    return {f.name[:-5]: f for f in sorted(files("psrl_jax.configs").iterdir(), key=lambda f: f.name)
            if f.name.endswith(".yaml")}


def env_config_path(env: str) -> Traversable:
    """The committed config of `env`; ConfigError naming the env where there is none."""
    committed = committed_configs()
    if env not in committed:
        raise ConfigError(f"no committed config for env {env!r} (psrl_jax.configs holds {', '.join(committed)}); "
                          "give one with --config FILE")
    return committed[env]


def make_config(env: str | None = None, config_file: str | None = None, overrides: dict | None = None) -> Config:
    """Defaults < the env's committed config (configs/<env>.yaml, or `config_file`) < its METHOD_SECTION's
    values for the method that runs < overrides, validated.
    ConfigError for a bad value, or an env that has no committed config and no `config_file`."""
    values: dict = {}
    if config_file is not None:
        values.update(load_yaml(config_file))
    elif env is not None:
        check_env(env)
        values.update(load_yaml(env_config_path(env)))
    if env is not None:
        values["env"] = env
    overrides = overrides or {}
    per_method = values.pop(METHOD_SECTION, None) or {}
    values.update(per_method.get(overrides.get("method", values.get("method", Config.method)), {}))
    values.update(overrides)
    method = METHODS.get(values.get("method", Config.method))
    if method is not None and method.algo and "algo" not in overrides:  # adqn, appo exist for one algorithm
        values["algo"] = method.algo
    values.setdefault("algo", DEFAULT_ALGO.get(values.get("env", Config.env), "ppo"))
    config = Config(**{k: _coerce(k, v) for k, v in values.items()})
    validate(config)
    return config


def check_env(name: str) -> None:
    """ConfigError naming the valid envs unless `name` is one."""
    if name not in envs.REGISTRY:
        raise ConfigError(f"unknown env {name!r}; valid envs: {', '.join(envs.REGISTRY)}")


def config_from_flags(env: str, config_file, overrides: dict, **flags) -> Config:
    """The config a command line gives: `config_file` (default configs/<env>.yaml), then `overrides`
    (the parsed --set KEY=VALUE items), then the config keys of `flags` that were given (not None)."""
    given = {key: value for key, value in flags.items() if value is not None}
    return make_config(env, config_file, {**overrides, **given})


def conv_output_size(size: int, conv) -> int:
    """Side of the CNN's last feature map for a `size` x `size` input (VALID padding)."""
    for _, kernel, stride in conv:
        size = (size - kernel) // stride + 1
    return size


def validate(config: Config) -> None:
    """Raise ConfigError for the first bad value, naming the key and the allowed range."""
    for name, f in FIELDS.items():
        value = getattr(config, name)
        low, high, choices = f.metadata["low"], f.metadata["high"], f.metadata["choices"]
        if choices and value not in choices:
            raise ConfigError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
        if low is not None and value < low or high is not None and value > high:
            rng = f">= {low}" if high is None else f"in [{low}, {high}]"
            raise ConfigError(f"{name} must be {rng}; got {value!r}")
    check_env(config.env)
    method = METHODS[config.method]
    if method.algo and config.algo != method.algo:
        raise ConfigError(f"method {config.method} runs with algo {method.algo}; got algo {config.algo}")
    env = config.make_env(pixels=False)
    discrete = hasattr(env.action_space(), "n")
    if config.algo == "ddqn" and not discrete:  # a method made for DDQN has PPO twins to name instead
        what, use = ((f"method {config.method} runs with algo ddqn, which",
                      ", ".join(m for m, v in METHODS.items() if v.algo == "ppo")) if method.algo
                     else ("algo ddqn", "algo ppo"))
        raise ConfigError(f"{what} needs discrete actions; {config.env} has continuous ones: use {use}")
    if config.state_scale and len(config.state_scale) != env.state_size:
        raise ConfigError(f"state_scale must have {env.state_size} entries for {config.env} "
                          f"(its true-state size); got {len(config.state_scale)}")
    if any(not isinstance(v, (int, float)) or v <= 0 for v in config.state_scale):
        raise ConfigError(f"state_scale entries must be numbers > 0; got {list(config.state_scale)}")
    if config.k > config.k_max:
        raise ConfigError(f"k must be in [0, k_max={config.k_max}]; got {config.k}")
    if not config.conv or any(len(layer) != 3 or min(layer) < 1 for layer in config.conv):
        raise ConfigError(f"conv must be a non-empty list of (channels, kernel, stride) >= 1; got {config.conv!r}")
    if conv_output_size(config.image_size, config.conv) < 1:
        smallest = next(s for s in range(1, 4096) if conv_output_size(s, config.conv) >= 1)
        raise ConfigError(f"image_size {config.image_size} is too small for conv {list(config.conv)}; "
                          f"use image_size >= {smallest} or a smaller CNN")
    if config.algo == "ddqn":
        if config.batch_size > config.buffer_size:
            raise ConfigError(f"batch_size ({config.batch_size}) must be <= buffer_size ({config.buffer_size})")
        if config.buffer_size < (config.frame_stack + 1) * config.num_envs:
            raise ConfigError(f"buffer_size ({config.buffer_size}) must be >= (frame_stack + 1) x num_envs = "
                              f"{(config.frame_stack + 1) * config.num_envs}, so a stack and its successor fit")
        if 0 < config.keep_terminal < config.num_envs:
            raise ConfigError(f"keep_terminal ({config.keep_terminal}) must be 0 or >= num_envs ({config.num_envs}): "
                              "one vector step may end every env's episode")
        if config.learning_starts < 2 * config.num_envs:
            raise ConfigError(f"learning_starts ({config.learning_starts}) must be >= 2 x num_envs = "
                              f"{2 * config.num_envs}: two vector steps before the first sample")
    if config.algo == "ppo" and (config.num_envs * config.rollout_len) % config.minibatches:
        raise ConfigError(f"minibatches ({config.minibatches}) must divide num_envs * rollout_len "
                          f"({config.num_envs * config.rollout_len})")
    if config.algo == "ppo":
        needed, what = config.num_envs * config.rollout_len * config.num_evals, "num_envs x rollout_len x num_evals"
    else:
        needed = config.learning_starts + config.num_envs * config.train_every * config.num_evals
        what = "learning_starts + num_envs x train_every x num_evals"
    if config.total_steps < needed:
        raise ConfigError(f"total_steps ({config.total_steps}) must be >= {needed} ({what})")


def describe_keys() -> str:
    """Every config key, a line each: its default, its range or choices, whether a sweep may vary it (a
    traced HParams field), and its doc."""
    traced = set(HParams.__dataclass_fields__)
    width = max(map(len, FIELDS))
    lines = []
    for name, f in FIELDS.items():
        low, high, choices = f.metadata["low"], f.metadata["high"], f.metadata["choices"]
        allowed = [f"one of {', '.join(choices)}" if choices else
                   f"in [{low}, {high}]" if low is not None and high is not None else
                   f">= {low}" if low is not None else ""] + (["sweepable"] if name in traced else [])
        allowed = "; ".join(a for a in allowed if a)
        doc = f.metadata["doc"] if not choices else ""  # the choices are the doc of a choice key
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        lines.append(f"{name:<{width}}  {default!r}" + (f"  ({allowed})" if allowed else "") + (f"  {doc}" if doc else ""))
    return "\n".join(lines)


def non_default(config: Config) -> dict:
    """The keys whose values differ from Config's defaults, as to_dict gives them (YAML-ready)."""
    defaults = to_dict(Config())
    return {k: v for k, v in to_dict(config).items() if v != defaults[k]}


def to_dict(config: Config) -> dict:
    """Plain YAML-ready values (tuples as lists)."""

    def plain(v):
        return [plain(x) for x in v] if isinstance(v, tuple) else v

    return {k: plain(v) for k, v in dataclasses.asdict(config).items()}

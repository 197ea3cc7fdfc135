"""A trained agent, loaded from its run folder, to act with.

    policy = load_policy("runs/cartpole", agent=0)
    obs, state = policy.env.reset(jax.random.key(0))
    action = policy.act(obs)                  # the evaluation's action: greedy (DDQN), the mean (PPO)
    policy.predict_state(obs)                 # g(o) in the units of s (None for methods without g)

The parameters come from the agent's latest checkpoint, so a run still training (or stopped) can
be read; `evals_done` says after how many of its `config.num_evals` evaluations.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax.agents import agent_hparams
from psrl_jax.config import Config, ConfigError, HParams
from psrl_jax.methods import METHODS
from psrl_jax.portable import as_batch
from psrl_jax.run_folder import RunFolder
from psrl_jax.trainers import make_trainer


@dataclasses.dataclass
class Policy:
    """One agent of a run: its config, env, parameters and the point of training they are from."""

    config: Config
    env: Any  # the env the agent acts in, made with the run's options (its true state for true-state)
    agent: dict  # its seed and hyperparameters, as in run.json
    index: int  # its index in run.json (metrics.csv's `agent`)
    params: Any  # network parameters, one agent's (no leading axis)
    hparams: HParams
    env_steps: jax.Array  # int32[]: env steps of training behind the parameters
    evals_done: int

    def __post_init__(self):
        self._policy = make_trainer(self.config).policy
        self._scale = jnp.asarray(self.config.scale_for(self.env.state_size), jnp.float32)
        self._jitted = jax.jit(lambda obs, s: self.apply(self.params, obs, s))

    def apply(self, params, obs, s=None):
        """The policy as a pure function of its parameters: (params, obs [B, ...], s f32[B, n] or None)
        -> (actions [B, ...], g(o) f32[B, n] in the units of s). s is read only by agents that act on
        the true state: a true-state agent's obs is s; without it, zeros stand in."""
        if not self.method.pixels:
            s = obs
        elif s is None:
            s = jnp.zeros((obs.shape[0], self.env.state_size), jnp.float32)
        action, pred = self._policy(params, self.hparams, self.env_steps)(obs, s)
        return action, pred * self._scale

    @property
    def method(self):
        return METHODS[self.config.method]

    @property
    def has_state_predictor(self) -> bool:
        return self.method.bottleneck

    def reads_true_state(self) -> bool:
        """Whether the policy's heads read s itself at this point of training (a true-state agent, or
        policy-first before its switch), not g(o)."""
        if not self.method.pixels:
            return True
        if self.method.pretrain != "policy":
            return False
        return bool(self.env_steps / self.config.total_steps < self.hparams.pretrain_frac)  # as methods.phase

    def _run(self, obs, true_state, acting: bool = True):
        batch, single = as_batch(obs, self.env.observation_space().shape, f"observations of {self.config.env}")
        if acting and self.reads_true_state() and self.method.pixels and true_state is None:
            raise ValueError("this policy-first agent reads the true state until its switch (pretrain_frac): "
                             "pass true_state=")
        s = None if true_state is None else jnp.asarray(true_state, jnp.float32).reshape(len(batch), -1)
        action, pred = self._jitted(batch, s)
        return (action[0], pred[0]) if single else (action, pred)

    def act(self, obs, true_state=None):
        """The evaluation's action for one observation or a batch [B, ...] of them: the greedy action
        (DDQN) or the mean action clipped to the action space (PPO). true_state is read only by agents
        that act on s (policy-first before its switch)."""
        return self._run(obs, true_state)[0]

    def predict_state(self, obs):
        """g(o) in the units of s (float32[n], or [B, n] for a batch); None for methods without g."""
        if not self.has_state_predictor:
            return None
        return self._run(obs, None, acting=False)[1]  # g(o) reads the pixels alone


def load_policies(run_dir, agents: list[int]) -> list[Policy]:
    """Several agents of one run, their checkpoints read once. ConfigError, in one line, for a folder
    without a run or checkpoints, an agent it does not hold, or a checkpoint of another version."""
    folder = RunFolder(run_dir)
    config, spec, done = folder.check_trained(agents)
    try:
        params = folder.load_part(agents)
        steps = folder.load_part(agents, "env_steps")
    except (KeyError, ValueError) as e:
        raise ConfigError(f"cannot read the parameters of {folder.path}: its checkpoints were written by another "
                          f"version of psrl-jax? ({str(e).splitlines()[0][:200]})") from None
    env = config.make_env(METHODS[config.method].pixels)
    return [Policy(config, env, spec[i], i, jax.tree.map(lambda p: p[j], params), agent_hparams(config, spec[i]),
                   jnp.asarray(np.asarray(steps)[j], jnp.int32), done[i]) for j, i in enumerate(agents)]


def load_policy(run_dir, agent: int = 0) -> Policy:
    """Agent `agent` (its index in run.json, metrics.csv's `agent`) of the run in `run_dir`, finished or
    not, from its latest checkpoint."""
    return load_policies(run_dir, [agent])[0]

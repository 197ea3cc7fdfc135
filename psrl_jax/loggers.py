"""Training curves for TensorBoard and Weights & Biases: observers that log every agent's evaluations
from the host (never inside jit). metrics.csv stays the record; these are views of it.

    python -m psrl_jax.train --env pendulum --seeds 4 --log tensorboard    # RUN/tensorboard/agent-NNN/
    tensorboard --logdir RUN/tensorboard

Per agent and evaluation, at its env steps: return, state_mse (and state_mse/<dimension>), epsilon
and the training losses; at the end, each agent's hyperparameters with its final return, AUC and
state MSE (TensorBoard's HParams view). W&B logs the same to one run, offline unless WANDB_MODE says
otherwise, in RUN/wandb/.
"""

from __future__ import annotations

import math
import os

import numpy as np

from psrl_jax.config import Config, ConfigError, to_dict
from psrl_jax.observers import Observer
from psrl_jax.outputs import agent_scores, dimension_key
from psrl_jax.run_folder import RunFolder

LOGGERS = {"tensorboard": ("tensorboardX", "psrl-jax[tensorboard]"), "wandb": ("wandb", "psrl-jax[wandb]")}


def _scalars(names: list[str], metrics: dict, j: int) -> dict[str, float]:
    """Agent j's evaluation as named scalars, the state's dimensions by `names` (NaN ones, as the MSE
    of a method without g, left out)."""
    out = {}
    for key, value in metrics.items():
        v = np.asarray(value[j, -1])
        if key == "env_steps":
            continue
        if key == "state_mse_dims":
            out.update({f"state_mse/{n}": float(x) for n, x in zip(names, v)})
        elif v.ndim == 0:
            out[key] = float(v)
    return {k: v for k, v in out.items() if math.isfinite(v)}


class _AgentLogger(Observer):
    """Turns the runner's group-wise reports into per-agent ones: log(agent index, env steps, scalars)."""

    def __init__(self, folder: RunFolder, config: Config, agents: list[dict]):
        self.folder, self.config, self.agents = folder, config, agents
        self._dimensions = [dimension_key(d) for d in config.make_env(pixels=False).state_names]
        self._offset, self._size = 0, None

    def on_group_start(self, group, agents, evals_done):
        self._size = self._size or len(agents)
        self._offset = group * self._size

    def on_eval(self, group, evals_done, metrics):
        for j in range(len(metrics["return"])):
            self.log(self._offset + j, int(metrics["env_steps"][j, -1]), _scalars(self._dimensions, metrics, j))

    def finals(self, result, i: int) -> dict[str, float]:
        """Agent i's outputs.agent_scores, the NaN ones left out."""
        return {k: v for k, v in agent_scores(result, i).items() if math.isfinite(v)}

    def log(self, agent: int, env_steps: int, scalars: dict[str, float]) -> None:
        raise NotImplementedError


class TensorBoardLogger(_AgentLogger):
    """An event file per agent in RUN/tensorboard/agent-NNN/ (tensorboardX)."""

    def __init__(self, folder, config, agents):
        super().__init__(folder, config, agents)
        from tensorboardX import SummaryWriter

        self._writer_class, self._writers = SummaryWriter, {}

    def _writer(self, agent: int):
        if agent not in self._writers:
            self._writers[agent] = self._writer_class(str(self.folder.tensorboard_dir / f"agent-{agent:03d}"))
        return self._writers[agent]

    def log(self, agent, env_steps, scalars):
        writer = self._writer(agent)
        for name, value in scalars.items():
            writer.add_scalar(name, value, env_steps)

    def on_checkpoint(self, group, evals_done, metrics):
        for writer in self._writers.values():
            writer.flush()

    def on_done(self, result):
        for i, agent in enumerate(result.agents):
            hparams = {"env": self.config.env, "method": self.config.method, "algo": self.config.algo, **agent}
            self._writer(i).add_hparams(hparams, {f"hparam/{k}": v for k, v in self.finals(result, i).items()},
                                        name="hparams")
        for writer in self._writers.values():
            writer.close()


class WandbLogger(_AgentLogger):
    """One W&B run for the whole run, a key per agent and metric (agent-NNN/return), against env steps."""

    def __init__(self, folder, config, agents):
        super().__init__(folder, config, agents)
        import wandb

        folder.wandb_dir.mkdir(parents=True, exist_ok=True)
        self.run = wandb.init(project=os.environ.get("WANDB_PROJECT", "psrl-jax"), name=folder.path.name,
                              dir=str(folder.wandb_dir), mode=os.environ.get("WANDB_MODE", "offline"),
                              config={**to_dict(config), "agents": agents})
        self.run.define_metric("env_steps")
        self.run.define_metric("*", step_metric="env_steps")

    def log(self, agent, env_steps, scalars):
        self.run.log({"env_steps": env_steps, **{f"agent-{agent:03d}/{k}": v for k, v in scalars.items()}})

    def on_done(self, result):
        for i in range(len(result.agents)):
            self.run.summary.update({f"agent-{i:03d}/{k}": v for k, v in self.finals(result, i).items()})
        self.run.finish()


def check_loggers(names: list[str]) -> None:
    """ConfigError for a logger that is not one, or whose library is not installed (naming the pip command)."""
    for name in names:
        if name not in LOGGERS:
            raise ConfigError(f"unknown --log {name!r}; valid: {', '.join(LOGGERS)}")
        module, extra = LOGGERS[name]
        try:
            __import__(module)
        except ImportError:
            raise ConfigError(f"--log {name} needs {module}: pip install '{extra}'") from None


def make_loggers(names: list[str], folder: RunFolder, config: Config, agents: list[dict]) -> list[Observer]:
    """The observers of `names` (check_loggers first)."""
    check_loggers(names)
    kinds = {"tensorboard": TensorBoardLogger, "wandb": WandbLogger}
    return [kinds[n](folder, config, agents) for n in dict.fromkeys(names)]

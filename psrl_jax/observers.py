"""What a run tells the code that started it: the observer interface, a progress bar, and the
result a run returns.

`runner.run_agents(config, agents, observer=...)` calls the observer on the host, between the calls
of the compiled program (never inside jit), in this order: for each group of agents
`on_group_start`, then `on_eval` after each of its evaluations and `on_checkpoint` after each
checkpoint; at the end `on_done`. Subclass `Observer` and override what you need:

    class PrintReturns(Observer):
        def on_eval(self, group, evals_done, metrics):
            print(evals_done, metrics["return"][:, -1])     # one return per agent of the group

    runner.run_agents(config, agents, observer=Observers([ProgressBar(config.num_evals), PrintReturns()]))
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from tqdm import tqdm


@dataclasses.dataclass
class RunResult:
    """What a run returns (and `Observer.on_done` receives)."""

    agents: list[dict]  # one per agent: seed and hyperparameters (agents.agent_grid)
    metrics: dict  # name -> np.ndarray [agents, num_evals, ...], every evaluation of every agent
    state: Any  # the final TrainState (leaves [agents, ...]) when the agents ran as one group, else None
    compile_s: float  # compiling (where compiled ahead: the time it took there)
    compiled_ahead: bool
    run_s: float  # training, without compiling and checkpointing
    checkpoint_s: float
    steps_run: int  # env steps this call ran, summed over agents (a resumed run: after the resume)
    groups: int
    group_size: int  # agents per group

    @property
    def env_steps_per_agent(self) -> int:
        return int(self.metrics["env_steps"][0, -1])

    @property
    def env_steps_per_s(self) -> float:
        """Env steps per second summed over agents, over the segments this call ran; NaN when it
        ran none (a finished run opened again)."""
        if self.steps_run == 0 or self.run_s <= 0:
            return float("nan")
        return self.steps_run / self.run_s


class Observer:
    """Receives a run's progress; every method does nothing unless overridden."""

    def on_group_start(self, group: int, agents: list[dict], evals_done: int) -> None:
        """Before group `group` (its `agents`) trains; evals_done > 0 where it resumes a checkpoint."""

    def on_eval(self, group: int, evals_done: int, metrics: dict) -> None:
        """After an evaluation: metrics name -> np.ndarray [the group's agents, 1, ...]."""

    def on_checkpoint(self, group: int, evals_done: int, metrics: list[dict]) -> None:
        """After a checkpoint: metrics so far, one dict per group begun (name -> [its agents, its
        evaluations so far, ...]). An OSError raised here stops the run, keeping the checkpoint."""

    def on_done(self, result: RunResult) -> None:
        """After the last group's last evaluation."""


class Observers(Observer):
    """Several observers, called in turn."""

    def __init__(self, observers):
        self.observers = [o for o in observers if o is not None]

    def on_group_start(self, group, agents, evals_done):
        for o in self.observers:
            o.on_group_start(group, agents, evals_done)

    def on_eval(self, group, evals_done, metrics):
        for o in self.observers:
            o.on_eval(group, evals_done, metrics)

    def on_checkpoint(self, group, evals_done, metrics):
        for o in self.observers:
            o.on_checkpoint(group, evals_done, metrics)

    def on_done(self, result):
        for o in self.observers:
            o.on_done(result)


class ProgressBar(Observer):
    """A progress bar over a group's evaluations: env steps and the agents' mean, min and max
    evaluation return."""

    def __init__(self, num_evals: int, enabled: bool = True):
        self.num_evals = num_evals
        self.enabled = enabled
        self.bar = None

    def on_group_start(self, group, agents, evals_done):
        if self.bar is None:
            self.bar = tqdm(total=self.num_evals, unit="eval", disable=not self.enabled, dynamic_ncols=True)
        self.bar.reset(self.num_evals)
        self.bar.set_description(f"group {group}" if group else None)
        self.bar.update(evals_done)

    def on_eval(self, group, evals_done, metrics):
        returns = metrics["return"][:, -1]
        self.bar.set_postfix_str(f"steps {int(metrics['env_steps'][0, -1]):,}  return {np.mean(returns):.1f} "
                                 f"(min {np.min(returns):.1f}, max {np.max(returns):.1f})")
        self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def on_done(self, result):
        self.close()

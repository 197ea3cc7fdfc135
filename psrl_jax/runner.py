"""Run a grid of agents on the device: memory chunks, checkpoints, resume, and guards.

`execute(config, agents, out)` trains every agent of `agents` (dicts of k, beta, seed) with
the config's algorithm. Agents run vmapped, in groups small enough for the device's memory
(or `chunk` at a time); each group runs one evaluation segment per call of one compiled
program, so that between segments the run can be checkpointed (every `checkpoint_every`
evaluations, at the end, and at once on SIGINT / SIGTERM), checked for non-finite values,
and resumed later with exactly the results of an uninterrupted run.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax import checkpoint, ddqn, ppo
from psrl_jax.config import Config, HParams

TRAINERS = {"ddqn": ddqn, "ppo": ppo}
MEMORY_FRACTION = 0.7  # of the device's memory that agents' states may fill; the rest is working space


class Interrupted(Exception):
    """A signal stopped the run after a checkpoint; resume it from `folder`."""

    def __init__(self, folder, evals_done: int):
        super().__init__(f"interrupted after {evals_done} evaluation(s); checkpoint in {folder}")
        self.folder, self.evals_done = folder, evals_done


class NonFinite(Exception):
    """A loss or a parameter became NaN or infinite."""


class MemoryTooSmall(Exception):
    """Not even one agent fits in the device's memory."""


class _StopOnSignal:
    """While active, the first SIGINT / SIGTERM only sets `requested` (a second SIGINT aborts)."""

    def __enter__(self):
        self.requested = None
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def _handle(self, signum, frame):
        if self.requested is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def device_memory_bytes() -> int:
    """Memory of the first device: its allocator's limit, or the host's RAM for the CPU."""
    stats = jax.devices()[0].memory_stats() or {}
    if "bytes_limit" in stats:
        return int(stats["bytes_limit"])
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def agent_bytes(config: Config, trainer) -> int:
    """Estimated device memory of one agent: its TrainState (replay buffer, env states,
    parameters, optimiser state), plus for PPO the rollout it collects in each update."""
    hp = HParams.from_config(config)
    state = jax.eval_shape(trainer.init, jax.random.key(0), hp)
    total = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state))
    if config.algo == "ppo":
        obs = state.obs  # [num_envs, ...]: one step of observations
        total += config.rollout_len * obs.size * obs.dtype.itemsize * 2  # rollout and its shuffled copy
    return int(total)


def plan_chunks(config: Config, trainer, num_agents: int, chunk: int | None) -> int:
    """Agents per vmapped group: `chunk` if given, else as many as fit in MEMORY_FRACTION."""
    if chunk is not None:
        return max(1, min(chunk, num_agents))
    per_agent = agent_bytes(config, trainer)
    budget = MEMORY_FRACTION * device_memory_bytes()
    fit = int(budget // per_agent)
    if fit < 1:
        raise MemoryTooSmall(
            f"one agent needs about {per_agent / 2**30:.2f} GiB of device memory (replay buffer, rollouts, "
            f"parameters) and {budget / 2**30:.2f} GiB is available; lower buffer_size, num_envs, "
            "rollout_len or image_size")
    return min(fit, num_agents)


def _stack(items):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *items)


def _concat_evals(parts: list[dict]) -> dict:
    """Metrics of consecutive evaluation segments, joined along the evaluation axis (1)."""
    return {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}


def _agent_label(agent) -> str:
    return f"seed {agent['seed']}, k={agent['k']}, beta={agent['beta']:g}"


def execute(config: Config, agents: list[dict], out: str | Path | None = None, progress=None,
            chunk: int | None = None, checkpoint_every: int | None = None) -> dict:
    """Train `agents`; -> dict(agents, metrics name -> np.ndarray [agents, num_evals, ...],
    state (the final TrainState when one group ran), compile_s, run_s (training time, without
    compiling and checkpointing), checkpoint_s, groups, chunk).

    With `out`, checkpoints go to out/checkpoint/group-NNN/ and a rerun with the same `out`
    resumes from them. progress(i, metrics) is forwarded to the in-scan callback; its method
    `start(group, num_agents, evals_done)` is called, if it has one, before each group.
    """
    trainer = TRAINERS[config.algo].make_train(config, progress)
    every = checkpoint_every or config.checkpoint_every
    size = plan_chunks(config, trainer, len(agents), chunk)
    groups = [agents[i: i + size] for i in range(0, len(agents), size)]
    init = jax.jit(jax.vmap(trainer.init))
    run = jax.jit(jax.vmap(trainer.run, in_axes=(0, 0, None, None)), static_argnums=3, donate_argnums=0)
    compiled = None
    finite = jax.jit(jax.vmap(lambda p: jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(p)]))))
    compile_s, run_s, checkpoint_s, results, state = 0.0, 0.0, 0.0, [], None
    with _StopOnSignal() as stop:
        for g, group in enumerate(groups):
            padded = group + [group[-1]] * (size - len(group))  # one compiled program for every group
            hparams = _stack([HParams.from_config(config, k=a["k"], beta=a["beta"]) for a in padded])
            keys = jnp.stack([jax.random.key(a["seed"]) for a in padded])
            folder = Path(out) / "checkpoint" / f"group-{g:03d}" if out is not None else None
            like = jax.eval_shape(init, keys, hparams)
            restored = checkpoint.load_progress(folder, like) if folder is not None else None
            state, metrics, done = restored if restored else (init(keys, hparams), {}, 0)
            if compiled is None:  # one evaluation segment, the program every call runs
                t0 = time.perf_counter()
                compiled = run.lower(state, hparams, jnp.int32(0), 1).compile()
                compile_s = time.perf_counter() - t0
            if hasattr(progress, "start"):
                progress.start(g, len(padded), done)
            collected = [metrics] if metrics else []
            t0 = time.perf_counter()
            for i in range(done, config.num_evals):
                state, m = compiled(state, hparams, jnp.int32(i))
                m = jax.device_get(m)
                bad = ~np.asarray(finite(state.params))
                for name, v in m.items():
                    if name.startswith("train_") and name != "train_return":
                        bad |= ~np.isfinite(v.reshape(len(padded), -1)).all(axis=1)
                if bad.any():
                    first = int(np.argmax(bad))
                    raise NonFinite(
                        f"non-finite loss or parameters for agent {_agent_label(padded[first])} in evaluation "
                        f"segment {i} (updates {i * trainer.updates_per_eval} to {(i + 1) * trainer.updates_per_eval})"
                        + (f"; the last good checkpoint is in {folder}"
                           if folder is not None and (folder / "progress.json").exists() else ""))
                collected.append(m)
                done = i + 1
                if folder is not None and (done % every == 0 or done == config.num_evals or stop.requested):
                    t_save = time.perf_counter()
                    collected = [_concat_evals(collected)]
                    checkpoint.save_progress(folder, state, collected[0], done)
                    checkpoint_s += time.perf_counter() - t_save
                if stop.requested:
                    raise Interrupted(folder, done)
            run_s += time.perf_counter() - t0
            results.append({k: v[: len(group)] for k, v in _concat_evals(collected).items()})
    metrics = {k: np.concatenate([r[k] for r in results]) for k in results[0]}
    return {"agents": agents, "metrics": metrics, "state": state if len(groups) == 1 else None,
            "compile_s": compile_s, "run_s": run_s - checkpoint_s, "checkpoint_s": checkpoint_s,
            "groups": len(groups), "chunk": size}


def steps_per_second(result) -> float:
    steps = int(result["metrics"]["env_steps"][0, -1])
    return steps * len(result["agents"]) / max(result["run_s"], 1e-9)


"""Run a grid of agents on the device: groups that fit its memory, checkpoints, resume, and guards.

    result = run_agents(config, agent_grid(config, {"k": [0, 1]}, seeds=4), out="runs/cartpole")
    result.metrics["return"]          # f32[8, num_evals]: every evaluation of every agent

Agents run vmapped (and sharded over the devices: programs.py), in groups small enough for the
device's memory (or `chunk` at a time); each group runs one evaluation segment per call of one
compiled program, so that between segments the run can be checkpointed (every `checkpoint_every`
evaluations, at the end, and at once on SIGINT / SIGTERM), checked for non-finite values, reported
to an observer, and resumed later with exactly the results of an uninterrupted run.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import time
from pathlib import Path

import jax
import numpy as np

from psrl_jax import checkpoint, memory, programs as compiled
from psrl_jax.agents import agent_label
from psrl_jax.config import Config
from psrl_jax.errors import CheckpointFailed, Interrupted, MemoryTooSmall, NonFinite
from psrl_jax.observers import Observer, Observers, RunResult
from psrl_jax.outputs import RunFolderWriter
from psrl_jax.run_folder import RunFolder
from psrl_jax.trainers import make_trainer


class _StopOnSignal:
    """While active, the first SIGINT / SIGTERM only sets `requested` and says so on stderr (a second
    SIGINT aborts, skipping the checkpoint; the segment's computation still runs to its end, since
    XLA cannot cancel it)."""

    def __enter__(self):
        self.requested = None
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def _handle(self, signum, frame):
        if self.requested is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name
        again = " (Ctrl-C again to skip the checkpoint)" if signum == signal.SIGINT else ""
        # os.write, not print: the handler may run while the main thread is inside a write to stderr
        os.write(2, f"\n{self.requested}: stopping after the evaluation segment that is running, with a "
                    f"checkpoint{again}\n".encode())

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def run_agents(config: Config, agents: list[dict], out: str | Path | RunFolder | None = None,
               observer: Observer | None = None, chunk: int | None = None,
               programs: compiled.Programs | None = None, checkpoint_every: int | None = None) -> RunResult:
    """Train `agents` (dicts of seed and hyperparameters: agents.agent_grid) with `config`'s algorithm.

    out: a run folder; a new one gets the run's spec first (RunFolder.write_spec: what a resume
    needs), its checkpoints go to checkpoint/group-NNN/, and a rerun with the same `out` resumes from
    them; its metrics.csv, curves.png and summary.json are written as the run goes
    (outputs.RunFolderWriter). Without `out`, nothing is written. observer: told of the run on the
    host (observers.Observer).
    programs: `programs.compile_for(config, agents, out, chunk)`, compiled earlier; used while the
    groups are of its size (compile_s is then the time it took there).
    While it runs, the folder is locked (RunFolder.lock): another process that trains into it gets
    errors.FolderInUse. Every checkpoint of the folder is checked before anything trains
    (errors.BrokenFile for one that is damaged or disagrees with the run).
    The group size is planned from an estimate; when XLA finds a group too big for the device after
    all (its compiled program holds more than the state), groups of half the size are tried, as long
    as no checkpoint has fixed the plan and `chunk` was not given. The programs hold no host
    callback, so JAX's persistent cache can keep them.
    """
    folder = out if isinstance(out, RunFolder) or out is None else RunFolder(out)
    with folder.lock() if folder is not None else contextlib.nullcontext():  # one process trains into a folder
        return _run_agents(config, agents, folder, observer, chunk, programs, checkpoint_every)


def _run_agents(config: Config, agents: list[dict], folder: RunFolder | None, observer: Observer | None,
                chunk: int | None, programs: compiled.Programs | None, checkpoint_every: int | None) -> RunResult:
    """run_agents, once the folder is locked."""
    if folder is not None:
        if not folder.holds_run():
            folder.write_spec(config, agents, chunk)
        observer = Observers([observer, RunFolderWriter(folder, config, agents)])
    trainer = programs.trainer if programs is not None else make_trainer(config)
    size = memory.group_size(config, trainer, len(agents), chunk, folder)
    while True:
        if folder is not None:
            folder.write_plan(size)
        try:
            ahead = programs if programs is not None and programs.size == size else None
            run = _GroupRun(config, trainer, size, folder, observer or Observer(), checkpoint_every, ahead)
            return run.all(agents)
        except jax.errors.JaxRuntimeError as e:
            if not _out_of_memory(e):
                raise
            size = _smaller_groups(e, size, chunk, folder)


def _out_of_memory(error) -> bool:
    """Whether an XLA error (or a line of one) is an allocation that failed, at compile time (the
    autotuner's trials too) or at run time."""
    return "RESOURCE_EXHAUSTED" in str(error) or "Out of memory" in str(error)


def _smaller_groups(error, size: int, chunk, folder: RunFolder | None) -> int:
    """Half the group size after XLA ran out of memory, or MemoryTooSmall where the size is fixed."""
    smaller = memory.round_up(max(size // 2, 1), jax.device_count())
    reason = next((line.strip() for line in str(error).splitlines() if _out_of_memory(line)), "")[:200]
    checkpointed = folder is not None and folder.has_checkpoint()
    if chunk is not None or checkpointed or smaller >= size:
        advice = ("give a smaller --chunk" if chunk is not None else
                  f"its checkpoints fix groups of {size}: resume on a device with more memory" if checkpointed
                  else "lower buffer_size, num_envs, rollout_len or image_size")
        raise MemoryTooSmall(f"groups of {size} agents do not fit in the device's memory ({reason}); "
                             f"{advice}") from None
    print(f"groups of {size} agents do not fit in the device's memory; trying groups of {smaller}",
          file=sys.stderr, flush=True)
    return smaller


def _concat_evals(parts: list[dict]) -> dict:
    """Metrics of consecutive evaluation segments, joined along the evaluation axis (1)."""
    return {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}


class _GroupRun:
    """One attempt at a run with groups of `size` agents. The programs are compiled when a group
    first needs them (a finished run opened again compiles nothing), unless given."""

    def __init__(self, config: Config, trainer, size: int, folder: RunFolder | None, observer: Observer,
                 checkpoint_every: int | None, programs: compiled.Programs | None):
        self.config, self.trainer, self.size, self.folder, self.observer = config, trainer, size, folder, observer
        self.every = checkpoint_every or config.checkpoint_every
        self.programs, self.compiled_ahead = programs, programs is not None
        self.mesh = compiled.agent_mesh()
        self.run_s = self.checkpoint_s = 0.0
        self.steps_run = 0

    def all(self, agents: list[dict]) -> RunResult:
        groups = [agents[i: i + self.size] for i in range(0, len(agents), self.size)]
        if self.folder is not None:  # a broken checkpoint of any group stops the run before one trains
            for g in range(len(groups)):
                self.folder.group(g).latest(self.size, self.config.num_evals)
        like = compiled.state_shapes(self.config, self.trainer, self.size, self.mesh)
        done_groups, state = [], None
        with _StopOnSignal() as stop:
            for g, group in enumerate(groups):
                state = None  # frees the last group's buffers before this one's are made: one group in memory
                gc.collect()  # a checkpointed state is freed only so: orbax's save leaves it in reference cycles
                state, metrics = self._group(g, group, like, done_groups, stop)
                done_groups.append(metrics)
        result = RunResult(
            agents=agents, metrics={k: np.concatenate([r[k] for r in done_groups]) for k in done_groups[0]},
            state=state if len(groups) == 1 else None,
            compile_s=self.programs.compile_s if self.programs is not None else 0.0,
            compiled_ahead=self.compiled_ahead, run_s=self.run_s - self.checkpoint_s, checkpoint_s=self.checkpoint_s,
            steps_run=self.steps_run, groups=len(groups), group_size=self.size)
        self.observer.on_done(result)
        return result

    def _group(self, g: int, group: list[dict], like, done_groups: list[dict], stop):
        """Train group `g` from its latest checkpoint (or from the start) to its last evaluation
        -> (its final state, its metrics name -> [its agents, num_evals, ...])."""
        config, n = self.config, len(group)
        padded = group + [group[-1]] * (self.size - n)  # one compiled program for every group
        keys, hparams = compiled.group_inputs(config, padded, self.mesh)
        saves = self.folder.group(g) if self.folder is not None else None
        restored = saves.load(like, config.num_evals) if saves is not None else None
        state, metrics, start = restored if restored else (None, {}, 0)
        if restored:
            saves.remove_others(start)  # what a kill left beside the checkpoint
        if self.programs is None and start < config.num_evals:
            self.programs = compiled.compile_programs(config, self.trainer, self.size, keep=True)
        if restored is None:
            state = self.programs.prefill(self.programs.fresh(keys, hparams), hparams)  # two programs: loop.Trainer
        self.observer.on_group_start(g, group, start)
        collected = [metrics] if metrics else []
        t0 = time.perf_counter()
        for i in range(start, config.num_evals):
            state, m = self.programs.run(state, hparams, compiled.eval_index(i, self.mesh))
            m = compiled.fetch(m)
            self._check_finite(state, m, padded, i, saves)
            collected.append(m)
            self.observer.on_eval(g, i + 1, {k: v[:n] for k, v in m.items()})
            if saves is not None and ((i + 1) % self.every == 0 or i + 1 == config.num_evals or stop.requested):
                collected = [_concat_evals(collected)]
                self._save(saves, g, state, collected[0], i + 1, [*done_groups, {k: v[:n] for k, v in collected[0].items()}])
            if stop.requested:
                raise Interrupted(saves.path if saves is not None else None, i + 1)
        self.run_s += time.perf_counter() - t0
        metrics = {k: v[:n] for k, v in _concat_evals(collected).items()}
        steps = metrics["env_steps"].astype(np.int64)
        self.steps_run += int(steps[:, -1].sum() - (steps[:, start - 1].sum() if start else 0))
        return state, metrics

    def _check_finite(self, state, metrics: dict, agents: list[dict], i: int, saves) -> None:
        """NonFinite naming the first agent whose parameters or training losses are not finite."""
        bad = ~np.asarray(compiled.fetch(self.programs.all_finite(state.params)))
        for name, v in metrics.items():
            if name.startswith("train_") and name != "train_return":
                bad |= ~np.isfinite(v.reshape(len(agents), -1)).all(axis=1)
        if bad.any():
            worst = agents[int(np.argmax(bad))]
            per = self.trainer.updates_per_eval
            kept = f"; the last good checkpoint is in {saves.path}" if saves is not None and saves.exists() else ""
            raise NonFinite(f"non-finite loss or parameters for agent {agent_label(worst)} in evaluation "
                            f"segment {i} (updates {i * per} to {(i + 1) * per}){kept}")

    def _save(self, saves, g: int, state, metrics: dict, evals_done: int, so_far: list[dict]) -> None:
        """Checkpoint group g, then tell the observer (which writes the readable files)."""
        t0 = time.perf_counter()
        out = self.folder.path
        try:
            saves.save(state, metrics, evals_done)
        except checkpoint.WriteFailed as e:
            kept = (f"the last good checkpoint is in {saves.path}, and --resume {out} continues from it"
                    if saves.exists() else "no checkpoint of this group was written")
            raise CheckpointFailed(f"{e}; {kept}; free up to {memory.tree_bytes(state) / 2**30:.2f} GiB there "
                                   "(one checkpoint of this group) or write elsewhere with --out") from None
        try:
            self.observer.on_checkpoint(g, evals_done, so_far)
        except OSError as e:  # the checkpoint is written: only what the observer writes failed
            raise CheckpointFailed(f"could not write the metrics so far ({e}); the checkpoint is in "
                                   f"{saves.path}, and --resume {out} continues from it") from None
        self.checkpoint_s += time.perf_counter() - t0

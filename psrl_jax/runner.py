"""Run a grid of agents on the device: memory chunks, checkpoints, resume, and guards.

`execute(config, agents, out)` trains every agent of `agents` (dicts of seed and hyperparameters) with
the config's algorithm. Agents run vmapped, in groups small enough for the device's memory
(or `chunk` at a time); each group runs one evaluation segment per call of one compiled
program, so that between segments the run can be checkpointed (every `checkpoint_every`
evaluations, at the end, and at once on SIGINT / SIGTERM), checked for non-finite values,
and resumed later with exactly the results of an uninterrupted run.

The agents of a group are sharded over every device (`jax.devices()`, all hosts' under
`jax.distributed`) on a 1-D mesh with `shard_map`: each device trains its own agents for
the whole segment, with no communication, and only the metrics come back. One device is
the same code with a mesh of one.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.experimental.compilation_cache import compilation_cache
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from psrl_jax import checkpoint, ddqn, ppo
from psrl_jax.config import Config, HParams

TRAINERS = {"ddqn": ddqn, "ppo": ppo}
MEMORY_FRACTION = 0.7  # of the device's memory that agents' states may fill; the rest is working space


class Interrupted(Exception):
    """A signal stopped the run after a checkpoint; resume it from `folder`."""

    def __init__(self, folder, evals_done: int):
        super().__init__(f"interrupted after {evals_done} evaluation(s); checkpoint in {folder}")
        self.folder, self.evals_done = folder, evals_done


class RunFailed(Exception):
    """A run that cannot go on; the message says why and what to change."""


class NonFinite(RunFailed):
    """A loss or a parameter became NaN or infinite."""


class MemoryTooSmall(RunFailed):
    """The agents do not fit in the device's memory: not even one, or not in the groups that
    `chunk` or existing checkpoints fix."""


class CheckpointFailed(RunFailed):
    """A checkpoint could not be written; the run stops, keeping the last one that was."""


class PlanMismatch(RunFailed):
    """A resumed run's checkpoints were made with groups this machine cannot run."""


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


@contextlib.contextmanager
def keep_compiled(folder: str | Path):
    """While active, compiled programs are kept in `folder` (JAX's persistent compilation
    cache), so that a rerun on the same machine and jax, resuming an interrupted run, loads
    them instead of compiling again (on a GPU compiling a grid's cells takes minutes). A cache
    the user chose (JAX_COMPILATION_CACHE_DIR, jax.config) wins and is left as it is."""
    if jax.config.jax_compilation_cache_dir:
        yield
        return
    compilation_cache.set_cache_dir(str(folder))
    compilation_cache.reset_cache()  # the cache is set up at the first compile: again, with the folder
    try:
        yield
    finally:
        jax.config.update("jax_compilation_cache_dir", None)
        compilation_cache.reset_cache()


def device_memory_bytes() -> int:
    """Memory of the first device: its allocator's limit, or the host's RAM for the CPU."""
    stats = jax.local_devices()[0].memory_stats() or {}
    if "bytes_limit" in stats:
        return int(stats["bytes_limit"])
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _tree_bytes(tree) -> int:
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree))


def agent_bytes(config: Config, trainer) -> int:
    """Estimated device memory of one agent: its TrainState (replay buffer, env states,
    parameters, optimiser state), plus for PPO the rollout it collects in each update."""
    hp = HParams.from_config(config)
    state = jax.eval_shape(trainer.init, jax.random.key(0), hp)
    total = _tree_bytes(state)
    if config.algo == "ppo":
        obs = state.obs  # [num_envs, ...]: one step of observations
        total += config.rollout_len * obs.size * obs.dtype.itemsize * 2  # rollout and its shuffled copy
    return int(total)


def plan_chunks(config: Config, trainer, num_agents: int, chunk: int | None) -> int:
    """Agents per vmapped group: `chunk` if given, else as many as fit in MEMORY_FRACTION of
    every device's memory; rounded up to a multiple of the device count (padding agents fill
    the last group)."""
    devices = jax.device_count()
    if chunk is not None:
        return _round_up(max(1, min(chunk, num_agents)), devices)
    per_agent = agent_bytes(config, trainer)
    budget = MEMORY_FRACTION * device_memory_bytes()
    fit = int(budget // per_agent)
    if fit < 1:
        raise MemoryTooSmall(
            f"one agent needs about {per_agent / 2**30:.2f} GiB of device memory (replay buffer, rollouts, "
            f"parameters) and {budget / 2**30:.2f} GiB is available; lower buffer_size, num_envs, "
            "rollout_len or image_size")
    per_device = min(fit, -(-num_agents // devices))
    return per_device * devices


def _round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def agent_mesh() -> Mesh:
    """A 1-D mesh "agents" over every device of every process."""
    return Mesh(np.array(jax.devices()), ("agents",))


def _put(tree, mesh: Mesh):
    """Host values, the same in every process, -> global arrays split over the mesh's agents axis."""
    sharding = NamedSharding(mesh, P("agents"))
    return jax.tree.map(lambda x: jax.make_array_from_callback(x.shape, sharding, lambda i: x[i]), tree)


def _like(tree, mesh: Mesh):
    """Shapes of a group's state, laid out over the mesh as `init` makes it (for restoring)."""
    sharding = NamedSharding(mesh, P("agents"))
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), tree)


def _fetch(tree):
    """Global arrays -> numpy on every process."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    return multihost_utils.process_allgather(tree, tiled=True)


def _stack(items):
    return jax.tree.map(lambda *xs: np.stack(xs), *items)


def _concat_evals(parts: list[dict]) -> dict:
    """Metrics of consecutive evaluation segments, joined along the evaluation axis (1)."""
    return {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}


def _agent_label(agent) -> str:
    return ", ".join([f"seed {agent['seed']}"] + [f"{n}={v:g}" for n, v in agent.items() if n != "seed"])


def agent_hparams(config: Config, agent: dict) -> HParams:
    """An agent's traced hyperparameters: the config's, with the agent's own values."""
    return HParams.from_config(config, **{n: v for n, v in agent.items() if n != "seed"})


def group_inputs(config: Config, agents: list[dict], mesh: Mesh):
    """A group's PRNG keys (one per agent, from its seed) and stacked hparams, split over the mesh:
    the arguments of `Programs.fresh`."""
    hparams = _put(_stack([agent_hparams(config, a) for a in agents]), mesh)
    keys = jax.random.wrap_key_data(_put(np.stack([jax.random.key_data(jax.random.key(a["seed"]))
                                                   for a in agents]), mesh))
    return keys, hparams


def eval_index(i: int, mesh: Mesh):
    """Evaluation i's index, replicated on every device: `Programs.run`'s `start`."""
    return jax.make_array_from_callback((), NamedSharding(mesh, P()), lambda _: np.int32(i))


def _group_size(config: Config, trainer, num_agents: int, chunk, out) -> int:
    """The agents per group: planned on the first run and kept in out/checkpoint/plan.json (by
    `execute`), so that a resume (perhaps on a device with other memory) finds the groups its
    checkpoints hold."""
    plan = Path(out) / "checkpoint" / "plan.json" if out is not None else None
    if plan is not None and plan.is_file():
        size = json.loads(plan.read_text())["agents_per_group"]
        if size % jax.device_count():
            raise PlanMismatch(f"{out} was checkpointed in groups of {size} agents, which do not split over "
                               f"{jax.device_count()} devices; resume it on {size} devices or a divisor of {size}")
        return size
    return plan_chunks(config, trainer, num_agents, chunk)


def _write_plan(out, size: int) -> None:
    if out is not None and jax.process_index() == 0:
        plan = Path(out) / "checkpoint" / "plan.json"
        plan.parent.mkdir(parents=True, exist_ok=True)
        plan.write_text(json.dumps({"agents_per_group": size}))


class Programs(NamedTuple):
    """A run's programs, compiled for groups of `size` agents (see `compile_programs`)."""

    trainer: Any  # loop.Trainer
    size: int
    fresh: Any  # jax.stages.Compiled: (keys, hparams) -> TrainState
    prefill: Any  # (TrainState, hparams) -> TrainState, the state donated
    run: Any  # (TrainState, hparams, start) -> (TrainState, metrics of one evaluation segment)
    compile_s: float


def _sharded(fn, mesh: Mesh, in_specs):
    """fn over the agents axis of the mesh: every device runs its own agents (no collectives, so
    no VMA checks)."""
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=P("agents"), check_vma=False)


def _jitted(trainer, mesh: Mesh):
    """fresh, prefill and one evaluation segment of `trainer`, vmapped over agents, sharded, jitted."""
    agents = P("agents")
    fresh = jax.jit(_sharded(jax.vmap(trainer.fresh), mesh, (agents, agents)))
    prefill = jax.jit(_sharded(jax.vmap(trainer.prefill), mesh, (agents, agents)), donate_argnums=0)
    segment = jax.vmap(lambda state, hp, start: trainer.run(state, hp, start, 1), in_axes=(0, 0, None))
    run = jax.jit(_sharded(segment, mesh, (agents, agents, P())), donate_argnums=0)
    return fresh, prefill, run


def _group_inputs(config: Config, size: int, mesh: Mesh):
    """Shapes of a group's PRNG keys and hparams, laid out as `_execute_groups` puts them."""
    sharding = NamedSharding(mesh, P("agents"))
    hparams = jax.tree.map(lambda x: jax.ShapeDtypeStruct((size, *x.shape), x.dtype, sharding=sharding),
                           HParams.from_config(config))
    return jax.ShapeDtypeStruct((size,), jax.random.key(0).dtype, sharding=sharding), hparams


def _state_like(config: Config, trainer, size: int, mesh: Mesh):
    """Shapes of a group's TrainState, laid out as `init` makes it (prefill keeps fresh's shapes)."""
    return _like(jax.eval_shape(jax.vmap(trainer.fresh), *_group_inputs(config, size, mesh)), mesh)


def compiler_options(config: Config) -> dict | None:
    """XLA's options for every program of a run of `config` (jax.jit's `compiler_options`). Without
    deterministic kernels a GPU may pick other kernels, and sum in another order, in each process."""
    return {"xla_gpu_deterministic_ops": True} if config.deterministic else None


def compile_programs(config: Config, trainer, size: int) -> Programs:
    """Compile `trainer`'s programs for groups of `size` agents from shapes alone: nothing runs
    and no state is allocated, so this can run (in another thread) while another run trains."""
    t0 = time.perf_counter()
    mesh = agent_mesh()
    fresh, prefill, run = _jitted(trainer, mesh)
    keys, hparams = _group_inputs(config, size, mesh)
    state = _state_like(config, trainer, size, mesh)
    start = jax.ShapeDtypeStruct((), jnp.int32, sharding=NamedSharding(mesh, P()))
    options = compiler_options(config)
    programs = (fresh.lower(keys, hparams).compile(options), prefill.lower(state, hparams).compile(options),
                run.lower(state, hparams, start).compile(options))
    return Programs(trainer, size, *programs, time.perf_counter() - t0)


def prepare(config: Config, agents: list[dict], out=None, chunk=None) -> Programs:
    """The programs `execute` with the same arguments would compile, compiled now; give them to
    it as `programs` (the reproduction harness compiles the next cell while one trains)."""
    trainer = TRAINERS[config.algo].make_train(config)
    return compile_programs(config, trainer, _group_size(config, trainer, len(agents), chunk, out))


def execute(config: Config, agents: list[dict], out: str | Path | None = None, progress=None,
            chunk: int | None = None, checkpoint_every: int | None = None, programs: Programs | None = None,
            saved=None) -> dict:
    """Train `agents`; -> dict(agents, metrics name -> np.ndarray [agents, num_evals, ...],
    state (the final TrainState when one group ran), compile_s, run_s (training time, without
    compiling and checkpointing), checkpoint_s, steps_run (env steps this call ran, summed over agents),
    groups, chunk, compiled_ahead).

    programs: `prepare(config, agents, out, chunk)` with the same arguments, compiled
    earlier; used while the groups are of its size (compile_s is then the time it took there).
    With `out`, checkpoints go to out/checkpoint/group-NNN/ and a rerun with the same `out`
    resumes from them. progress, if given, is told of the run on the host, between the program's
    calls: progress.start(group, evals_done) before each group and progress.update(metrics)
    after each of its evaluations (metrics [agents, 1, ...] of the group's agents). saved, if
    given, is called after each checkpoint with the metrics so far, one dict per group begun
    (name -> [the group's agents, its evaluations so far, ...]). The programs
    hold no host callback, so JAX's persistent cache can keep them (keep_compiled).
    The group size is planned from an estimate; when XLA finds a group too big for the device
    after all (its compiled program holds more than the state), groups of half the size are
    tried, as long as no checkpoint has fixed the plan and `chunk` was not given.
    """
    trainer = programs.trainer if programs is not None else TRAINERS[config.algo].make_train(config)
    size = _group_size(config, trainer, len(agents), chunk, out)
    _write_plan(out, size)
    while True:
        try:
            ahead = programs if programs is not None and programs.size == size else None
            return _execute_groups(config, trainer, agents, size, out, progress, checkpoint_every, ahead, saved)
        except jax.errors.JaxRuntimeError as e:
            if not _out_of_memory(e):
                raise
            smaller = _round_up(max(size // 2, 1), jax.device_count())
            reason = next((line.strip() for line in str(e).splitlines() if _out_of_memory(line)), "")[:200]
            checkpointed = out is not None and any(Path(out).glob("checkpoint/group-*/progress.json"))
            if chunk is not None or checkpointed or smaller >= size:
                advice = ("give a smaller --chunk" if chunk is not None else
                          f"its checkpoints fix groups of {size}: resume on a device with more memory" if checkpointed
                          else "lower buffer_size, num_envs, rollout_len or image_size")
                raise MemoryTooSmall(f"groups of {size} agents do not fit in the device's memory ({reason}); "
                                     f"{advice}") from None
            print(f"groups of {size} agents do not fit in the device's memory; trying groups of {smaller}",
                  file=sys.stderr, flush=True)
            size = smaller
            _write_plan(out, size)


def _out_of_memory(error) -> bool:
    """Whether an XLA error (or a line of one) is an allocation that failed, at compile time (the
    autotuner's trials too) or at run time."""
    return "RESOURCE_EXHAUSTED" in str(error) or "Out of memory" in str(error)


def _execute_groups(config: Config, trainer, agents: list[dict], size: int, out, progress, checkpoint_every,
                    programs: Programs | None = None, saved=None) -> dict:
    """`execute` with groups of `size` agents; the programs are compiled when a group first needs
    them (a finished run opened again compiles nothing), unless `programs` holds them."""
    every = checkpoint_every or config.checkpoint_every
    groups = [agents[i: i + size] for i in range(0, len(agents), size)]
    mesh = agent_mesh()
    compiled_ahead = programs is not None

    like = _state_like(config, trainer, size, mesh)
    all_finite = jax.vmap(lambda p: jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(p)])))
    finite = jax.jit(_sharded(all_finite, mesh, P("agents")))
    run_s, checkpoint_s, steps_run, results, state = 0.0, 0.0, 0, [], None
    with _StopOnSignal() as stop:
        for g, group in enumerate(groups):
            padded = group + [group[-1]] * (size - len(group))  # one compiled program for every group
            keys, hparams = group_inputs(config, padded, mesh)
            folder = Path(out) / "checkpoint" / f"group-{g:03d}" if out is not None else None
            state = None  # frees the last group's buffers before this one's are made: one group in memory at a time
            restored = checkpoint.load_progress(folder, like) if folder is not None else None
            state, metrics, done = restored if restored else (None, {}, 0)
            if programs is None and done < config.num_evals:
                programs = compile_programs(config, trainer, size)
            if restored is None:
                state = programs.prefill(programs.fresh(keys, hparams), hparams)  # two programs: see Trainer
            if progress is not None:
                progress.start(g, done)
            collected = [metrics] if metrics else []
            first = done
            t0 = time.perf_counter()
            for i in range(done, config.num_evals):
                state, m = programs.run(state, hparams, eval_index(i, mesh))
                m = _fetch(m)
                bad = ~np.asarray(_fetch(finite(state.params)))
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
                if progress is not None:
                    progress.update({k: v[: len(group)] for k, v in m.items()})
                done = i + 1
                if folder is not None and (done % every == 0 or done == config.num_evals or stop.requested):
                    t_save = time.perf_counter()
                    collected = [_concat_evals(collected)]
                    try:
                        checkpoint.save_progress(folder, state, collected[0], done)
                    except checkpoint.WriteFailed as e:
                        kept = (f"the last good checkpoint is in {folder}, and --resume {out} continues from it"
                                if (folder / "progress.json").exists() else "no checkpoint of this group was written")
                        raise CheckpointFailed(f"{e}; {kept}; free up to {_tree_bytes(state) / 2**30:.2f} GiB there "
                                               "(one checkpoint of this group) or write elsewhere with --out") from None
                    try:
                        if saved is not None:
                            saved([*results, {k: v[: len(group)] for k, v in collected[0].items()}])
                    except OSError as e:  # the checkpoint is written: only the readable copy failed
                        raise CheckpointFailed(f"could not write the metrics so far ({e}); the checkpoint is in "
                                               f"{folder}, and --resume {out} continues from it") from None
                    checkpoint_s += time.perf_counter() - t_save
                if stop.requested:
                    raise Interrupted(folder, done)
            run_s += time.perf_counter() - t0
            results.append({k: v[: len(group)] for k, v in _concat_evals(collected).items()})
            steps = results[-1]["env_steps"].astype(np.int64)
            steps_run += int(steps[:, -1].sum() - (steps[:, first - 1].sum() if first else 0))
    metrics = {k: np.concatenate([r[k] for r in results]) for k in results[0]}
    return {"agents": agents, "metrics": metrics, "state": state if len(groups) == 1 else None,
            "compile_s": programs.compile_s if programs is not None else 0.0, "compiled_ahead": compiled_ahead,
            "run_s": run_s - checkpoint_s, "checkpoint_s": checkpoint_s, "steps_run": steps_run,
            "groups": len(groups), "chunk": size}


def steps_per_second(result) -> float:
    """Env steps per second summed over agents, over the segments this call ran (a resumed run counts only
    what it ran after the resume); NaN when it ran none (a finished run opened again)."""
    if result["steps_run"] == 0 or result["run_s"] <= 0:
        return float("nan")
    return result["steps_run"] / result["run_s"]


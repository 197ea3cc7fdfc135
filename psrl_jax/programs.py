"""A run's compiled programs: one agent's Trainer vmapped over a group of agents, sharded over every
device, compiled from shapes alone.

The agents of a group are split over every device (`jax.devices()`, all hosts' under
`jax.distributed`) on a 1-D mesh with `shard_map`: each device trains its own agents for a whole
evaluation segment, with no communication, and only the metrics come back. One device is the same
code with a mesh of one.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from psrl_jax import executable_cache, memory
from psrl_jax.agents import stacked_hparams
from psrl_jax.config import Config, HParams
from psrl_jax.run_folder import RunFolder
from psrl_jax.trainers import make_trainer


def agent_mesh() -> Mesh:
    """A 1-D mesh "agents" over every device of every process."""
    return Mesh(np.array(jax.devices()), ("agents",))


def put(tree, mesh: Mesh):
    """Host values, the same in every process, -> global arrays split over the mesh's agents axis."""
    sharding = NamedSharding(mesh, P("agents"))
    return jax.tree.map(lambda x: jax.make_array_from_callback(x.shape, sharding, lambda i: x[i]), tree)


def fetch(tree):
    """Global arrays -> numpy on every process."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    return multihost_utils.process_allgather(tree, tiled=True)


def group_inputs(config: Config, agents: list[dict], mesh: Mesh):
    """A group's PRNG keys (one per agent, from its seed) and stacked hparams, split over the mesh:
    the arguments of `Programs.fresh`."""
    hparams = put(stacked_hparams(config, agents), mesh)
    keys = jax.random.wrap_key_data(put(np.stack([jax.random.key_data(jax.random.key(a["seed"]))
                                                  for a in agents]), mesh))
    return keys, hparams


def eval_index(i: int, mesh: Mesh):
    """Evaluation i's index, replicated on every device: `Programs.run`'s `start`."""
    return jax.make_array_from_callback((), NamedSharding(mesh, P()), lambda _: np.int32(i))


class Programs(NamedTuple):
    """A run's programs, compiled for groups of `size` agents (see `compile_programs`)."""

    trainer: Any  # loop.Trainer
    size: int
    fresh: Any  # jax.stages.Compiled: (keys, hparams) -> TrainState
    prefill: Any  # (TrainState, hparams) -> TrainState, the state donated
    run: Any  # (TrainState, hparams, start) -> (TrainState, metrics of one evaluation segment)
    all_finite: Any  # params -> bool[agents]: whether each agent's parameters are all finite
    compile_s: float


def _sharded(fn, mesh: Mesh, in_specs):
    """fn over the agents axis of the mesh: every device runs its own agents (no collectives, so
    no VMA checks)."""
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=P("agents"), check_vma=False)


def _finite(params) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(params)]))


def _jitted(trainer, mesh: Mesh):
    """fresh, prefill, one evaluation segment of `trainer` and the finiteness check, vmapped over
    agents, sharded, jitted."""
    agents = P("agents")
    fresh = jax.jit(_sharded(jax.vmap(trainer.fresh), mesh, (agents, agents)))
    prefill = jax.jit(_sharded(jax.vmap(trainer.prefill), mesh, (agents, agents)), donate_argnums=0)
    segment = jax.vmap(lambda state, hp, start: trainer.run(state, hp, start, 1), in_axes=(0, 0, None))
    run = jax.jit(_sharded(segment, mesh, (agents, agents, P())), donate_argnums=0)
    finite = jax.jit(_sharded(jax.vmap(_finite), mesh, agents))
    return fresh, prefill, run, finite


def _input_shapes(config: Config, size: int, mesh: Mesh):
    """Shapes of a group's PRNG keys and hparams, laid out as `group_inputs` puts them."""
    sharding = NamedSharding(mesh, P("agents"))
    hparams = jax.tree.map(lambda x: jax.ShapeDtypeStruct((size, *x.shape), x.dtype, sharding=sharding),
                           HParams.from_config(config))
    return jax.ShapeDtypeStruct((size,), jax.random.key(0).dtype, sharding=sharding), hparams


def state_shapes(config: Config, trainer, size: int, mesh: Mesh):
    """Shapes of a group's TrainState, laid out as `fresh` makes it (prefill keeps its shapes): what a
    checkpoint is restored into."""
    sharding = NamedSharding(mesh, P("agents"))
    state = jax.eval_shape(jax.vmap(trainer.fresh), *_input_shapes(config, size, mesh))
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), state)


def compiler_options(config: Config) -> dict | None:
    """XLA's options for every program of a run of `config` (jax.jit's `compiler_options`). Without
    deterministic kernels a GPU may pick other kernels, and sum in another order, in each process."""
    return {"xla_gpu_deterministic_ops": True} if config.deterministic else None


def compile_programs(config: Config, trainer, size: int, keep: bool = False) -> Programs:
    """Compile `trainer`'s programs for groups of `size` agents from shapes alone: nothing runs
    and no state is allocated, so this can run (in another thread) while another run trains. keep:
    `trainer` is `make_trainer(config)`, so its programs may be loaded from, and kept in, the
    executable cache (active inside compilation_cache.keep_compiled)."""
    t0 = time.perf_counter()
    mesh = agent_mesh()
    options = compiler_options(config)
    key = executable_cache.program_key(config, size, mesh.devices.flat, options) if keep else None
    kept = executable_cache.load(key) if key else None
    if kept is not None:
        return Programs(trainer, size, *kept, time.perf_counter() - t0)
    fresh, prefill, run, finite = _jitted(trainer, mesh)
    keys, hparams = _input_shapes(config, size, mesh)
    state = state_shapes(config, trainer, size, mesh)
    start = jax.ShapeDtypeStruct((), jnp.int32, sharding=NamedSharding(mesh, P()))
    with executable_cache.watch_reloads() as reloaded:
        compiled = (fresh.lower(keys, hparams).compile(options), prefill.lower(state, hparams).compile(options),
                    run.lower(state, hparams, start).compile(options), finite.lower(state.params).compile(options))
    if key and not reloaded():
        executable_cache.store(key, compiled)
    return Programs(trainer, size, *compiled, time.perf_counter() - t0)


def compile_for(config: Config, agents: list[dict], folder: RunFolder | None = None, chunk=None) -> Programs:
    """The programs that `runner.run_agents` with the same arguments would compile, compiled now; give
    them to it as `programs` (the reproduction compiles the next cell while one trains)."""
    trainer = make_trainer(config)
    return compile_programs(config, trainer, memory.group_size(config, trainer, len(agents), chunk, folder), keep=True)

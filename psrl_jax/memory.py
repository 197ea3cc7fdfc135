"""How many agents fit on the device at once: each agent's memory estimated from its shapes, and
the group size of a run (planned once, then kept in its folder so that a resume finds it)."""

from __future__ import annotations

import os

import jax

from psrl_jax.config import Config, HParams
from psrl_jax.errors import MemoryTooSmall, PlanMismatch
from psrl_jax.run_folder import RunFolder
from psrl_jax.trainers import make_trainer

MEMORY_FRACTION = 0.7  # of the device's memory that agents' states may fill; the rest is working space


def device_memory_bytes() -> int:
    """Memory of the first device: its allocator's limit, or the host's RAM for the CPU."""
    stats = jax.local_devices()[0].memory_stats() or {}
    if "bytes_limit" in stats:
        return int(stats["bytes_limit"])
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def tree_bytes(tree) -> int:
    """Bytes of every array (or array shape) of a pytree."""
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree))


def agent_bytes(config: Config, trainer) -> int:
    """Estimated device memory of one agent: its TrainState (replay buffer, env states,
    parameters, optimiser state), plus for PPO the rollout it collects in each update."""
    state = jax.eval_shape(trainer.init, jax.random.key(0), HParams.from_config(config))
    total = tree_bytes(state)
    if config.algo == "ppo":
        obs = state.obs  # [num_envs, ...]: one step of observations
        total += config.rollout_len * obs.size * obs.dtype.itemsize * 2  # rollout and its shuffled copy
    return int(total)


def round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def plan_group_size(config: Config, trainer, num_agents: int, chunk: int | None) -> int:
    """Agents per vmapped group: `chunk` if given, else as many as fit in MEMORY_FRACTION of
    every device's memory; rounded up to a multiple of the device count (padding agents fill
    the last group). Raises MemoryTooSmall when not even one agent fits."""
    devices = jax.device_count()
    if chunk is not None:
        return round_up(max(1, min(chunk, num_agents)), devices)
    per_agent = agent_bytes(config, trainer)
    budget = MEMORY_FRACTION * device_memory_bytes()
    fit = int(budget // per_agent)
    if fit < 1:
        raise MemoryTooSmall(
            f"one agent needs about {per_agent / 2**30:.2f} GiB of device memory (replay buffer, rollouts, "
            f"parameters) and {budget / 2**30:.2f} GiB is available; lower buffer_size, num_envs, "
            "rollout_len or image_size")
    return min(fit, -(-num_agents // devices)) * devices


def group_size(config: Config, trainer, num_agents: int, chunk: int | None, folder: RunFolder | None) -> int:
    """The agents per group of a run: the plan kept in `folder` (a resume, perhaps on a device with
    other memory, must find the groups its checkpoints hold), else `plan_group_size`."""
    kept = folder.read_plan() if folder is not None else None
    if kept is None:
        return plan_group_size(config, trainer, num_agents, chunk)
    if kept % jax.device_count():
        raise PlanMismatch(f"{folder.path} was checkpointed in groups of {kept} agents, which do not split over "
                           f"{jax.device_count()} devices; resume it on {kept} devices or a divisor of {kept}")
    return kept


def plan_text(config: Config, agents: list[dict], chunk: int | None) -> str:
    """One line: the run's agents, the device memory each needs (an estimate from its shapes) and
    the groups they would run in on this device."""
    trainer = make_trainer(config)
    per_agent = agent_bytes(config, trainer)
    try:
        size = plan_group_size(config, trainer, len(agents), chunk)
        groups = f"{-(-len(agents) // size)} group(s) of up to {size} agents"
    except MemoryTooSmall as e:
        groups = f"does not fit: {e}"
    return (f"{config.env} / {config.method} / {config.algo}: {len(agents)} agent(s), {config.total_steps:,} env "
            f"steps each; about {per_agent / 2**20:,.1f} MiB of device memory per agent; "
            f"{jax.devices()[0].device_kind} with {device_memory_bytes() / 2**30:,.1f} GiB: {groups}")

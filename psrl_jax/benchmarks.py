"""Benchmarks of the trainer on this machine's accelerator (psrl_jax.bench's library): how a grid
scales beyond its seeds, whether memory-sized groups give the metrics of the groups run by hand,
and a profile of one evaluation segment's device kernels. None writes checkpoints (a chunked run's
replay buffers would take about as much disk as it needs device memory).
"""

from __future__ import annotations

import collections
import glob
import gzip
import json
import math
import sys
import tempfile
import time

import jax
import numpy as np

from psrl_jax import memory, programs as compiled, runner
from psrl_jax.agents import agent_grid
from psrl_jax.trainers import make_trainer


def _timed(config, agents, chunk=None) -> dict:
    """runner.run_agents without checkpoints -> its figures, with the wall time (compile included)."""
    t0 = time.perf_counter()
    result = runner.run_agents(config, agents, chunk=chunk)
    return {"agents": len(agents), "groups": result.groups, "chunk": result.group_size,
            "wall_s": time.perf_counter() - t0, "compile_s": result.compile_s, "run_s": result.run_s,
            "env_steps_per_s": result.env_steps_per_s, "metrics": result.metrics}


def scaling(config, grid: dict, seeds: int) -> dict:
    """The seeds alone against grid x seeds: {"base": figures, "grid": figures, "run_ratio", "wall_ratio"}."""
    base = _timed(config, agent_grid(config, None, seeds))
    full = _timed(config, agent_grid(config, grid, seeds))
    return {"base": base, "grid": full, "run_ratio": full["run_s"] / base["run_s"],
            "wall_ratio": full["wall_s"] / base["wall_s"]}


def chunks(config, memory_factor: float) -> dict:
    """Agents sized at `memory_factor` x the device memory, run chunked, then group by group by hand
    (with the group size the chunked run ended with).
    -> {"per_agent_bytes", "device_bytes", "agents", "memory_factor" (actual), "whole": figures,
        "by_hand": [figures], "equal": [bool per group]}."""
    trainer = make_trainer(config)
    per_agent, device = memory.agent_bytes(config, trainer), memory.device_memory_bytes()
    size = memory.plan_group_size(config, trainer, sys.maxsize, None)
    groups = max(2, math.ceil(memory_factor * device / (per_agent * size)))
    agents = agent_grid(config, None, groups * size)
    whole = _timed(config, agents)
    size = whole["chunk"]  # smaller than planned if XLA needed more memory than the estimate
    by_hand, equal = [], []
    for g in range(whole["groups"]):
        part = _timed(config, agents[g * size:(g + 1) * size], size)
        by_hand.append(part)
        equal.append(all(np.array_equal(v, whole["metrics"][k][g * size:(g + 1) * size], equal_nan=True)
                         for k, v in part["metrics"].items()))
    return {"per_agent_bytes": per_agent, "device_bytes": device, "agents": len(agents),
            "memory_factor": len(agents) * per_agent / device, "whole": whole, "by_hand": by_hand, "equal": equal}


def kernel_table(events: list[dict], updates: int, top: int = 12) -> dict:
    """Chrome-trace events of one traced segment of `updates` updates -> {"kernels": kernel calls
    per update, "busy_ms": their summed time per update, "span_ms": first kernel's start to last
    kernel's end, per update, "top": [{"name", "us", "calls"}] per update, largest first}.
    Kernels are the complete ("X") events of processes named for a device ("/device:GPU:0"...), on
    their "Stream" threads where there are such (the others summarise the same time per XLA op
    or module); with none (a CPU run), kernels = 0 and span_ms is NaN."""
    meta = [e for e in events if e.get("ph") == "M"]
    processes = {e["pid"]: e.get("args", {}).get("name", "") for e in meta if e.get("name") == "process_name"}
    threads = {(e["pid"], e.get("tid")): e.get("args", {}).get("name", "") for e in meta
               if e.get("name") == "thread_name"}
    on_device = [e for e in events if e.get("ph") == "X" and processes.get(e.get("pid"), "").startswith("/device:")]
    streams = [e for e in on_device if threads.get((e["pid"], e.get("tid")), "").startswith("Stream")]
    kernels = streams or on_device
    time_by, calls_by = collections.Counter(), collections.Counter()
    for e in kernels:
        time_by[e["name"]] += e["dur"]
        calls_by[e["name"]] += 1
    span = (max(e["ts"] + e["dur"] for e in kernels) - min(e["ts"] for e in kernels)) if kernels else math.nan
    return {"kernels": len(kernels) / updates, "busy_ms": sum(time_by.values()) / updates / 1e3,
            "span_ms": span / updates / 1e3,
            "top": [{"name": n, "us": t / updates, "calls": calls_by[n] / updates} for n, t in time_by.most_common(top)]}


def profile(config, seeds: int, top: int) -> dict:
    """One segment of `seeds` agents timed, one traced -> kernel_table's figures, with "updates"
    (per segment), "wall_ms" (the timed segment's wall time per update, evaluation included)."""
    trainer = make_trainer(config)
    programs = compiled.compile_programs(config, trainer, seeds)
    mesh = compiled.agent_mesh()
    keys, hparams = compiled.group_inputs(config, agent_grid(config, None, seeds), mesh)
    state = programs.prefill(programs.fresh(keys, hparams), hparams)

    def segment(state, i):
        state, metrics = programs.run(state, hparams, compiled.eval_index(i, mesh))
        return jax.block_until_ready((state, metrics))[0]

    state = segment(state, 0)  # the first call also loads the program
    t0 = time.perf_counter()
    state = segment(state, 1)
    wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as folder:
        with jax.profiler.trace(folder, create_perfetto_trace=True):
            segment(state, 2)
        with gzip.open(glob.glob(f"{folder}/**/*.json.gz", recursive=True)[0]) as f:
            events = json.load(f)["traceEvents"]
    n = trainer.updates_per_eval
    return {"updates": n, "wall_ms": wall / n * 1e3, **kernel_table(events, n, top)}

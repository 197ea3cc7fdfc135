"""The suite's tiny configs, and one XLA compilation cache for the whole test run.

A program two tests build alike (the same tiny config through the CLI, the runner, a rerun, a
child process) is compiled once: the cache starts empty with each `pytest` invocation and is
deleted after it, so nothing carries between runs. `make test`'s pytest-xdist workers share it,
and the flags below, with the process that starts them.

The tests also compile cheaper code: their programs are tiny, so compiling costs more than
running. LLVM's optimisation level 0 (XLA's default is 2) with XLA's older CPU fusion emitters
(`--xla_cpu_use_fusion_emitters=false`); docs/performance.md has what the cache and the flags
save. Both flags exist in jaxlib 0.10.2; XLA stops at a flag it does not know. Users' runs keep
XLA's defaults."""

from __future__ import annotations

import json
import os
import shutil
import tempfile

import jax

# The tiny configs: 16 x 16 frames, a one-layer CNN, two envs, two evaluations.
TINY = {"image_size": 16, "frame_stack": 2, "conv": [[8, 4, 2]], "hidden": 16, "num_envs": 2, "eval_envs": 2,
        "num_evals": 2}
TINY_DDQN = {**TINY, "total_steps": 160, "buffer_size": 64, "batch_size": 8, "learning_starts": 16,
             "target_every": 8, "eps_decay_steps": 64}
TINY_PPO = {**TINY, "total_steps": 64, "rollout_len": 8, "minibatches": 2, "epochs": 2}
# A longer DDQN run, checkpointed at each of its 8 evaluations: what a kill, a resume, watch and probe need
TINY_DDQN_LONG = {**TINY_DDQN, "total_steps": 2000, "num_evals": 8, "checkpoint_every": 1}


def sets(values: dict) -> list[str]:
    """The --set flags of a config's values."""
    return [f"--set={k}={json.dumps(v)}" for k, v in values.items()]


def train_agents(config, grid=None, seeds=1, base_seed=0, **options):
    """runner.run_agents on agent_grid(config, grid, seeds, base_seed) -> its RunResult."""
    # imported here: importing psrl_jax starts XLA (gymnax's import does), which must see pytest_configure's flags
    from psrl_jax.agents import agent_grid
    from psrl_jax.runner import run_agents

    return run_agents(config, agent_grid(config, grid, seeds, base_seed), **options)


_CACHE: list[str] = []


def pytest_addoption(parser):
    parser.addoption("--all-kills", action="store_true",
                     help="test_reliability.py: all 20 kills of the kill series (by default a handful)")


def pytest_configure(config):
    # pytest-xdist's workers inherit the controller's environment: they share its cache and flags
    if "PSRL_JAX_TEST_CACHE" not in os.environ:
        os.environ["PSRL_JAX_TEST_CACHE"] = tempfile.mkdtemp(prefix="psrl-jax-xla-cache-")
        _CACHE.append(os.environ["PSRL_JAX_TEST_CACHE"])  # this process made it, so it deletes it
        # cheaper code generation: the tiny programs here take longer to compile than to run
        cheap = " --xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + cheap).strip()
    settings = {"jax_compilation_cache_dir": os.environ["PSRL_JAX_TEST_CACHE"],
                "jax_persistent_cache_min_compile_time_secs": 0.0,  # the tiny programs too
                "jax_persistent_cache_min_entry_size_bytes": -1}
    for name, value in settings.items():
        jax.config.update(name, value)
        os.environ[name.upper()] = str(value)  # for the tests' child processes


def pytest_unconfigure(config):
    for path in _CACHE:
        shutil.rmtree(path, ignore_errors=True)

"""One XLA compilation cache for the whole test session, so that a program two tests build alike
(the same tiny config through the CLI, the trainer, a rerun, a child process) is compiled once.
It starts empty each session and is deleted after it: nothing carries between runs. It saved
about a fifth of the suite's time on a 2-core CPU (BENCHMARKS.md). `make test`'s pytest-xdist
workers share it, and the flags below, with the process that starts them.

The session also compiles cheaper code: the test programs are tiny, so compiling costs more
than running. LLVM's optimisation level 0 (XLA's default is 2) with XLA's older CPU fusion
emitters (`--xla_cpu_use_fusion_emitters=false`) took the suite from 11m51s (level 1, the
emitters on) to 6m01s there (BENCHMARKS.md). Level 0 with the emitters on had changed one
sharded agent's rounding; with them off it passes. Both flags exist in jaxlib 0.10.2; XLA
stops at a flag it does not know. Users' runs keep XLA's defaults."""

from __future__ import annotations

import os
import shutil
import tempfile

import jax

_CACHE: list[str] = []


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

"""JAX's persistent compilation cache, kept in a folder while a block runs."""

from __future__ import annotations

import contextlib
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache


@contextlib.contextmanager
def keep_compiled(folder: str | Path):
    """While active, compiled programs are kept in `folder`, so that a rerun on the same machine and
    jax (resuming an interrupted run) loads them instead of compiling again. A cache the user chose
    (JAX_COMPILATION_CACHE_DIR, jax.config) wins and is left as it is."""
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

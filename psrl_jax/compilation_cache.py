"""JAX's persistent compilation cache, on by default for every command: a rerun of the same command
on the same machine and jax loads its compiled programs instead of compiling them again; and, in its
folder's programs/, a run's programs kept whole (executable_cache), loaded without tracing them."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache

from psrl_jax import executable_cache

ENV_VAR = "PSRL_JAX_COMPILE_CACHE"  # "off" (or 0, false, no) turns the cache off; a path moves it
_OFF = ("off", "0", "false", "no", "")
MIN_COMPILE_S = 0.1  # programs that compile faster than this are not kept
PROGRAMS = "programs"  # the folder's subfolder of whole runs' programs: executable_cache


def default_folder() -> Path:
    """The user's cache folder: $XDG_CACHE_HOME/psrl-jax/xla, or ~/.cache/psrl-jax/xla."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "psrl-jax" / "xla"


def chosen_folder(off: bool = False) -> Path | None:
    """Where a command keeps its compiled programs: a cache the user set for JAX
    (JAX_COMPILATION_CACHE_DIR, jax.config) wins; then None if `off` (--no-compile-cache) or
    $PSRL_JAX_COMPILE_CACHE says off; then the folder $PSRL_JAX_COMPILE_CACHE names; then default_folder()."""
    if jax.config.jax_compilation_cache_dir:
        return Path(jax.config.jax_compilation_cache_dir)
    value = os.environ.get(ENV_VAR)
    if off or (value is not None and value.strip().lower() in _OFF):
        return None
    return Path(value).expanduser() if value else default_folder()


def describe(folder: Path | None) -> str:
    """One line for a command's plan: where compiled programs are kept, and how to turn that off."""
    if folder is None:
        return "compiled programs are not kept (the compilation cache is off)"
    return (f"compiled programs are kept in {folder} (off: --no-compile-cache or {ENV_VAR}=off)")


@contextlib.contextmanager
def keep_compiled(folder: str | Path | None):
    """While active, compiled programs are kept in `folder` (None: nowhere) and loaded from it, and runs'
    programs whole in folder/programs. A cache the user set for JAX wins and is left as it is, with its
    own settings."""
    if folder is None:
        yield
        return
    with executable_cache.kept_in(Path(folder) / PROGRAMS):
        if jax.config.jax_compilation_cache_dir:
            yield
            return
        with _jax_cache(folder):
            yield


@contextlib.contextmanager
def _jax_cache(folder: str | Path):
    """JAX's persistent cache in `folder` while active."""
    before = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min(before, MIN_COMPILE_S))
    compilation_cache.set_cache_dir(str(folder))
    compilation_cache.reset_cache()  # the cache is set up at the first compile: again, with the folder
    try:
        yield
    finally:
        jax.config.update("jax_compilation_cache_dir", None)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before)
        compilation_cache.reset_cache()

"""A run's compiled programs kept on disk, keyed by everything they are made from, so that a rerun
loads them without tracing, lowering or compiling them.

JAX's persistent cache (compilation_cache.py) skips XLA's compile, but its key is the lowered program,
so a rerun still traces and lowers every program first: seconds for a CNN trainer. The key here is
what a run's programs are a function of: psrl-jax's source files, the versions of the libraries it
traces, the resolved config, the group size, the devices, XLA's options and flags and jax's numerics
settings. It is active inside `compilation_cache.keep_compiled`, in the folder's `programs/`.

Programs that JAX loaded from its own cache are not kept (on the CPU such an executable serialises
without its kernels): a run whose programs JAX's cache holds, after an upgrade say, keeps loading
them from there, traced and lowered as before, until that cache is cleared.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import importlib.metadata
import os
import pickle
import threading
from pathlib import Path

import jax
from jax.experimental import serialize_executable

import psrl_jax

LIBRARIES = ("jax", "jaxlib", "flax", "optax", "chex", "numpy", "mujoco", "mujoco-mjx", "gymnax")
JAX_SETTINGS = ("jax_enable_x64", "jax_default_matmul_precision", "jax_default_prng_impl",
                "jax_threefry_partitionable", "jax_numpy_rank_promotion", "jax_numpy_dtype_promotion")
MAX_BYTES = 4 << 30  # beyond this the least recently used programs are deleted
_active: list[Path] = []  # the folder of the innermost kept_in block
_HIT = "/jax/compilation_cache/cache_hits"  # jax.monitoring's event of a program loaded from JAX's cache
_watch = threading.local()
_listening: list[bool] = []


@contextlib.contextmanager
def kept_in(folder: str | Path | None):
    """While active, `load` and `store` use `folder` (None: programs are not kept)."""
    _active.append(None if folder is None else Path(folder))
    try:
        yield
    finally:
        _active.pop()


def active_folder() -> Path | None:
    """The folder of the innermost `kept_in` block, or None."""
    return _active[-1] if _active else None


def _count_hit(event: str, **_) -> None:
    if event == _HIT and getattr(_watch, "hits", None) is not None:
        _watch.hits.append(event)


@contextlib.contextmanager
def watch_reloads():
    """Yields a function -> whether a program compiled in this thread inside the block came from JAX's
    persistent cache: such an executable does not serialise whole again (on the CPU its kernels are
    missing when loaded), so it is not stored."""
    if not _listening:
        jax.monitoring.register_event_listener(_count_hit)
        _listening.append(True)
    before, hits = getattr(_watch, "hits", None), []
    _watch.hits = hits
    try:
        yield lambda: bool(hits)
    finally:
        _watch.hits = before


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def _sources() -> tuple[tuple[str, str], ...]:
    """(path, sha256) of every Python file of psrl_jax and its envs, as this process imported them."""
    from psrl_jax import envs

    files = []
    for package in (psrl_jax, envs):
        root = Path(package.__file__).parent
        files += [(f"{package.__name__}/{p.relative_to(root)}", hashlib.sha256(p.read_bytes()).hexdigest())
                  for p in sorted(root.rglob("*.py"))]
    return tuple(files)


def program_key(config, size: int, devices, options: dict | None) -> str | None:
    """sha256 of what the programs of `config` (its own trainer, `trainers.make_trainer`) for groups of
    `size` agents on `devices`, compiled with XLA `options`, are made from; None for an env that is not
    one of psrl-jax's own (its source is not in the key)."""
    from psrl_jax import envs

    if not envs.REGISTRY.get(config.env, "").startswith("."):
        return None
    parts = {
        "version": psrl_jax.__version__, "sources": _sources(),
        "libraries": {name: _version(name) for name in LIBRARIES},
        "config": sorted((k, repr(v)) for k, v in dataclasses.asdict(config).items()),
        "size": size, "options": sorted((options or {}).items()),
        "devices": [(d.platform, d.device_kind, d.id, d.process_index) for d in devices],
        "processes": jax.process_count(), "process": jax.process_index(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "jax": [(name, repr(getattr(jax.config, name, None))) for name in JAX_SETTINGS],
    }
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def load(key: str) -> list | None:
    """The compiled programs kept under `key` in the active folder (jax.stages.Compiled, in the order
    stored), or None: none active, none kept, or they do not load here (a file cut short)."""
    folder = active_folder()
    if folder is None:
        return None
    path = folder / f"{key}.pkl"
    try:
        with open(path, "rb") as f:
            blobs = pickle.load(f)
        programs = [serialize_executable.deserialize_and_load(*blob) for blob in blobs]
        os.utime(path)  # recently used
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - anything unreadable (a file cut short) is a miss: deleted, compiled again
        path.unlink(missing_ok=True)
        return None
    return programs


def store(key: str, programs) -> None:
    """Keep `programs` (jax.stages.Compiled) under `key` in the active folder: written to a temporary
    name, then renamed, so that a reader (another process) finds the whole file or none; then the least
    recently used files beyond MAX_BYTES are deleted. A program that does not serialise is not kept."""
    folder = active_folder()
    if folder is None:
        return
    temporary = folder / f".{key}.{os.getpid()}.{id(programs)}.tmp"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with open(temporary, "wb") as f:
            pickle.dump([serialize_executable.serialize(p) for p in programs], f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(temporary, folder / f"{key}.pkl")
    except Exception:  # noqa: BLE001 - a full disk, a program with a host callback: simply not kept
        temporary.unlink(missing_ok=True)
        return
    evict(folder, MAX_BYTES)


def evict(folder: Path, max_bytes: int) -> None:
    """Delete the least recently used programs of `folder` beyond `max_bytes` in all."""
    stats = {}
    for path in folder.glob("*.pkl"):
        with contextlib.suppress(FileNotFoundError):  # deleted by another process meanwhile
            stats[path] = path.stat()
    total = 0
    for path in sorted(stats, key=lambda p: stats[p].st_mtime, reverse=True):
        total += stats[path].st_size
        if total > max_bytes:
            path.unlink(missing_ok=True)

"""Orbax checkpoints of a (vmapped) TrainState, PRNG keys included."""

from __future__ import annotations

from pathlib import Path

import jax
import orbax.checkpoint as ocp


def _is_key(x) -> bool:
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def save(path: str | Path, tree) -> Path:
    """Write `tree` (any pytree of arrays, typed PRNG keys allowed) to the folder `path`."""
    path = Path(path).resolve()
    raw = jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, tree)
    checkpointer = ocp.StandardCheckpointer()
    checkpointer.save(path, raw, force=True)
    checkpointer.wait_until_finished()
    return path


def restore(path: str | Path, like=None):
    """Read a tree saved by `save`, with the structure, shapes and key types of `like`
    (without `like`: nested dicts of arrays, keys as raw uint32 data)."""
    if like is None:
        return ocp.StandardCheckpointer().restore(Path(path).resolve())
    raw_like = jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, like)
    raw = ocp.StandardCheckpointer().restore(Path(path).resolve(), jax.tree.map(ocp.utils.to_shape_dtype_struct, raw_like))
    return jax.tree.map(lambda r, x: jax.random.wrap_key_data(r, impl=jax.random.key_impl(x)) if _is_key(x) else r,
                        raw, like)

"""Orbax checkpoints of a (vmapped) TrainState, PRNG keys included, and of a run's progress.

A run's checkpoint folder holds, per group of agents, `evals-NNNN/` (the TrainState after
NNNN evaluations), `evals-NNNN.npz` (the metrics so far) and `progress.json` (which NNNN is
current), written in that order so that an interruption at any moment leaves the previous
checkpoint intact.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp


def _is_key(x) -> bool:
    """A typed PRNG key array, or the shape of one (jax.ShapeDtypeStruct)."""
    return isinstance(x, (jax.Array, jax.ShapeDtypeStruct)) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _raw(tree):
    """Typed keys -> their uint32 data (shapes of keys -> shapes of the data, sharded alike)."""

    def raw(x):
        if not _is_key(x):
            return x
        if isinstance(x, jax.Array):
            return jax.random.key_data(x)
        data = jax.eval_shape(jax.random.key_data, x)
        return jax.ShapeDtypeStruct(data.shape, data.dtype, sharding=x.sharding)

    return jax.tree.map(raw, tree)


class WriteFailed(Exception):
    """A checkpoint could not be written (a full disk, a file size limit); nothing of it is left."""


def save(path: str | Path, tree) -> Path:
    """Write `tree` (any pytree of arrays, typed PRNG keys allowed) to the folder `path`.
    Raises WriteFailed, with the system's reason, when it cannot be written."""
    path = Path(path).resolve()
    checkpointer = ocp.StandardCheckpointer()
    try:
        checkpointer.save(path, _raw(tree), force=True)
        checkpointer.wait_until_finished()
    except (OSError, ValueError) as e:  # orbax reports a failed write as a ValueError with the OS's words
        for partial in path.parent.glob(f"{path.name}.orbax-checkpoint-tmp*"):  # give the space back
            shutil.rmtree(partial, ignore_errors=True)
        raise WriteFailed(f"could not write the checkpoint {path}: {str(e).splitlines()[0]}") from None
    return path


class Incompatible(Exception):
    """A checkpoint whose tree differs from the one this version of psrl-jax builds."""


def restore(path: str | Path, like=None):
    """Read a tree saved by `save`, with the structure, shapes and key types of `like`
    (without `like`: nested dicts of arrays, keys as raw uint32 data). Raises Incompatible
    when orbax cannot restore it into `like`'s tree (other entries, shapes or dtypes)."""
    path = Path(path).resolve()
    if like is None:
        return ocp.StandardCheckpointer().restore(path)
    try:
        raw = ocp.StandardCheckpointer().restore(path, jax.tree.map(ocp.utils.to_shape_dtype_struct, _raw(like)))
    except ValueError as e:  # orbax's word for a tree that does not match
        lines = str(e).splitlines()
        differ = [line[:-1] for line in lines if line.endswith(":") and " " not in line]
        what = f"its {', '.join(differ)} differ from this version's" if differ else lines[0]
        raise Incompatible(f"cannot resume from {path}, written by another version of psrl-jax? {what}; "
                           "start the run again (without --resume) or resume it with the version that "
                           "wrote it") from None

    def typed(r, x):  # a shape of keys says no impl: ours are the default one's (jax.random.key)
        impl = jax.random.key_impl(x) if isinstance(x, jax.Array) else None
        return jax.random.wrap_key_data(r, impl=impl) if _is_key(x) else r

    return jax.tree.map(typed, raw, like)


def restore_part(path: str | Path, name: str):
    """Read only the entry `name` of a tree saved by `save` (e.g. "params", without a replay
    buffer of gigabytes), onto the first local device; PRNG keys come back as raw uint32 data."""
    path = Path(path).resolve()
    checkpointer = ocp.PyTreeCheckpointer()
    shapes = checkpointer.metadata(path).item_metadata.tree[name]
    item = {name: jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype), shapes)}
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    args = ocp.args.PyTreeRestore(item=item, restore_args=jax.tree.map(lambda _: ocp.ArrayRestoreArgs(sharding=device), item),
                                  partial_restore=True)
    return checkpointer.restore(path, args=args)[name]


def save_progress(folder: str | Path, state, metrics: dict, evals_done: int) -> None:
    """Checkpoint a group of agents after `evals_done` evaluations; metrics: name -> [agents, evals_done, ...]."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    name = f"evals-{evals_done:04d}"
    save(folder / name, state)  # every process writes its own agents' arrays
    if jax.process_index() != 0:  # the rest is the same in every process: one writes it
        return
    np.savez(folder / f"{name}.npz", **metrics)
    tmp = folder / "progress.json.tmp"
    tmp.write_text(json.dumps({"evals_done": evals_done}))
    os.replace(tmp, folder / "progress.json")
    for old in folder.glob("evals-*"):  # earlier checkpoints of this group
        if not old.name.startswith(name):
            shutil.rmtree(old) if old.is_dir() else old.unlink()


def load_progress(folder: str | Path, like):
    """-> (state, metrics, evals_done) of the group's latest checkpoint, or None if it has none."""
    folder = Path(folder)
    if not (folder / "progress.json").is_file():
        return None
    done = json.loads((folder / "progress.json").read_text())["evals_done"]
    name = f"evals-{done:04d}"
    with np.load(folder / f"{name}.npz") as data:
        metrics = {k: data[k] for k in data.files}
    return restore(folder / name, like), metrics, done

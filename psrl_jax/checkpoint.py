"""Orbax checkpoints of any pytree of arrays, a (vmapped) TrainState with its typed PRNG keys
included: save, restore whole or one entry of it. Where a run keeps them: run_folder.py."""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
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


def _write(path: Path, tree) -> None:
    checkpointer = ocp.StandardCheckpointer()
    try:
        checkpointer.save(path, tree, force=True)
        checkpointer.wait_until_finished()
    finally:
        checkpointer.close()


def save(path: str | Path, tree) -> Path:
    """Write `tree` (any pytree of arrays, typed PRNG keys allowed) to the folder `path`.
    Raises WriteFailed, with the system's reason, when it cannot be written."""
    path = Path(path).resolve()
    try:
        _write(path, _raw(tree))
    except (OSError, ValueError) as e:  # orbax reports a failed write as a ValueError with the OS's words
        for partial in path.parent.glob(f"{path.name}.orbax-checkpoint-tmp*"):  # give the space back
            shutil.rmtree(partial, ignore_errors=True)
        raise WriteFailed(f"could not write the checkpoint {path}: {str(e).splitlines()[0]}") from None
    return path


def contents(path: str | Path) -> dict[str, int]:
    """Every file of the checkpoint folder `path`, by its name relative to `path` -> its size in bytes:
    what a whole checkpoint holds, kept beside it (run_folder.py) to tell a whole one from a damaged one."""
    path = Path(path)
    return {str(f.relative_to(path)): f.stat().st_size for f in sorted(path.rglob("*")) if f.is_file()}


def damage(path: str | Path, listed: dict[str, int]) -> str | None:
    """How the checkpoint folder `path` differs from `listed` (its `contents` when it was written): the
    first file missing or of another size, as a phrase; None where it holds every listed file whole.
    Checked before orbax reads it, which answers a missing file with pages of errors."""
    path = Path(path)
    if not path.is_dir():
        return "is missing"
    for name, size in listed.items():
        f = path / name
        if not f.is_file():
            return f"is damaged: its file {name} is missing"
        if f.stat().st_size != size:
            return f"is damaged: its file {name} has {f.stat().st_size} bytes, not the {size} written"
    return None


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

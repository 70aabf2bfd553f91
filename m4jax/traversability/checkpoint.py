"""Training checkpoints: a pytree of arrays in one safetensors file per step, written atomically. No pickle.

A checkpoint is ``<dir>/step_<NNNNNNNN>.safetensors`` holding the pytree's leaves as tensors ``"00000"``,
``"00001"``, ... in :func:`jax.tree_util.tree_flatten` order, with the tree's structure and the step in the
metadata. Restoring takes a template pytree of the same structure (freshly initialised state) and checks every
leaf's size and dtype against it (and takes the template's shape), so a checkpoint from another configuration is
a clear error, not a silent mix-up. A file that cannot be read (a crash mid-copy, a corrupted disk) is skipped
for the one before it.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from pathlib import Path

import jax
import numpy as np

from m4jax._atomic import atomic_path

FORMAT = "m4jax-checkpoint-1"
_NAME = re.compile(r"^step_(\d{8})\.safetensors$")


def _path(directory: Path, step: int) -> Path:
    return directory / f"step_{step:08d}.safetensors"


def steps(directory: str | os.PathLike) -> list[int]:
    """The steps checkpointed in ``directory``, ascending (empty when there is none or no directory)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return sorted(int(m.group(1)) for p in directory.iterdir() if (m := _NAME.match(p.name)))


def save(directory: str | os.PathLike, step: int, state, keep: int = 2) -> Path:
    """Write ``state`` (a pytree of arrays of any shapes, e.g. ``(3, 3, 1, C)``) as the checkpoint of ``step``; keep the newest ``keep`` files.

    Returns:
        The checkpoint's path.
    """
    from safetensors.numpy import save_file

    directory = Path(directory)
    leaves, treedef = jax.tree_util.tree_flatten(state)
    tensors = {f"{i:05d}": np.ascontiguousarray(np.asarray(leaf)) for i, leaf in enumerate(leaves)}
    meta = {"format": FORMAT, "step": str(int(step)), "treedef": str(treedef),
            "shapes": json.dumps([[list(t.shape), t.dtype.str] for t in tensors.values()])}
    path = _path(directory, int(step))
    with atomic_path(path, mode=0o644) as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    for old in steps(directory)[:-keep] if keep > 0 else []:
        _path(directory, old).unlink(missing_ok=True)
    return path


def _read(path: Path, template):
    from m4jax.traversability.weights import read_safetensors

    leaves, treedef = jax.tree_util.tree_flatten(template)
    meta, tensors = read_safetensors(path, "checkpoint")
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: not an m4jax checkpoint (format {meta.get('format')!r})")
    if meta.get("treedef") != str(treedef) or len(tensors) != len(leaves):
        raise ValueError(f"{path}: the checkpoint's state has another structure than this run's")
    out = []
    for i, leaf in enumerate(leaves):
        t = tensors.get(f"{i:05d}")
        want = np.asarray(leaf)
        if t is None or t.size != want.size or t.dtype != want.dtype:  # (1,) vs () is the same state
            got = None if t is None else f"{t.dtype}{tuple(t.shape)}"
            raise ValueError(f"{path}: leaf {i} is {got}, this run expects {want.dtype}{tuple(want.shape)}")
        out.append(t.reshape(want.shape))
    return jax.tree_util.tree_unflatten(treedef, out), int(meta["step"])


def restore(directory: str | os.PathLike, template):
    """The newest readable checkpoint in ``directory`` as ``(state, step)``, or ``None`` when there is none.

    Args:
        directory: the checkpoint folder.
        template: a pytree with the structure, shapes and dtypes of the saved state (its values are unused).

    Raises:
        ValueError: checkpoints exist but none can be read as ``template``'s structure.
    """
    directory = Path(directory)
    found = steps(directory)
    errors = []
    for step in reversed(found):
        try:
            return _read(_path(directory, step), template)
        except ValueError as err:
            errors.append(str(err))
            warnings.warn(f"skipping checkpoint: {err}", stacklevel=2)
    if errors:
        raise ValueError("no usable checkpoint: " + "; ".join(errors))
    return None

"""Trained weights: the :class:`TraversabilityNet` record, its safetensors file, and the shipped-model lookup.

A weights file is safetensors (no pickle): one float32 tensor per parameter, named and shaped as
:func:`m4jax.traversability.config.param_shapes`, and string metadata: ``format`` = :data:`FORMAT`,
``config`` = :meth:`NetConfig.to_json <m4jax.traversability.config.NetConfig.to_json>`, and every other key a
JSON-encoded value (``mode``, ``modes``, ``resolution_m``, ``metrics``, ``data_hash``, ``trained_on``,
``train_config``, ...), among them ``tensors_sha256``: :func:`tensors_sha256` of the tensors, written by
:func:`save_weights` and checked by :func:`load_weights` (a file whose floats were changed is refused).
Shipped weights live in ``models/traversability_<mode>[_<variant>].safetensors``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path
from m4jax.traversability.config import NetConfig, param_shapes

FORMAT = "m4jax.traversability/1"
"""Value of the ``format`` metadata key in shipped weights files."""


@dataclasses.dataclass(frozen=True)
class TraversabilityNet:
    """Trained weights with their architecture and provenance: what :func:`load_weights` returns."""

    config: NetConfig
    params: dict
    """Flat ``{name: float32 array}``, the names and shapes of :func:`~m4jax.traversability.config.param_shapes`."""
    metadata: dict = dataclasses.field(default_factory=dict)
    """``mode``, ``resolution_m``, ``metrics``, ``data_hash``, ``trained_on``, ... (JSON-decoded)."""

    @property
    def modes(self) -> tuple[str, ...]:
        """The ground modes, one output channel each (``config.modes``)."""
        return self.config.modes


def as_model(model) -> TraversabilityNet:
    """``model`` as a :class:`TraversabilityNet`: itself, or the weights of a Flax NNX module of
    :mod:`m4jax.traversability.modules` (anything with a ``config`` and a ``flat_params()`` method)."""
    if isinstance(model, TraversabilityNet):
        return model
    flat = getattr(model, "flat_params", None)
    if callable(flat) and isinstance(getattr(model, "config", None), NetConfig):
        return TraversabilityNet(model.config, {k: np.asarray(v) for k, v in flat().items()})
    raise TypeError(f"expected a TraversabilityNet (load_weights) or a ShallowNet/DeepNet, got {type(model).__name__}")


CHECKSUM_KEY = "tensors_sha256"


def tensors_sha256(tensors: dict) -> str:
    """Hex sha256 over every tensor, by name in sorted order: name, dtype, shape, then the raw bytes."""
    import hashlib

    h = hashlib.sha256()
    for name in sorted(tensors):
        t = np.ascontiguousarray(tensors[name])
        h.update(f"{name}\0{t.dtype.str}\0{t.shape}\0".encode())
        h.update(t.tobytes())
    return h.hexdigest()


def save_weights(path: str | os.PathLike, model, metadata: dict | None = None) -> Path:
    """Write ``model`` to a safetensors file (flat float32 tensors of :func:`param_shapes`'s shapes, e.g. the
    ``(3, 3, 1, C)`` kernels, + JSON metadata), atomically. No pickle.

    ``metadata`` is merged over the model's own; ``mode`` and ``modes`` default to the config's, and
    ``resolution_m`` is always the config's. The file is world-readable (``0o666`` before the umask).
    """
    from safetensors.numpy import save_file

    net = as_model(model)
    meta = {**net.metadata, **(metadata or {})}
    meta.setdefault("mode", net.config.modes[0])
    meta.setdefault("modes", list(net.config.modes))
    meta["resolution_m"] = net.config.resolution_m
    tensors = {k: np.ascontiguousarray(np.asarray(v, dtype=np.float32)) for k, v in net.params.items()}
    meta[CHECKSUM_KEY] = tensors_sha256(tensors)
    header = {"format": FORMAT, "config": net.config.to_json()}
    header.update({k: json.dumps(v, sort_keys=True) for k, v in meta.items()})
    path = Path(path)
    with atomic_path(path, mode=0o666) as tmp:  # safetensors creates the file 0600; weights must be world-readable
        save_file(tensors, str(tmp), metadata=header)
    return path


def read_safetensors(path: Path, what: str) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """``(metadata, {name: array})`` of a safetensors file; ``ValueError`` naming ``path`` as not a readable ``what``."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="numpy") as f:
            return f.metadata() or {}, {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise ValueError(f"{path}: not a readable {what} ({err})") from None


def load_weights(path: str | os.PathLike) -> TraversabilityNet:
    """Read a weights file written by :func:`save_weights` (float32 tensors, e.g. ``(3, 3, 1, C)`` kernels); a
    clear ``ValueError`` if it is not one.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: unreadable or truncated file, another format, bad metadata, tensors that are not the
            config's parameters (names, float32 shapes), non-finite values, or tensors that do not match the
            file's ``tensors_sha256`` (a file without that key, written before it existed, is not checked).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"traversability weights {path} do not exist (train with `m4jax train`)")
    header, tensors = read_safetensors(path, "safetensors weights file")
    if header.get("format") != FORMAT:
        raise ValueError(f"{path}: metadata format is {header.get('format')!r}, expected {FORMAT!r}; "
                         "not an m4jax traversability weights file")
    try:
        config = NetConfig.from_json(header["config"])
        meta = {k: json.loads(v) for k, v in header.items() if k not in ("format", "config")}
    except (KeyError, ValueError, TypeError) as err:
        raise ValueError(f"{path}: bad metadata ({err})") from None
    want = meta.get(CHECKSUM_KEY)
    if want is not None and want != tensors_sha256(tensors):
        raise ValueError(f"{path}: the tensors do not match the file's {CHECKSUM_KEY} (the file was changed or "
                         "corrupted after it was written); re-train or restore it")
    expected = param_shapes(config)
    if set(tensors) != set(expected):
        raise ValueError(f"{path}: tensors {sorted(tensors)} do not match the {config.arch!r} net's "
                         f"parameters {sorted(expected)}")
    for k, shape in expected.items():
        t = tensors[k]
        if tuple(t.shape) != shape or t.dtype != np.float32:
            raise ValueError(f"{path}: tensor {k!r} is {t.dtype}{tuple(t.shape)}, expected float32{shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"{path}: tensor {k!r} has non-finite values")
    return TraversabilityNet(config, tensors, meta)


def weights_path(mode: str, variant: str = "") -> Path | None:
    """Where the shipped weights for ``mode`` live: ``models/traversability_<mode>[_<variant>].safetensors``
    (``None`` when there is no ``models`` folder)."""
    from m4jax._paths import data_dir

    try:
        return data_dir("models") / f"traversability_{mode}{'_' + variant if variant else ''}.safetensors"
    except FileNotFoundError:
        return None


@functools.lru_cache(maxsize=8)
def default_model(mode: str = "drive", variant: str = "") -> TraversabilityNet | None:
    """The shipped net for ``mode``, or ``None`` when none is shipped (callers fall back to classical).

    ``variant="deep"`` picks the optional deeper net (``traversability_<mode>_deep.safetensors``) where shipped.
    Cached per ``(mode, variant)``; ``default_model.cache_clear()`` re-reads the files.
    """
    path = weights_path(mode, variant) if variant else weights_path(mode)
    if path is None or not path.is_file():
        return None
    return load_weights(path)

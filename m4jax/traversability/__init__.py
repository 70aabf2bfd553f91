"""Traversability: a score in [0, 1] per cell and ground mode (1 = easy, < threshold = forbidden).

``classical_traversability`` is the geometric fallback (slope, step, roughness); the learned net scores maps
with :func:`predict` where shipped weights exist (:func:`default_model`). Modules, one concern each:

* :mod:`~m4jax.traversability.config` -- :class:`NetConfig`, parameter names and shapes, initial values;
* :mod:`~m4jax.traversability.forward` -- the pure forward pass (per-cell hazard, patch readout);
* :mod:`~m4jax.traversability.weights` -- :class:`TraversabilityNet`, safetensors files, shipped weights;
* :mod:`~m4jax.traversability.predict` -- scoring maps and patches;
* :mod:`~m4jax.traversability.resample` -- maps at other resolutions than the net's (resolution-aware inference);
* :mod:`~m4jax.traversability.data` -- label datasets, the seed split, synthetic labels, the compact format;
* :mod:`~m4jax.traversability.metrics` -- ROC-AUC, calibration, the classical baseline per patch;
* :mod:`~m4jax.traversability.train` -- the training loop (``m4jax train``), with
  :mod:`~m4jax.traversability.checkpoint`;
* :mod:`~m4jax.traversability.modules` -- optional Flax NNX modules (nothing else imports Flax).
"""

from m4jax.traversability.classical import ClassicalParams, classical_traversability
from m4jax.traversability.config import NetConfig
from m4jax.traversability.predict import predict, predict_layers, predict_patches
from m4jax.traversability.weights import TraversabilityNet, default_model, load_weights, save_weights, weights_path

__all__ = [
    "SOURCES", "ClassicalParams", "NetConfig", "TraversabilityNet", "classical_traversability", "default_model",
    "default_traversability", "load_weights", "predict", "predict_layers", "predict_patches", "save_weights",
    "traversability_source", "weights_path",
]


SOURCES = ("net", "classical")
"""Scorers :func:`default_traversability` can use: the shipped net (where one exists for the layer) or the
classical score."""


def _check_source(source: str) -> None:
    if source not in SOURCES:
        raise ValueError(f"traversability source must be one of {', '.join(SOURCES)}, got {source!r}")


def default_traversability(height, grid, layers, source: str = "net") -> dict:
    """``{layer: (H, W) score}`` for ``height`` ``(H, W)`` on ``grid``: with ``source="net"`` each named layer (ground
    mode) is scored by the shipped net where its weights exist (:func:`default_model`; any map resolution,
    :mod:`~m4jax.traversability.resample`), else by the classical score; ``source="classical"``: the classical
    score for every layer."""
    import jax.numpy as jnp

    _check_source(source)
    out = {}
    classical = None
    for name in dict.fromkeys(layers):
        model = default_model(name) if source == "net" else None
        if model is not None:
            out[name] = jnp.asarray(predict(model, height, grid.resolution))
        else:
            if classical is None:
                classical = classical_traversability(height, grid.resolution)
            out[name] = classical
    return out


def traversability_source(layer: str, source: str = "net") -> str:
    """Which scorer :func:`default_traversability` uses for ``layer`` with ``source``: ``"net (<file name>)"`` or
    ``"classical"``."""
    _check_source(source)
    path = weights_path(layer) if source == "net" else None
    return f"net ({path.name})" if path is not None and path.is_file() else "classical"

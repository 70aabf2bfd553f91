"""Scoring maps and patches with a trained net: :func:`predict` (``(H, W)`` heights -> scores in [0, 1]).

Inference runs the pure forward pass (:mod:`m4jax.traversability.forward`) on a weights file's arrays with
JAX alone (no Flax). ``model`` arguments take a :class:`~m4jax.traversability.weights.TraversabilityNet`
(:func:`~m4jax.traversability.weights.load_weights`, :func:`~m4jax.traversability.weights.default_model`) or
an NNX module of :mod:`m4jax.traversability.modules`.
"""

from __future__ import annotations

import functools
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.traversability.config import NetConfig
from m4jax.traversability.forward import hazard, patch_logprob
from m4jax.traversability.resample import Lattice, lattice, to_map, to_net
from m4jax.traversability.weights import as_model


@functools.partial(jax.jit, static_argnames=("config", "headings", "reduce_min", "lat", "fill"))
def _predict(params, config: NetConfig, height, valid, headings: tuple[int, ...], reduce_min: bool,
             invalid_value, lat: Lattice, fill: bool = True):
    """Jitted core of :func:`predict`: ``(H, W)`` heights and validity -> ``(K, modes, H, W)`` scores, with
    ``K = 1`` when ``reduce_min`` (minimum score over ``headings``), else ``len(headings)``; ``lat`` places the
    map on the net's lattice (:mod:`m4jax.traversability.resample`); ``fill`` fills invalid cells' heights from
    valid neighbours first."""
    h = height.astype(jnp.float32)
    # Invalid cells: fill with the mean of valid cells within the receptive field (then the global mean),
    # so holes neither read as cliffs nor leak NaN; their own output is set to ``invalid_value``.
    vf = valid.astype(jnp.float32)
    mean_all = jnp.sum(jnp.where(valid, h, 0.0)) / jnp.maximum(jnp.sum(vf), 1.0)
    h0 = jnp.where(valid, h - mean_all, 0.0)
    if fill:  # static: skipped (with its window sums) when every cell is valid
        r = max(1, math.ceil(config.receptive_radius * lat.net_res / lat.map_res))  # the field in map cells
        win = 2 * r + 1
        s = jax.lax.reduce_window(h0, 0.0, jax.lax.add, (win, win), (1, 1), "SAME")
        n = jax.lax.reduce_window(vf, 0.0, jax.lax.add, (win, win), (1, 1), "SAME")
        h0 = jnp.where(valid, h0, jnp.where(n > 0, s / jnp.maximum(n, 1.0), 0.0))
    hz = hazard(params, config, to_net(h0, lat)[None], headings, reduce_max=reduce_min)[0]  # (H', W', K, modes)
    score = jnp.clip(jnp.transpose(jnp.exp(-hz), (2, 3, 0, 1)), 0.0, 1.0)  # (K, modes, H', W')
    return jnp.where(valid, to_map(score, lat), invalid_value)


def _prepare(model, height, resolution, valid_mask):
    """Check and convert :func:`predict`'s inputs: ``(net, params, heights (H, W) f32, valid (H, W) bool,
    the map's lattice on the net's resolution)``."""
    net = as_model(model)
    h = np.asarray(height)
    if h.ndim != 2 or min(h.shape) < 1:
        raise ValueError(f"height must be a 2-D (H, W) array, got shape {h.shape}")
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
    if valid_mask is None:
        valid = np.isfinite(h)
        if not valid.all():
            raise ValueError(f"height has {int((~valid).sum())} non-finite cells; pass valid_mask "
                             "(False where unknown) to score around them")
    else:
        valid = np.asarray(valid_mask, dtype=bool)
        if valid.shape != h.shape:
            raise ValueError(f"valid_mask has shape {valid.shape}, height has {h.shape}")
        valid = valid & np.isfinite(h)
    h = np.where(valid, h, 0.0).astype(np.float32)
    lat = lattice(tuple(h.shape), float(resolution), float(net.config.resolution_m))
    params = {k: jnp.asarray(v) for k, v in net.params.items()}
    return net, params, h, valid, lat


def predict(model, height, resolution: float, valid_mask=None, *, mode: str | None = None,
            headings: Literal["free", "all", "forward"] = "free", invalid_value: float = 0.0) -> jax.Array:
    """Traversability score in [0, 1] per cell for one ground mode.

    Args:
        model: a :class:`TraversabilityNet` (:func:`load_weights`, :func:`default_model`) or an NNX module.
        height: ``(H, W)`` heights in metres (rows = y, cols = x). Constant offsets do not matter.
        resolution: cell size of ``height`` in metres; a map at another resolution than the net's is scored on
            the net's lattice (heights sampled bilinearly) and each map cell takes the lowest score of the net
            cells inside it (:mod:`m4jax.traversability.resample`).
        valid_mask: ``(H, W)`` bool, ``False`` where the height is unknown; those cells score
            ``invalid_value`` and their heights are filled from valid neighbours. ``None``: all must be finite.
        mode: which ground mode's output (default: the net's first).
        headings: ``"free"`` -> ``(H, W)``, the minimum over the 4 axis headings (orientation-free);
            ``"forward"`` -> ``(H, W)`` for travel along +x only; ``"all"`` -> ``(8, H, W)``, one map per heading
            in the planner's ``DIRS`` order (diagonals approximate, see :mod:`m4jax.traversability.forward`).
    """
    net, params, h, valid, lat = _prepare(model, height, resolution, valid_mask)
    if mode is None:
        mi = 0
    elif mode in net.config.modes:
        mi = net.config.modes.index(mode)
    else:
        raise KeyError(f"the net has modes {net.config.modes}, not {mode!r}")
    ks, red = {"free": ((0, 2, 4, 6), True), "forward": ((0,), False), "all": (tuple(range(8)), False)}[headings]
    out = _predict(params, net.config, jnp.asarray(h), jnp.asarray(valid), ks, red,
                   jnp.float32(invalid_value), lat, fill=not bool(valid.all()))
    out = out[:, mi]
    return out if headings == "all" else out[0]


def predict_layers(model, height, resolution: float, valid_mask=None, **kw) -> dict[str, jax.Array]:
    """``{mode: (H, W) score}`` for every ground mode of the net (the planner's ``traversability`` dict)."""
    net = as_model(model)
    return {m: predict(net, height, resolution, valid_mask, mode=m, **kw) for m in net.config.modes}


@functools.partial(jax.jit, static_argnames=("config",))
def _patch_prob(params, config, patches):
    """``(B, P, P)`` patches -> ``(B, modes)`` probability that each start pose is traversable."""
    return jnp.exp(patch_logprob(params, config, patches))


def predict_patches(model, patches, batch: int = 4096) -> np.ndarray:
    """``(N, P, P)`` label patches (heading along +x) -> ``(N, modes)`` probability each start pose is traversable."""
    net = as_model(model)
    patches = np.asarray(patches, dtype=np.float32)
    if patches.ndim != 3 or patches.shape[1:] != (net.config.patch_cells,) * 2:
        raise ValueError(f"patches must be (N, {net.config.patch_cells}, {net.config.patch_cells}), "
                         f"got {patches.shape}")
    params = {k: jnp.asarray(v) for k, v in net.params.items()}
    out = []
    for i in range(0, len(patches), batch):
        chunk = patches[i : i + batch]
        n = len(chunk)
        if n < batch and len(patches) > batch:  # keep one compiled shape
            chunk = np.concatenate([chunk, np.zeros((batch - n,) + chunk.shape[1:], np.float32)])
        out.append(np.asarray(_patch_prob(params, net.config, jnp.asarray(chunk)))[:n])
    return np.concatenate(out) if out else np.zeros((0, len(net.config.modes)), np.float32)

"""Terrain crops and patches: a rotated square of terrain around a start pose, sampled so heading = +x.

A crop is what one rollout drives on and, cut to its centre, the dataset patch. Crop sample ``[i, j]`` sits at
local ``(u, v) = (xs[j], xs[i])`` (u forward along the heading, v to the left; ``xs`` are the sample offsets
in metres, e.g. :func:`m4jax.sim.model.hfield_xy`), i.e. world ``p + R(yaw) (u, v)``; heights come from the
terrain by :func:`m4jax.grid.bilinear` (edge cells clamp). Terrain arrays follow :mod:`m4jax.grid`:
``height[row=y, col=x]``, cell centres at ``(col + 0.5) * res``.

Both a jax version (runs on the device inside the batched rollout) and a float64 numpy version (the reference,
used by C MuJoCo rollouts and for rebuilding patches) are here; they agree to float32 rounding.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.grid import bilinear


def crop_np(height: np.ndarray, res: float, x: float, y: float, yaw: float, xs: np.ndarray) -> np.ndarray:
    """``(n, n)`` float64 crop of ``height (H, W)`` (metres, cell size ``res``) around world ``(x, y)`` with
    heading ``yaw``, sampled at the ``(n,)`` offsets ``xs`` (m) along and across the heading."""
    u, v = np.meshgrid(xs, xs)  # u varies along axis 1 (forward), v along axis 0 (left)
    c, s = np.cos(yaw), np.sin(yaw)
    px = x + c * u - s * v
    py = y + s * u + c * v
    return bilinear(np.asarray(height, np.float64), (0.0, 0.0), res, px, py, xp=np)


def crop_jax(height: jax.Array, res: float, x, y, yaw, xs: np.ndarray) -> jax.Array:
    """jax twin of :func:`crop_np`: ``(n, n)`` float32 from ``height (H, W)`` (jit/vmap-able)."""
    u, v = np.meshgrid(xs, xs)
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    px = x + c * u - s * v
    py = y + s * u + c * v
    return bilinear(height, (0.0, 0.0), res, px, py, xp=jnp)


def patch_from_crop(crop, patch_cells: int, xp=np):
    """The centre ``(..., P, P)`` of crops ``(..., n, n)`` minus the height at each crop's centre (mean of the 4
    (or 1) central samples). ``ValueError`` unless ``P <= n`` with the parity of ``n``."""
    n = crop.shape[-1]
    if patch_cells > n or (n - patch_cells) % 2:
        raise ValueError(f"patch_cells={patch_cells} must be <= crop size {n} with the same parity")
    a = (n - patch_cells) // 2
    patch = crop[..., a : a + patch_cells, a : a + patch_cells]
    m = n // 2
    if n % 2:
        centre = crop[..., m, m]
    else:
        centre = crop[..., m - 1 : m + 1, m - 1 : m + 1].mean(axis=(-1, -2))
    return patch - centre[..., None, None]

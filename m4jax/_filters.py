"""Small jitted window filters shared by traversability, costmaps and mapping post-processing."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def disc_offsets(radius_cells: float) -> np.ndarray:
    """``(K, 2)`` int ``(drow, dcol)`` offsets inside a disc of ``radius_cells`` (always includes ``(0, 0)``)."""
    k = int(np.floor(radius_cells))
    dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
    inside = dr**2 + dc**2 <= radius_cells**2 + 1e-9
    return np.stack([dr[inside], dc[inside]], axis=-1)


def _window(x: jax.Array, k: int, op, init) -> jax.Array:
    """Separable (2k+1)^2 square window reduction with edge padding by ``init`` (max/min)."""
    if k <= 0:
        return x
    return jax.lax.reduce_window(x, init, op, (2 * k + 1, 2 * k + 1), (1, 1), "SAME")


def max_filter(x: jax.Array, k: int) -> jax.Array:
    """``(H, W)`` -> ``(H, W)``: max over a ``(2k+1, 2k+1)`` square window; cells outside the map do not count."""
    return _window(x, k, jax.lax.max, -jnp.inf)


def min_filter(x: jax.Array, k: int) -> jax.Array:
    """``(H, W)`` -> ``(H, W)``: min over a ``(2k+1, 2k+1)`` square window; cells outside the map do not count."""
    return _window(x, k, jax.lax.min, jnp.inf)


def disc_max(x: jax.Array, radius_cells: float, outside: float = -np.inf) -> jax.Array:
    """``(H, W)`` -> ``(H, W)``: max over a disc of ``radius_cells`` around each cell; cells outside the map read
    as ``outside`` (default: they do not count).

    The disc is taken row by row (a 1-D window max per distinct half-width, then a vertical shift), so the cost
    grows with the radius, not its square; a radius beyond the map's diagonal gives the same answer as the
    diagonal itself (every disc then covers the whole map and reaches past its edge), so it is clamped there.
    """
    h, w = x.shape[-2:]
    radius_cells = min(float(radius_cells), float(np.hypot(h, w)) + 1.0)
    offs = disc_offsets(radius_cells)
    k = int(np.abs(offs).max()) if len(offs) else 0
    half = {}  # drow -> largest |dcol| in the disc (each row of the disc is one contiguous run)
    for dr, dc in offs:
        half[int(dr)] = max(half.get(int(dr), 0), abs(int(dc)))
    pad = jnp.pad(x, k, constant_values=outside)
    rows = {hw: _window_1d(pad, hw) for hw in sorted(set(half.values()))}
    out = jnp.full_like(x, -jnp.inf)
    for dr, hw in half.items():
        out = jnp.maximum(out, jax.lax.dynamic_slice(rows[hw], (k + dr, k), (h, w)))
    return out


def _window_1d(x: jax.Array, half: int) -> jax.Array:
    """Max over ``2 half + 1`` cells along the last axis (positions past the ends do not count)."""
    if half <= 0:
        return x
    return jax.lax.reduce_window(x, -jnp.inf, jax.lax.max, (1, 2 * half + 1), (1, 1), "SAME")


def box_mean(x: jax.Array, k: int) -> jax.Array:
    """``(H, W)`` float -> ``(H, W)``: mean over a ``(2k+1, 2k+1)`` window, normalised by the number of in-map cells."""
    if k <= 0:
        return x
    s = jax.lax.reduce_window(x, 0.0, jax.lax.add, (2 * k + 1, 2 * k + 1), (1, 1), "SAME")
    return s / _window_counts(x.shape[-2:], k)


def _window_counts(shape, k: int) -> np.ndarray:
    """In-map cell count of each (2k+1)^2 window, computed on the host (shapes are static)."""
    h, w = shape
    rows = np.minimum(np.arange(h) + k, h - 1) - np.maximum(np.arange(h) - k, 0) + 1
    cols = np.minimum(np.arange(w) + k, w - 1) - np.maximum(np.arange(w) - k, 0) + 1
    return (rows[:, None] * cols[None, :]).astype(np.float32)

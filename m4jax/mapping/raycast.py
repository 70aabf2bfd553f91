"""Visibility clearing without marching every ray: a polar table of the lowest ray per direction.

elevation_mapping_cupy marches each point's ray from the sensor in steps of ``res/sqrt(2)`` and, at every step, compares
the ray height with the map (O(points x steps) scattered writes, which contend near the sensor). Here every
ray is a straight line from the sensor, so at horizontal distance ``r`` along azimuth ``theta`` its height is
``z_s + s * r`` with slope ``s = (z_p - z_s) / r_p``. The lowest ray over a cell at ``(r_c, theta_c)`` is the
one of least slope among the rays of that azimuth that end beyond the cell. So:

1. scatter-min each ray's slope into a polar table ``[azimuth bin, range bin of its end point]``;
2. a reverse cumulative min along range gives, per bin, the least slope of rays ending at or beyond it;
3. every map cell reads the least slope over the azimuth bins its width spans (a sparse table over azimuth
   answers that range-min in two reads), two range bins further out (rays must pass the cell, not end in
   it), and gets the lowest ray height over its centre.

Cost O(points + table + cells), all order-independent integer min operations. Approximations: a cell is
treated as the arc of its centre's range and angular width (capped at 31 bins, i.e. within ~0.3 m of the
sensor a cell sees fewer rays than cross it: conservative); the ray height is taken at the cell centre.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

INT_MAX = jnp.iinfo(jnp.int32).max
INT_MIN = jnp.iinfo(jnp.int32).min


def float_key(x: jax.Array) -> jax.Array:
    """Order-preserving map float32 -> int32, any shape (so integer max/min, which are exact, order float values)."""
    bits = jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.int32)
    return jnp.where(bits < 0, bits ^ jnp.int32(0x7FFFFFFF), bits)


def key_float(k: jax.Array) -> jax.Array:
    """Inverse of :func:`float_key`: int32 -> float32, same shape."""
    bits = jnp.where(k < 0, k ^ jnp.int32(0x7FFFFFFF), k)
    return jax.lax.bitcast_convert_type(bits, jnp.float32)


RMQ_LEVELS = 5
"""Sparse-table levels over azimuth: a cell reads up to ``2**RMQ_LEVELS - 1`` azimuth bins (its angular width)."""


def ray_bins(rel, ray_ok: jax.Array, resolution: float, n_azimuth: int, n_range: int):
    """Each ray's polar bin and slope key, for one scatter-min into a flat ``(n_azimuth * n_range + 1,)`` table.

    Args:
      rel: ``(dx, dy, dz)``, three ``(N,)`` columns: point minus sensor position (map frame, metres).
      ray_ok: ``(N,)`` which points cast a ray.
    Returns:
      ``(bin, key)``: int32 ``(N,)`` flat bin ``azimuth * n_range + range`` (``n_azimuth * n_range``, a dummy slot,
      for no ray) and the :func:`float_key` of the ray's slope ``(z_p - z_s) / r_p``.
    """
    dx, dy, dz = rel
    r = jnp.sqrt(dx * dx + dy * dy)
    slope = jnp.clip(dz / jnp.maximum(r, 1e-6), -1e6, 1e6)
    az = _azimuth_bin(dx, dy, n_azimuth)
    kr = jnp.floor(jnp.clip(r / resolution, 0, n_range)).astype(jnp.int32)
    ok = ray_ok & (kr < n_range)
    return jnp.where(ok, az * n_range + kr, n_azimuth * n_range), float_key(slope)


def sparse_table(least: jax.Array) -> jax.Array:
    """Suffix-minimise a polar table of least slopes along range and build a sparse table over azimuth.

    Args:
      least: int32 ``(n_azimuth, n_range)``: per bin the :func:`float_key` of the least slope of the rays that end
        there, ``INT_MAX`` if none.
    Returns:
      int32 ``(RMQ_LEVELS, n_azimuth + 2**RMQ_LEVELS - 1, n_range)`` (azimuth padded cyclically): level ``l``,
      bin ``(a, k)`` holds the key of the least slope of rays with azimuth bin in ``[a, a + 2**l)`` (mod
      ``n_azimuth``) that end in range bin ``>= k``; ``INT_MAX`` if none.
    """
    level = suffix_min(least)
    # cyclic padding along azimuth once, then level l+1 = min of two shifted slices of level l (no rolls)
    pad = (1 << RMQ_LEVELS) - 1
    level = jnp.concatenate([level, level[:pad]], axis=0)  # n_azimuth >= 64 > pad
    rows = level.shape[0]
    levels = [level]
    for lv in range(RMQ_LEVELS - 1):  # spans 1, 2, 4, 8, 16: enough for the <= 31 bins a cell can span
        half = 1 << lv
        level = jnp.minimum(level[:-half], level[half:])
        levels.append(jnp.pad(level, ((0, rows - level.shape[0]), (0, 0)), constant_values=INT_MAX))
    return jnp.stack(levels)  # one array, so a cell's lookup is two gathers whatever its level


SUFFIX_BLOCK = 16


def suffix_min(t: jax.Array) -> jax.Array:
    """``out[a, k] = min(t[a, k:])`` for int32 ``t`` of shape ``(A, K)``, as two small reductions.

    Same result as ``lax.cummin(t, axis=1, reverse=True)``. That one is a reduce-window, which XLA fuses into the
    per-cell lookups of :func:`lowest_ray` and so recomputes for every read; reductions are never fused into their consumers, so here the lookups read two stored minima. Blocks of
    16 along ``K``: the minimum of each suffix inside its block, then the minimum over the blocks after it.
    """
    a, k = t.shape
    b = SUFFIX_BLOCK
    nb = -(-k // b)
    blocks = jnp.pad(t, ((0, 0), (0, nb * b - k)), constant_values=INT_MAX).reshape(a, nb, b)
    j = jnp.arange(b)
    within = jnp.min(jnp.where(j[None, :] >= j[:, None], blocks[:, :, None, :], INT_MAX), axis=-1)  # (a, nb, b)
    i = jnp.arange(nb)
    after = jnp.min(jnp.where(i[None, :] > i[:, None], within[:, None, :, 0], INT_MAX), axis=-1)  # (a, nb)
    return jnp.minimum(within, after[:, :, None]).reshape(a, nb * b)[:, :k]


def _azimuth_bin(dx: jax.Array, dy: jax.Array, n_azimuth: int) -> jax.Array:
    a = (jnp.arctan2(dy, dx) + math.pi) * (n_azimuth / (2 * math.pi))
    return jnp.clip(jnp.floor(a), 0, n_azimuth - 1).astype(jnp.int32)


def cell_half_width_bins(r: jax.Array, resolution: float, n_azimuth: int) -> jax.Array:
    """int32, shape of ``r``: half the angular width of a cell at range ``r`` (m), in azimuth bins, capped by the sparse table."""
    m = jnp.floor(resolution / (2 * jnp.maximum(r, 1e-6)) * (n_azimuth / (2 * math.pi)))
    return jnp.clip(m, 0, (1 << (RMQ_LEVELS - 1)) - 1).astype(jnp.int32)


def lowest_ray(
    table: jax.Array, sensor_xy: jax.Array, sensor_z: jax.Array, shape: tuple[int, int], resolution: float
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Per map cell: the height of the lowest ray passing over its centre.

    A cell at range ``r`` and azimuth bin ``a`` takes the rays of the bins ``a - m .. a + m`` that its width
    spans (``m`` from :func:`cell_half_width_bins`) and that end at least two range bins beyond it.
    ``sensor_xy`` is relative to the window centre. Returns ``(has_ray, z_ray, slope, ux, uy)`` as ``(H, W)``
    arrays, where ``(ux, uy)`` is the horizontal unit direction from the sensor to the cell.
    """
    n_range = table.shape[2]
    n_azimuth = table.shape[1] - ((1 << RMQ_LEVELS) - 1)
    h, w = shape
    xs = (jnp.arange(w, dtype=jnp.float32) + 0.5 - w / 2) * resolution - sensor_xy[0]
    ys = (jnp.arange(h, dtype=jnp.float32) + 0.5 - h / 2) * resolution - sensor_xy[1]
    dx = jnp.broadcast_to(xs[None, :], (h, w))
    dy = jnp.broadcast_to(ys[:, None], (h, w))
    r = jnp.sqrt(dx * dx + dy * dy)
    az = _azimuth_bin(dx, dy, n_azimuth)
    m = cell_half_width_bins(r, resolution, n_azimuth)
    n = 2 * m + 1  # bins [az - m, az + m]
    lo = (az - m) % n_azimuth
    kr = jnp.floor(jnp.clip(r / resolution, 0, n_range)).astype(jnp.int32) + 2
    inside = kr < n_range
    k = jnp.minimum(kr, n_range - 1)
    lv = sum((n >= (1 << j)).astype(jnp.int32) for j in range(1, RMQ_LEVELS))  # floor(log2 n), n <= 31
    span = jnp.left_shift(jnp.int32(1), lv)
    key = jnp.minimum(table[lv, lo, k], table[lv, lo + n - span, k])
    has_ray = inside & (key != INT_MAX)
    slope = jnp.where(has_ray, key_float(key), 0.0)
    z_ray = sensor_z + slope * r
    rs = jnp.maximum(r, 1e-6)
    return has_ray, z_ray, slope, dx / rs, dy / rs


def surface_cos(
    elevation: jax.Array, valid: jax.Array, slope: jax.Array, ux: jax.Array, uy: jax.Array, resolution: float
) -> jax.Array:
    """``(H, W)`` float32 ``|cos|`` of the angle between a ray (horizontal direction ``(ux, uy)``, slope) and the cell normal.

    The normal comes from min-mod differences of the elevation (per axis the smaller one-sided slope, 0 where
    they disagree in sign), so a plateau's edge cell or a lone spike reads as flat and can be cleared, while
    a real slope keeps its normal; an invalid neighbour counts as level with the cell."""
    def nb(dr: int, dc: int) -> jax.Array:  # neighbour (r + dr, c + dc), edge-clamped; slices, no padded copies
        def shift(a):
            if dc:
                a = jnp.concatenate([a[:, 1:], a[:, -1:]], 1) if dc > 0 else jnp.concatenate([a[:, :1], a[:, :-1]], 1)
            if dr:
                a = jnp.concatenate([a[1:], a[-1:]], 0) if dr > 0 else jnp.concatenate([a[:1], a[:-1]], 0)
            return a

        return jnp.where(shift(valid), shift(elevation), elevation)

    def minmod(a: jax.Array, b: jax.Array) -> jax.Array:
        return jnp.where(a * b > 0, jnp.sign(a) * jnp.minimum(jnp.abs(a), jnp.abs(b)), 0.0)

    gx = minmod(nb(0, 1) - elevation, elevation - nb(0, -1)) / resolution
    gy = minmod(nb(1, 0) - elevation, elevation - nb(-1, 0)) / resolution
    dot = -gx * ux - gy * uy + slope
    return jnp.abs(dot) / (jnp.sqrt(1 + slope * slope) * jnp.sqrt(1 + gx * gx + gy * gy))

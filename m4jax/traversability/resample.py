"""Resolution-aware inference: a map at any cell size scored by a net trained at another.

A net's kernels are sized in cells of its training resolution (``NetConfig.resolution_m``), so a map of another
cell size is scored on the net's own lattice and the scores are brought back:

1. **Heights to the net's lattice.** The net's lattice shares the map's corner (cell ``(0, 0)``'s outer corner)
   and covers the whole map (``ceil(H * res / net_res)`` cells a side). Each net cell reads the map's surface at its
   centre by :func:`m4jax.grid.bilinear` (between map cell centres, clamped to the edge cells -- the same edge
   rule as the net's edge-replicated convolutions). A map finer than the net by a factor ``k >= 2`` is first
   box-averaged over a ``(2 floor(k / 2) + 1)``-cell square window, so the point samples do not alias.
2. **Scores back, conservatively.** A map cell scores the *lowest* score of the net cells whose centres lie inside
   it (a cell is as drivable as its worst part: a one-net-cell-wide step edge inside a coarse cell keeps its
   hazard instead of being averaged away); a map cell that holds no net cell centre (map finer than the net)
   takes the score of the net cell that contains its centre. A net cell centred beyond the map's far edge (the
   lattice overhangs when the sizes do not divide) scores nothing.

Both directions are separable (rows, then columns) and their index tables depend only on the shapes and the two
resolutions, so they are computed once on the host (:func:`lattice`) and the resampling runs under jit.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from m4jax._filters import box_mean
from m4jax.grid import bilinear


@dataclasses.dataclass(frozen=True)
class Lattice:
    """How a map of ``map_shape`` cells of ``map_res`` metres sits on a net's lattice of ``net_res`` metres.
    Hashable (a static jit argument)."""

    map_shape: tuple[int, int]
    map_res: float
    net_res: float
    net_shape: tuple[int, int]
    """Net-lattice cells covering the map, ``(ceil(H res / net_res), ceil(W res / net_res))``."""
    prefilter: int
    """Box-filter radius (map cells) applied before sampling; 0 unless the map is at least 2x finer."""

    @property
    def identity(self) -> bool:
        """True where the map is already on the net's lattice (no resampling)."""
        return self.net_shape == self.map_shape and abs(self.map_res / self.net_res - 1.0) < 1e-6

    def owner(self, axis: int) -> np.ndarray:
        """``(net_shape[axis],)`` int: the map cell (along ``axis``) that holds each net cell's centre;
        ``map_shape[axis]`` (no cell) for a centre beyond the map's far edge."""
        j = np.arange(self.net_shape[axis])
        return np.minimum(np.floor((j + 0.5) * self.net_res / self.map_res), self.map_shape[axis]).astype(np.int32)

    def container(self, axis: int) -> np.ndarray:
        """``(map_shape[axis],)`` int: the net cell (along ``axis``) that contains each map cell's centre."""
        i = np.arange(self.map_shape[axis])
        return np.clip(np.floor((i + 0.5) * self.map_res / self.net_res), 0, self.net_shape[axis] - 1).astype(np.int32)


@functools.lru_cache(maxsize=64)
def lattice(map_shape: tuple[int, int], map_res: float, net_res: float) -> Lattice:
    """The :class:`Lattice` of a ``map_shape`` map of ``map_res`` m cells for a net trained at ``net_res`` m."""
    ratio = map_res / net_res
    shape = (int(map_shape[0]), int(map_shape[1]))
    if abs(ratio - 1.0) < 1e-6:
        net_shape = shape
    else:  # a hair of tolerance so that 0.1 / 0.05 * H is exactly 2H, not 2H + 1
        net_shape = (max(1, math.ceil(shape[0] * ratio - 1e-6)), max(1, math.ceil(shape[1] * ratio - 1e-6)))
    k = net_res / map_res
    prefilter = int(round(k)) // 2 if k >= 2.0 - 1e-6 else 0
    return Lattice(shape, float(map_res), float(net_res), net_shape, prefilter)


def to_net(height: jax.Array, lat: Lattice) -> jax.Array:
    """``(H, W)`` map heights -> ``(H', W')`` heights on the net's lattice (jit-able; step 1 of the module docstring)."""
    if lat.identity:
        return height
    if lat.prefilter:
        height = box_mean(height, lat.prefilter)
    ys = (jnp.arange(lat.net_shape[0], dtype=jnp.float32) + 0.5) * lat.net_res
    xs = (jnp.arange(lat.net_shape[1], dtype=jnp.float32) + 0.5) * lat.net_res
    yy, xx = jnp.meshgrid(ys, xs, indexing="ij")
    return bilinear(height, (0.0, 0.0), lat.map_res, xx, yy, xp=jnp)


def _back_axis(score: jax.Array, lat: Lattice, axis: int) -> jax.Array:
    """Min over the net cells owned by each map cell along ``axis`` (of the last two), else the containing cell's."""
    n_map = lat.map_shape[axis]
    owner, cont = lat.owner(axis), lat.container(axis)
    moved = jnp.moveaxis(score, score.ndim - 2 + axis, 0)  # (n_net, ...)
    # a net cell centred beyond the map's edge has owner n_map: segment_min drops it
    seg = jax.ops.segment_min(moved, jnp.asarray(owner), num_segments=n_map, indices_are_sorted=True)
    has = np.bincount(owner, minlength=n_map + 1)[:n_map] > 0
    if not has.all():
        fill = moved[jnp.asarray(cont)]
        seg = jnp.where(jnp.asarray(has).reshape((-1,) + (1,) * (moved.ndim - 1)), seg, fill)
    return jnp.moveaxis(seg, 0, score.ndim - 2 + axis)


def to_map(score: jax.Array, lat: Lattice) -> jax.Array:
    """``(..., H', W')`` scores on the net's lattice -> ``(..., H, W)`` on the map (jit-able; step 2)."""
    if lat.identity:
        return score
    return _back_axis(_back_axis(score, lat, 1), lat, 0)

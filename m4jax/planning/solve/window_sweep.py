"""The line sweep over a batch of tile windows that both ``"tiles"`` batch relaxations use (:mod:`.tiles` and
:mod:`.tiles_lattice`), and the moves each sweep reads."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve.relax import INF

_IDX = {d: i for i, d in enumerate(DIRS)}
# Row sweeps read the line just updated at column offsets -1, 0, +1 (directions (dr, -1), (dr, 0), (dr, 1));
# column sweeps work on transposed windows, where the same offsets are rows -1, 0, +1.
_ROW_DIRS = {1: ((1, -1), (1, 0), (1, 1)), -1: ((-1, -1), (-1, 0), (-1, 1))}
_COL_DIRS = {1: ((-1, 1), (0, 1), (1, 1)), -1: ((-1, -1), (0, -1), (1, -1))}


def _along(a, k: int):
    """``a[..., j + k]`` along the last axis, inf beyond the ends."""
    if k == 0:
        return a
    fill = jnp.full(a.shape[:-1] + (abs(k),), INF, a.dtype)
    return jnp.concatenate([a[..., k:], fill], -1) if k > 0 else jnp.concatenate([fill, a[..., :k]], -1)


def _sweep(x, w3, reverse: bool, unroll: bool = False):
    """One Gauss-Seidel sweep over the lines (axis 1) of a batch of windows ``x`` (P, S, M, S); line r reads
    line r+1 (reverse) or r-1, at positions -1, 0, +1 with weights ``w3`` = three (P, S, M, S) arrays.

    A step takes line r of every window (and mode) as one flat vector. Its reads at +-1 cross into the next
    window or mode only from halo positions, whose weights are inf, so they never count; halo lines (0 and
    S-1) are never written, and the first line read is the halo itself."""
    p, s = x.shape[:2]
    w_lo, w_mid, w_hi = w3

    def line(a, r):
        return jax.lax.dynamic_index_in_dim(a, r, axis=1, keepdims=False).reshape(-1)

    def body(i, c):
        out, prev = c
        r = s - 2 - i if reverse else 1 + i
        y = jnp.minimum(line(x, r), jnp.minimum(jnp.minimum(line(w_lo, r) + _along(prev, -1), line(w_mid, r) + prev),
                                                line(w_hi, r) + _along(prev, 1)))
        return jax.lax.dynamic_update_index_in_dim(out, y.reshape(p, *x.shape[2:]), r, 1), y

    first = (x[:, s - 1] if reverse else x[:, 0]).reshape(-1)
    return jax.lax.fori_loop(0, s - 2, body, (x, first), unroll=unroll)[0]

"""Pieces every schedule of :func:`m4jax.planning.solve.solve_value` shares: the morph relaxation, the
fixed-point loop of the whole-map schedules, and the order of a tile's neighbours in the ``"tiles"`` keys."""

from __future__ import annotations

import jax
import jax.numpy as jnp

INF = jnp.inf

KEY_ORDER = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
"""The neighbours ``(d_tile_row, d_tile_col)`` in the order a ``"tiles"`` batch's ``(P, 9)`` keys list them, after
each tile's own key (the XLA path and the GPU kernel both)."""


def relax_switches(v, switch, base=None, pairs=None):
    """``min(base, min_b switch[:, b] + v[b])`` (``base`` defaults to ``v``): one morph relaxation at every cell.

    Args:
        v: ``(M, H, W)`` values.
        switch: ``(M, M, H, W)`` switch costs a -> b (inf = forbidden).
        base: optional ``(M, H, W)`` values to take the minimum with instead of ``v``.
        pairs: optional static ``((a, b), ...)``: the only switches that can be finite (``Lattice.switch_pairs``);
            the others are not read.
    Returns:
        ``(M, H, W)``. Written as M elementwise terms rather than a reduction over the mode axis (XLA's CPU
        reduce over a small axis is much slower).
    """
    out = v if base is None else base
    if pairs is not None:
        rows = [out[a] for a in range(v.shape[0])]
        for a, b in pairs:
            rows[a] = jnp.minimum(rows[a], switch[a, b] + v[b])
        return jnp.stack(rows)
    for b in range(v.shape[0]):
        out = jnp.minimum(out, switch[:, b] + v[b][None])
    return out


def iterate(step, v0, max_rounds: int):
    """Apply ``step(v, k)`` (round ``k``) from ``v0`` (``(M, H, W)`` float32, or any array ``step`` keeps the
    shape of) until a round changes nothing, bit for bit, or ``max_rounds`` rounds ran. Returns ``(v, rounds)``;
    rounds (int32 ``()``) counts the last, unchanged round too."""

    def cond(c):
        _, changed, k = c
        return changed & (k < max_rounds)

    def body(c):
        v, _, k = c
        nv = step(v, k)
        return nv, jnp.any(nv != v), k + 1

    v, _, rounds = jax.lax.while_loop(cond, body, (v0, jnp.array(True), jnp.array(0)))
    return v, rounds

"""The ``"scan"`` schedule: every sweep fully parallel, by associative (min, +) scans.

Along each of the 8 directions a whole line is one recurrence ``d_i = min(v_i, w_i + d_{i+1})``, whose maps
``x -> min(a, b + x)`` compose associatively, so ``jax.lax.associative_scan`` solves all lines at once in log
depth; diagonals run on a skewed copy where they become columns. A round is the 8 directions, each followed by a
morph relaxation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve.relax import INF, iterate, relax_switches


def _compose(x, y):
    """(min, +) composition for a reverse scan: y is the outer (earlier) map, x the inner accumulated one."""
    ax, bx = x
    ay, by = y
    return jnp.minimum(ay, by + ax), by + bx


def _relax_axis(v, w, axis: int, reverse: bool):
    """``d_i = min(v_i, w_i + d_{i+1})`` along ``axis`` (or from i-1 when not reverse), all lines at once."""
    a, _ = jax.lax.associative_scan(_compose, (v, w), reverse=reverse, axis=axis)
    return a


def _skew(x, anti: bool):
    """Shift row r by r (or -r) so diagonals become columns: ``(..., H, W) -> (..., H, W + H - 1)``, inf-padded."""
    h, w = x.shape[-2:]
    pad = [(0, 0)] * (x.ndim - 2) + [(0, 0), (0, h - 1)]
    xp = jnp.pad(x, pad, constant_values=INF)
    rows = jnp.arange(h)
    shifts = rows if anti else (h - 1 - rows)
    return jax.vmap(lambda row, s: jnp.roll(row, s, axis=-1), in_axes=(-2, 0), out_axes=-2)(xp, shifts)


def _unskew(x, w: int, anti: bool):
    """Inverse of :func:`_skew`: ``(..., H, W + H - 1) -> (..., H, W)``."""
    h = x.shape[-2]
    rows = jnp.arange(h)
    shifts = rows if anti else (h - 1 - rows)
    back = jax.vmap(lambda row, s: jnp.roll(row, -s, axis=-1), in_axes=(-2, 0), out_axes=-2)(x, shifts)
    return back[..., :w]


def _round_scan(v, move, switch, lattice=None):
    """One round: the 8 directions in ``DIRS`` order, each followed by a morph relaxation; ``v``: (M, H, W). With a
    ``lattice``, each direction scans only the layers whose moves along it can be finite."""
    h, w = v.shape[-2:]
    pairs = None if lattice is None else lattice.sweep_order()
    for d in range(len(DIRS)):
        layers = None if lattice is None else [a for a in range(v.shape[0]) if d in lattice.move_dirs[a]]
        if layers is None or len(layers) == v.shape[0]:
            v = _direction(v, move[:, d], d, w)
        elif layers:
            sub = _direction(jnp.stack([v[a] for a in layers]), jnp.stack([move[a, d] for a in layers]), d, w)
            rows = [v[a] for a in range(v.shape[0])]
            for i, a in enumerate(layers):
                rows[a] = sub[i]
            v = jnp.stack(rows)
        v = relax_switches(v, switch, pairs=pairs)
    return v


def _direction(v, wd, d: int, w: int):
    """Relax ``v`` (n, H, W) along direction ``d`` with weights ``wd`` (n, H, W)."""
    dr, dc = DIRS[d]
    if dr == 0:  # along rows: V[c] from V[c + dc]
        return _relax_axis(v, wd, axis=2, reverse=dc > 0)
    if dc == 0:
        return _relax_axis(v, wd, axis=1, reverse=dr > 0)
    # (dr, dc) diagonal: on the skewed grid the neighbour is in the same column, next row
    anti = dr != dc
    vs = _relax_axis(_skew(v, anti), _skew(wd, anti), axis=1, reverse=dr > 0)
    return jnp.minimum(v, _unskew(vs, w, anti))


def solve_scan(move, switch, v0, max_rounds: int, lattice=None):
    """Rounds of :func:`_round_scan` from ``v0`` until one changes nothing (or ``max_rounds`` ran).

    Args:
        move: ``(M, 8, H, W)`` move costs; switch: ``(M, M, H, W)`` switch costs (inf = forbidden).
        v0: ``(M, H, W)`` float32 initial values (morphs already relaxed once).
        lattice: optional static :class:`~m4jax.planning.lattice.Lattice` (skips what it rules out).
    Returns:
        ``(value (M, H, W), rounds)``.
    """
    return iterate(lambda v, k: _round_scan(v, move, switch, lattice), v0, max_rounds)

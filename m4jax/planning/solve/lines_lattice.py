"""The ``"lines"`` schedule on a graph with a static :class:`~m4jax.planning.lattice.Lattice`: the same rounds of
four Gauss-Seidel line sweeps as :mod:`.lines`, each sweep over only the layers that have a move in it.

A heading layer moves along one direction (two with reverse), so it has a move in two of the four sweeps at most
(an E/W heading in none of the row sweeps). Per sweep pair the layers are laid out on a line in an order where
the first sweep's layers and the second's are each one contiguous range (``[first only, both, second only,
neither]``): a sweep step is then one fused (min, +) over that range, as in :mod:`.lines`, on fewer cells. The
swap between row and column lines re-orders the layer blocks for the other pair at no extra cost. After each
pair, the lattice's switch pairs are relaxed in its ``sweep_order`` (Gauss-Seidel: up to four turns settle in
one pass). The fixed point is the same as :mod:`.lines`'s; what the lattice rules out must be inf.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve.relax import INF, iterate

_SWEEP_DIRS = (((1, -1), (1, 0), (1, 1)), ((-1, -1), (-1, 0), (-1, 1)), ((-1, 1), (0, 1), (1, 1)),
               ((-1, -1), (0, -1), (1, -1)))
"""The three moves of each sweep (rows down, rows up, columns right, columns left), at line offsets -1, 0, +1."""
_IDX = {d: i for i, d in enumerate(DIRS)}


@dataclasses.dataclass(frozen=True)
class _PairLayout:
    """Layer order on the lines of one sweep pair and the block ranges each sweep relaxes."""

    order: tuple[int, ...]
    first: tuple[int, int]
    second: tuple[int, int]
    pairs: tuple[tuple[int, int], ...]
    """The lattice's ``sweep_order`` switch pairs, as block positions in ``order``."""


def _layout(lattice, i_first: int, i_second: int) -> _PairLayout:
    def active(i):
        return {a for a in range(lattice.n_layers) if any(_IDX[d] in lattice.move_dirs[a] for d in _SWEEP_DIRS[i])}

    a, b = active(i_first), active(i_second)
    rest = set(range(lattice.n_layers)) - a - b
    order = tuple(sorted(a - b)) + tuple(sorted(a & b)) + tuple(sorted(b - a)) + tuple(sorted(rest))
    pos = {layer: i for i, layer in enumerate(order)}
    n_a_only = len(a - b)
    return _PairLayout(order, (0, len(a)), (n_a_only, n_a_only + len(b)),
                       tuple((pos[x], pos[y]) for x, y in lattice.sweep_order()))


def _to_lines(x, axis_lines: int):
    """``(L, H, W)`` -> ``(n_lines, L * K)`` (1 = row lines, 2 = column lines)."""
    x = jnp.moveaxis(x, axis_lines, 0)
    return x.reshape(x.shape[0], -1)


def _weights(move, switch, rows: _PairLayout, cols: _PairLayout):
    """Per sweep its three weight arrays ``(n_lines, n_range * K)`` over its layer range; per pair the switch
    weights ``(n_lines, K)`` of its pairs."""
    _, _, h, w = move.shape
    r, c = jnp.arange(h)[:, None], jnp.arange(w)[None, :]
    on_map = jnp.stack([(r + dr >= 0) & (r + dr < h) & (c + dc >= 0) & (c + dc < w) for dr, dc in DIRS])
    move = jnp.where(on_map[None], move, INF)  # line reads roll around the line ends: off-map moves must be inf
    out = []
    for i, (lay, rng, axis) in enumerate(((rows, rows.first, 1), (rows, rows.second, 1), (cols, cols.first, 2),
                                          (cols, cols.second, 2))):
        layers = list(lay.order[rng[0]:rng[1]])
        if not layers:
            out.append(())
            continue
        out.append(tuple(_to_lines(jnp.stack([move[a, _IDX[d]] for a in layers]), axis) for d in _SWEEP_DIRS[i]))
    sw = []
    for lay, axis in ((rows, 1), (cols, 2)):
        sw.append(tuple(_to_lines(switch[lay.order[x], lay.order[y]][None], axis) for x, y in lay.pairs))
    return tuple(out), tuple(sw)


def _sweep_pair(v, w_first, w_second, sw, lay: _PairLayout, k: int):
    """The descending sweep over ``lay.first``'s layers and the ascending one over ``lay.second``'s, interleaved
    in one loop as in :func:`.lines._sweep_pair`, then the switch pairs."""
    n = v.shape[0]
    inf1 = jnp.full((1,), INF, v.dtype)

    def relax(out, r, r_from, first, w3, rng):
        a0, a1 = rng[0] * k, rng[1] * k
        x = jax.lax.dynamic_index_in_dim(out, r, keepdims=False)[a0:a1]
        nxt = jnp.where(first, INF, jax.lax.dynamic_index_in_dim(out, r_from, keepdims=False)[a0:a1])
        left, right = jnp.concatenate([inf1, nxt[:-1]]), jnp.concatenate([nxt[1:], inf1])
        lo, mid, hi = (jax.lax.dynamic_index_in_dim(a, r, keepdims=False) for a in w3)
        y = jnp.minimum(x, jnp.minimum(jnp.minimum(lo + left, mid + nxt), hi + right))
        return jax.lax.dynamic_update_slice(out, y[None], (r, a0))

    def body(i, out):
        first = i == 0
        if w_first:
            out = relax(out, n - 1 - i, jnp.minimum(n - i, n - 1), first, w_first, lay.first)
        if w_second:
            out = relax(out, i, jnp.maximum(i - 1, 0), first, w_second, lay.second)
        return out

    if w_first or w_second:
        v = jax.lax.fori_loop(0, n, body, v)
    blocks = [v[:, a * k : (a + 1) * k] for a in range(v.shape[1] // k)]
    for (a, b), s_ab in zip(lay.pairs, sw):
        blocks[a] = jnp.minimum(blocks[a], s_ab + blocks[b])
    return jnp.concatenate(blocks, axis=1)


def _swap(x, src: tuple[int, ...], dst: tuple[int, ...], one):
    """Row lines ``(H, L*W)`` in layer order ``src`` <-> column lines ``(W, L*H)`` in order ``dst``: one 2-D
    transpose per layer, inside a one-trip loop (see :func:`.lines._isolated_swap`)."""
    m = len(src)
    n, k = x.shape[0], x.shape[1] // m
    pos = {layer: i for i, layer in enumerate(src)}

    def swap(f):
        f = f.reshape(n, m * k)
        return jnp.concatenate([f[:, pos[a] * k : (pos[a] + 1) * k].T for a in dst], axis=1).reshape(-1)

    return jax.lax.fori_loop(0, one, lambda _, f: swap(f), x.reshape(-1)).reshape(k, m * n)


def solve_lines_lattice(move, switch, v0, max_rounds: int, lattice):
    """Rounds of four sweeps from ``v0`` until one changes nothing (or ``max_rounds`` ran), skipping what
    ``lattice`` rules out.

    Args:
        move: ``(L, 8, H, W)``; switch: ``(L, L, H, W)`` (inf = forbidden); v0: ``(L, H, W)`` float32 initial values.
        lattice: the graph's static :class:`~m4jax.planning.lattice.Lattice`.
    Returns:
        ``(value (L, H, W), rounds)``.
    """
    m, _, h, w = move.shape
    rows, cols = _layout(lattice, 0, 1), _layout(lattice, 2, 3)
    (w_dn, w_up, w_rt, w_lt), (sw_rows, sw_cols) = _weights(move, switch, rows, cols)

    def round_(x, it):
        one = jnp.minimum(it, 0) + 1
        x = _sweep_pair(x, w_dn, w_up, sw_rows, rows, w)
        x = _swap(x, rows.order, cols.order, one)
        x = _sweep_pair(x, w_rt, w_lt, sw_cols, cols, h)
        return _swap(x, cols.order, rows.order, one)

    x0 = _to_lines(jnp.stack([v0[a] for a in rows.order]), 1)
    x, rounds = iterate(round_, x0, max_rounds)
    v = jnp.moveaxis(x.reshape(h, m, w), 0, 1)  # (L, H, W) in rows.order
    inv = [rows.order.index(a) for a in range(m)]
    return jnp.stack([v[i] for i in inv]), rounds

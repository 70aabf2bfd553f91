"""The ``"lines"`` schedule: Gauss-Seidel (min, +) sweeps over whole map lines.

A round is four sweeps - rows down, rows up, columns right, columns left. A sweep visits the lines one after
another (``lax.fori_loop``) and relaxes each line from the line just updated by its three moves into it (straight
and both diagonals); morphs are relaxed once per pair of sweeps over the whole array. One sweep carries a value
along any path that stays inside its 90-degree cone, however long, so the rounds needed grow with the number of
cone changes along the optimal path, not with its length.

Layout: a sweep works on flat lines ``(n_lines, M * K)``, each line the M modes' K cells laid end to end. Reads
at +-1 roll around the line ends and across modes; every such move points off the map, and off-map moves are
forced to inf (:func:`_line_weights`), so they never count.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve.relax import INF, iterate


def _to_lines(x, axis_lines: int):
    """``(M, H, W)`` -> flat lines ``(n_lines, M * K)``: one line per index of ``axis_lines`` (1 = rows,
    2 = columns), each the M modes' cells laid end to end."""
    x = jnp.moveaxis(x, axis_lines, 0)  # (n, M, K)
    return x.reshape(x.shape[0], -1)


def _from_lines(x, m: int, axis_lines: int):
    """Inverse of :func:`_to_lines`, as a pure transpose (slicing would make XLA write the scan's output
    strided)."""
    return jnp.moveaxis(x.reshape(x.shape[0], m, -1), 0, axis_lines)


def _swap_lines(x, m: int):
    """Row lines ``(H, M*W)`` <-> column lines ``(W, M*H)``: one plain 2-D transpose per mode (which XLA's CPU
    backend does fast on a scan's output, unlike one 3-D transpose)."""
    k = x.shape[1] // m
    return jnp.concatenate([x[:, i * k : (i + 1) * k].T for i in range(m)], axis=1)


def _line_weights(move, switch):
    """Costs of the four line sweeps, arranged once per solve as contiguous ``(n_lines, M*K)`` arrays: per sweep
    the weights to the neighbour at k-1, k, k+1 on the line just updated, and for the first sweep of each pair
    the switch costs a -> a+delta (delta = 1..M-1)."""
    m, _, h, w = move.shape
    idx = {d: i for i, d in enumerate(DIRS)}
    # Line reads roll around the line ends; moves that leave the map must weigh inf for that to be harmless.
    # The costmap already makes them inf; enforce it so any user-supplied graph is solved as scipy would.
    r, c = jnp.arange(h)[:, None], jnp.arange(w)[None, :]
    on_map = jnp.stack([(r + dr >= 0) & (r + dr < h) & (c + dc >= 0) & (c + dc < w) for dr, dc in DIRS])
    move = jnp.where(on_map[None], move, INF)
    sweeps = []
    for axis, dirs in ((1, ((1, -1), (1, 0), (1, 1))), (1, ((-1, -1), (-1, 0), (-1, 1))),
                       (2, ((-1, 1), (0, 1), (1, 1))), (2, ((-1, -1), (0, -1), (1, -1)))):
        nb = tuple(_to_lines(move[:, idx[d]], axis) for d in dirs)
        sweeps.append((nb, ()))
    for i, axis in ((0, 1), (2, 2)):  # one morph pass per sweep pair (see _sweep_pair): its layout's switches
        sw = tuple(
            _to_lines(jnp.stack([switch[a, (a + delta) % m] for a in range(m)]), axis) for delta in range(1, m)
        )
        sweeps[i] = (sweeps[i][0], sw)
    return sweeps


def _sweep_pair(v, w_dn, w_up, k: int):
    """Two Gauss-Seidel sweeps over lines, descending and ascending, interleaved in one loop (step i relaxes
    line n-1-i from the line after it and line i from the line before, each by its three moves), then one
    relaxation across modes over the whole array.

    ``v``: ``(n_lines, M*K)`` in the flat layout of :func:`_to_lines`; ``k``: cells per mode on a line. Morphs are
    relaxed once per pair rather than per line: a value that crosses a morph continues in the next sweep. Lines
    are written in place by a ``fori_loop``, neighbours read as shifted slices, and the line a step reads from is
    read back from the array rather than carried. Each sweep still visits its lines in order, so each still
    carries a value along its whole cone; where they cross, each reads what the other wrote (any order of
    monotone relaxations is valid)."""
    (d_lo, d_mid, d_hi), sw = w_dn
    (u_lo, u_mid, u_hi), _ = w_up
    n = v.shape[0]
    inf1 = jnp.full((1,), INF, v.dtype)

    def relax(out, r, r_from, first, lo, mid, hi):
        x, lo, mid, hi = (jax.lax.dynamic_index_in_dim(a, r, keepdims=False) for a in (out, lo, mid, hi))
        nxt = jnp.where(first, INF, jax.lax.dynamic_index_in_dim(out, r_from, keepdims=False))  # none before line 0
        left, right = jnp.concatenate([inf1, nxt[:-1]]), jnp.concatenate([nxt[1:], inf1])
        y = jnp.minimum(x, jnp.minimum(jnp.minimum(lo + left, mid + nxt), hi + right))
        return jax.lax.dynamic_update_index_in_dim(out, y, r, 0)

    def body(i, out):
        first = i == 0
        out = relax(out, n - 1 - i, jnp.minimum(n - i, n - 1), first, d_lo, d_mid, d_hi)
        return relax(out, i, jnp.maximum(i - 1, 0), first, u_lo, u_mid, u_hi)

    out = jax.lax.fori_loop(0, n, body, v)
    for delta, s_d in enumerate(sw, start=1):
        out = jnp.minimum(out, s_d + jnp.roll(out, -delta * k, axis=1))
    return out


def _isolated_swap(x, m: int, one):
    """:func:`_swap_lines` inside a one-trip while loop (``one`` is a traced 1). The loop boundary keeps the
    transpose out of the fusion with the sweep that produced ``x``; fused, XLA's CPU backend lays the scan output
    out for the transpose and every scan step writes strided."""
    n, k = x.shape[0], x.shape[1] // m
    # Carried flat: the loop's carry must keep one shape, and (H, M*W) -> (W, M*H) changes it.
    flat = jax.lax.fori_loop(0, one, lambda _, f: _swap_lines(f.reshape(n, m * k), m).reshape(-1), x.reshape(-1))
    return flat.reshape(k, m * n)


def _round_lines(x, pre, m: int, one):
    """One round of four sweeps, from row lines ``(H, M*W)`` to row lines."""
    down, up, right, left = pre
    h, w = x.shape[0], x.shape[1] // m
    x = _sweep_pair(x, down, up, k=w)
    x = _isolated_swap(x, m, one)
    x = _sweep_pair(x, right, left, k=h)
    return _isolated_swap(x, m, one)


def solve_lines(move, switch, v0, max_rounds: int):
    """Rounds of four sweeps from ``v0`` until one changes nothing (or ``max_rounds`` ran).

    Args:
        move: ``(M, 8, H, W)`` move costs; switch: ``(M, M, H, W)`` switch costs (inf = forbidden).
        v0: ``(M, H, W)`` float32 initial values (morphs already relaxed once).
    Returns:
        ``(value (M, H, W), rounds)``.
    """
    m = move.shape[0]
    pre = _line_weights(move, switch)
    v, rounds = iterate(lambda x, k: _round_lines(x, pre, m, jnp.minimum(k, 0) + 1), _to_lines(v0, 1), max_rounds)
    return _from_lines(v, m, 1), rounds

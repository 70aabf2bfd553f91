"""Exact cost-to-go over (mode, cell) by Gauss-Seidel (min, +) sweeps: value iteration without a heap.

``value[m, r, c]`` is the least energy from state (m, r, c) to the goal. It is the unique fixed point of

    V[m, c] = min( min_d move[m, d, c] + V[m, c + d],  min_b switch[m, b, c] + V[b, c] ),  V[goal] = 0,

reached from V = inf by monotone relaxation; since all costs are >= 0 the fixed point is the shortest-path
distance (what Dijkstra computes). Three schedules, same fixed point:

* ``"lines"`` (default on CPU): a round is four sweeps - rows up, rows down, columns right, columns left. A
  sweep visits lines one after another (``lax.fori_loop``) and relaxes each line from the line just updated
  (three moves: straight and both diagonals) and then across modes, so one sweep carries a value along any
  path that stays inside its 90-degree cone, however long. Rounds needed ~ number of cone changes along
  the optimal path (a handful on terrain), not one per cell as in a plain wavefront.
* ``"scan"`` (default on non-GPU accelerators below 1024^2 cells): every sweep is fully parallel. Along each
  of the 8 directions a whole line is one (min, +) recurrence d_i = min(v_i, w_i + d_{i+1}) whose maps
  x -> min(a, b + x) compose associatively, so ``jax.lax.associative_scan`` solves all lines at once in log
  depth (diagonals on a skewed copy). REFERENCE §4 explains why sequential line scans are the GPU anti-pattern.
* ``"tiles"`` (default on GPUs, and for maps of 384^2 cells or more on the CPU): the map cut into tiles (32 x 32;
  24 x 24 with the GPU kernel), relaxed a batch at a time in order of the least value a move into them would
  improve (:mod:`m4jax.planning.tiled`); on cluttered maps, where whole-map sweeps need a round per turn of the
  winding optimal paths while nearly every cell keeps changing, it settles the map outward from the goal (2-7x
  faster at 512^2-2048^2 on the CPU; 2.7-32x faster than ``"scan"`` on an H100).
All stop when nothing changes any more (bit-exact), so the result does not depend on a tolerance, and all
three reach the same fixed point.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from m4jax.planning.costmap import DIRS

INF = jnp.inf


def _to_lines(x, axis_lines: int):
    """(M, H, W) -> flat lines: one line per index of ``axis_lines`` (1 = rows, 2 = columns), each line the
    M modes' cells laid end to end: (n_lines, M * K). Neighbour reads roll around the line ends and across
    modes, but every such move points off the map, so its weight is already inf in the graph."""
    x = jnp.moveaxis(x, axis_lines, 0)  # (n, M, K)
    return x.reshape(x.shape[0], -1)


def _from_lines(x, m: int, axis_lines: int):
    """Inverse of :func:`_to_lines`: a pure transpose (no slicing, which would make XLA write the scan's
    output strided; measured several times slower on CPU)."""
    return jnp.moveaxis(x.reshape(x.shape[0], m, -1), 0, axis_lines)


def _swap_lines(x, m: int):
    """Row lines (H, M*W) <-> column lines (W, M*H): one plain 2-D transpose per mode. XLA's CPU backend
    does these fast on a scan's output, where a single 3-D transpose made it ~2.5x slower (measured)."""
    k = x.shape[1] // m
    return jnp.concatenate([x[:, i * k : (i + 1) * k].T for i in range(m)], axis=1)


def _line_weights(move, switch):
    """Pre-arrange costs for the four line sweeps, once per solve, as contiguous (n_lines, M*K) arrays: the
    weights to the neighbour at k-1, k, k+1 on the line just updated, and switch costs a -> a+delta."""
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

    ``v``: (n_lines, M*K) in the flat layout of :func:`_to_lines`. Morphs are relaxed once per pair rather
    than per line: a value that crosses a morph simply continues in the next sweep. Lines are written in
    place by a ``fori_loop``, neighbours read as shifted slices (12-15 % faster on the CPU than ``lax.scan``
    with ``jnp.roll``), and the line a step reads from is read back from the array rather than carried
    (XLA copied the carried lines every step: 15 % faster at 256^2, 7 % at 512^2, same values). Each sweep
    still visits its lines in order, so each still carries a value along its whole cone; where they cross,
    each reads what the other wrote (any order of monotone relaxations is valid). Half the loop trips of two
    sweeps: 12 % faster at 256^2, within +-5 % on the scenarios (measured)."""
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
    """:func:`_swap_lines` inside a one-trip while loop (``one`` is a traced 1). Fused with the sweep that
    produced ``x``, XLA's CPU backend lays the scan output out for the transpose and every scan step then
    writes strided: a round took ~2x longer (measured at 1024^2). The loop boundary keeps them apart."""
    n, k = x.shape[0], x.shape[1] // m
    # Carried flat: the loop's carry must keep one shape, and (H, M*W) -> (W, M*H) changes it.
    flat = jax.lax.fori_loop(0, one, lambda _, f: _swap_lines(f.reshape(n, m * k), m).reshape(-1), x.reshape(-1))
    return flat.reshape(k, m * n)


def _round_lines(x, pre, m: int, one):
    """One round of four sweeps, from row lines (H, M*W) to row lines."""
    down, up, right, left = pre
    h, w = x.shape[0], x.shape[1] // m
    x = _sweep_pair(x, down, up, k=w)
    x = _isolated_swap(x, m, one)
    x = _sweep_pair(x, right, left, k=h)
    return _isolated_swap(x, m, one)


def relax_switches(v, switch, base=None):
    """min(base, min_b switch[:, b] + v[b]) (base defaults to v): one morph relaxation at every cell.

    Written as M elementwise terms: XLA's CPU reduce over the small mode axis took 37 ms at 1024^2 where
    this takes 2 ms (measured)."""
    out = v if base is None else base
    for b in range(v.shape[0]):
        out = jnp.minimum(out, switch[:, b] + v[b][None])
    return out


# ---- fully parallel schedule -------------------------------------------------------------------------


def _compose(x, y):
    """(min, +) composition for a reverse scan: y is the outer (earlier) map, x the inner accumulated one."""
    ax, bx = x
    ay, by = y
    return jnp.minimum(ay, by + ax), by + bx


def _relax_axis(v, w, axis: int, reverse: bool):
    """d_i = min(v_i, w_i + d_{i+1}) along ``axis`` (or from i-1 when not reverse), all lines at once."""
    a, _ = jax.lax.associative_scan(_compose, (v, w), reverse=reverse, axis=axis)
    return a


def _skew(x, anti: bool):
    """Shift row r by r (or -r) so diagonals become columns: (..., H, W) -> (..., H, W + H - 1), inf-padded."""
    h, w = x.shape[-2:]
    pad = [(0, 0)] * (x.ndim - 2) + [(0, 0), (0, h - 1)]
    xp = jnp.pad(x, pad, constant_values=INF)
    rows = jnp.arange(h)
    shifts = rows if anti else (h - 1 - rows)
    return jax.vmap(lambda row, s: jnp.roll(row, s, axis=-1), in_axes=(-2, 0), out_axes=-2)(xp, shifts)


def _unskew(x, w: int, anti: bool):
    h = x.shape[-2]
    rows = jnp.arange(h)
    shifts = rows if anti else (h - 1 - rows)
    back = jax.vmap(lambda row, s: jnp.roll(row, -s, axis=-1), in_axes=(-2, 0), out_axes=-2)(x, shifts)
    return back[..., :w]


def _round_scan(v, move, switch):
    h, w = v.shape[-2:]
    for d, (dr, dc) in enumerate(DIRS):
        wd = move[:, d]
        if dr == 0:  # along rows: V[c] from V[c + dc]
            v = _relax_axis(v, wd, axis=2, reverse=dc > 0)
        elif dc == 0:
            v = _relax_axis(v, wd, axis=1, reverse=dr > 0)
        else:  # (dr, dc) diagonal: on the skewed grid the neighbour is in the same column, next row
            anti = dr != dc
            vs = _relax_axis(_skew(v, anti), _skew(wd, anti), axis=1, reverse=dr > 0)
            v = jnp.minimum(v, _unskew(vs, w, anti))
        v = relax_switches(v, switch)
    return v


# ---- driver -------------------------------------------------------------------------------------------


@partial(jax.jit, static_argnames=("method", "max_rounds", "tile", "batch"))
def solve_value(move, switch, goal_value, *, method: str = "lines", max_rounds: int = 100_000,
                tile: int | None = None, batch: int | None = None):
    """Cost-to-go from an initial value array (0 at goal states, inf elsewhere).

    Args:
        move: ``(M, 8, H, W)`` move costs, inf = forbidden.
        switch: ``(M, M, H, W)`` switch costs, inf = forbidden.
        goal_value: ``(M, H, W)`` initial values (0 at the goal states, inf elsewhere; other finite
            values act as exit costs).
        method: ``"lines"``, ``"scan"`` or ``"tiles"`` (see module docstring).
    Returns:
        ``(value, rounds)``; rounds == max_rounds means it stopped before converging. For ``"tiles"``,
        rounds counts tile batches; ``tile`` (side, cells; default 32, 24 with the GPU kernel) and ``batch``
        (tiles relaxed at once) tune it.
    """
    if method == "tiles":
        from m4jax.planning.tiled import solve_tiles

        return solve_tiles(move, switch, goal_value, tile=tile, batch=batch, max_iters=max_rounds)
    m = move.shape[0]
    v0 = jnp.asarray(goal_value, jnp.float32)
    v0 = relax_switches(v0, switch)
    if method == "lines":
        pre = _line_weights(move, switch)
        step = lambda x, k: _round_lines(x, pre, m, jnp.minimum(k, 0) + 1)  # noqa: E731
        to, back = (lambda v: _to_lines(v, 1)), (lambda x: _from_lines(x, m, 1))
    elif method == "scan":
        step = lambda v, k: _round_scan(v, move, switch)  # noqa: E731
        to = back = lambda v: v
    else:
        raise ValueError(f"unknown method {method!r}; use 'lines', 'scan' or 'tiles'")
    v0 = to(v0)

    def cond(c):
        _, changed, k = c
        return changed & (k < max_rounds)

    def body(c):
        v, _, k = c
        nv = step(v, k)
        return nv, jnp.any(nv != v), k + 1

    v, _, rounds = jax.lax.while_loop(cond, body, (v0, jnp.array(True), jnp.array(0)))
    return back(v), rounds


TILES_MIN_CELLS = 384 * 384
"""From this many cells per mode on, the CPU default is ``"tiles"`` (measured on the 2-core VM: ``"lines"``
is 2-5x faster on the 160 x 240 scenarios and as fast or faster at 256^2, ``"tiles"`` 1.4x faster at 512^2,
2-3x at 1024^2, 7x at 2048^2; BENCHMARKS.md, planner-cpu)."""


GPU_TILES_MIN_CELLS = 1024 * 1024
"""From this many cells per mode on, the default on accelerators other than GPUs is ``"tiles"`` (XLA line loops
unrolled; H100 figures: 55 vs 164 ms ``"scan"`` at 1024^2, 133 vs 1214 ms at 2048^2). On GPUs ``"tiles"`` (with
the Pallas kernel of :mod:`._tile_kernel`) is the default at every size: H100, one run of ``m4jax bench planner``
on the same graphs (BENCHMARKS.md, planner-gpu), 2.2 vs 10.1 ms ``"scan"`` at 256^2, 4.2 vs 34.4 at 512^2, 10.0 vs
173 at 1024^2, 23.4 vs 1226 at 2048^2 and 0.8-1.9 vs 5.1-15.0 ms on the four scenarios (an older kernel
default; later A/B runs at 1024^2: + ``lean`` 10.66 -> 8.76 ms, the current default 7.95 vs 8.93 ms)."""


def default_method(shape_hw: tuple[int, int] | None = None) -> str:
    """The schedule used when none is given: on the CPU ``"lines"`` below ``TILES_MIN_CELLS`` cells and
    ``"tiles"`` from there on; on GPUs ``"tiles"``; on other accelerators ``"scan"`` below ``GPU_TILES_MIN_CELLS``
    and ``"tiles"`` from there."""
    cells = 0 if shape_hw is None else shape_hw[0] * shape_hw[1]
    if jax.default_backend() == "gpu":
        return "tiles"
    if jax.default_backend() != "cpu":
        return "tiles" if cells >= GPU_TILES_MIN_CELLS else "scan"
    return "tiles" if cells >= TILES_MIN_CELLS else "lines"


def goal_values(shape_mhw, goal_rc, goal_modes_mask):
    """(M, H, W) array: 0 at (m, goal) for modes in the mask, inf elsewhere. Works under vmap/jit."""
    m, h, w = shape_mhw
    rr = jnp.arange(h)[:, None] == goal_rc[0]
    cc = jnp.arange(w)[None, :] == goal_rc[1]
    at_goal = (rr & cc)[None] & jnp.asarray(goal_modes_mask)[:, None, None]
    return jnp.where(at_goal, 0.0, INF).astype(jnp.float32)

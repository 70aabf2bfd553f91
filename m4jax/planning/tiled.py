"""Exact cost-to-go by tile-ordered relaxation: the ``"tiles"`` schedule of :func:`m4jax.planning.solve_value`.

The map is cut into ``T x T`` tiles. A tile is *pending* while one of its cells can be improved by one move
into a neighbouring tile (its one-cell halo); its key is the least such improved value. Each iteration takes
the ``P`` pending tiles with the smallest keys (no heap: one ``top_k`` over the tile keys), relaxes all of
them at once with the same four Gauss-Seidel cone sweeps as ``"lines"`` (rows down/up, columns right/left,
then morphs), writes their interiors back and marks the neighbours that a new value can improve
(:func:`_ring_gain`). The loop ends when no tile is pending, i.e. every tile is at its fixed point given its halo:
the global fixed point, the exact shortest-path values (all costs >= 0), bit-for-bit independent of the
order in which tiles were taken.

Why: on cluttered maps the optimal paths wind, and whole-map sweeps need one round per turn of the path
while almost every cell changes in every round (the value of everything downstream of a winding corridor
keeps improving). Taking tiles in key order settles the map roughly outward from the goal, like Dijkstra
at tile granularity, so most tiles are relaxed only a few times, and the batch keeps every step wide enough
to vectorise.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve import relax_switches

KEY_ORDER = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
"""The neighbours in the order a batch's (P, 9) keys list them, after each tile's own key."""

INF = jnp.inf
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


def _morph(x, sw):
    """x[m] = min(x[m], switch[m -> m+d] + x[m+d]) for every d; x: (P, S, M, S), sw: M-1 arrays like x."""
    for d, s_d in enumerate(sw):
        x = jnp.minimum(x, s_d + jnp.roll(x, -(d + 1), axis=2))
    return x


def _local_round(x, wr, wc, swr, swc, unroll: bool = False):
    """Rows down, rows up, (transpose) columns right, columns left, (transpose back); x: (P, S, M, S)."""
    x = _morph(_sweep(x, wr[0], True, unroll), swr)
    x = _morph(_sweep(x, wr[1], False, unroll), swr)
    x = jnp.swapaxes(x, 1, 3)
    x = _morph(_sweep(x, wc[0], True, unroll), swc)
    x = _morph(_sweep(x, wc[1], False, unroll), swc)
    return jnp.swapaxes(x, 1, 3)


def _best_step(x, w8, sw):
    """Per interior cell, the best one-step value min_d (move_d + x[nbr_d]), min_b (switch + x[b]): one
    Jacobi step over the whole batch, no sequential loop. The window is at its local fixed point iff this is
    >= x on the interior. ``w8``: the eight move weights in row layout, in ``DIRS`` order. Returns
    (best, x) on the interior, (P, T, M, T) each."""
    s = x.shape[1]
    inner = lambda a, dr=0, dc=0: a[:, 1 + dr : s - 1 + dr, :, 1 + dc : s - 1 + dc]  # noqa: E731
    best = None
    for (dr, dc), wd in zip(DIRS, w8):
        term = inner(wd) + inner(x, dr, dc)
        best = term if best is None else jnp.minimum(best, term)
    xi = inner(x)
    for d, s_d in enumerate(sw):
        best = jnp.minimum(best, inner(s_d) + jnp.roll(xi, -(d + 1), axis=2))
    return best, xi


def _prepare(move, switch, tile: int):
    """Weights of every tile's window (one-cell halo, inf at halo positions), tile-major (nT, S, M, S) with
    lines on axis 1, so a batch of tiles is one gather of whole blocks."""
    m, _, h, w = move.shape
    t, s = tile, tile + 2
    ny, nx = -(-h // t), -(-w // t)
    # No off-map masking needed (unlike "lines", nothing wraps): a move off the map reads a halo or padding
    # cell, whose value stays inf because its own weights are inf.
    pad = ((0, ny * t - h), (0, nx * t - w))  # to whole tiles only (none for maps of whole tiles)
    mv = jnp.pad(move, ((0, 0), (0, 0)) + pad, constant_values=INF)  # (M, 8, Hp, Wp)
    interior = np.zeros((s, s), bool)
    interior[1:-1, 1:-1] = True

    def halo_axis(a, axis):  # (..., n*t, ...) -> (..., n, S, ...): each tile's rows plus its neighbours' edge rows
        n = a.shape[axis] // t
        core = a.reshape(a.shape[:axis] + (n, t) + a.shape[axis + 1 :])
        edge = lambda k: jax.lax.index_in_dim(core, k, axis=axis + 1, keepdims=True)  # noqa: E731  (..., n, 1, ...)
        off = jnp.full(core.shape[:axis] + (1, 1) + core.shape[axis + 2 :], INF, core.dtype)
        before = jnp.concatenate([off, jax.lax.slice_in_dim(edge(t - 1), 0, n - 1, axis=axis)], axis=axis)
        after = jnp.concatenate([jax.lax.slice_in_dim(edge(0), 1, n, axis=axis), off], axis=axis)
        return jnp.concatenate([before, core, after], axis=axis + 1)

    def halos(a):  # (M, Hp, Wp) -> (M, ny, S, nx, S): each tile with its one-cell halo, slices only
        return halo_axis(halo_axis(a, 1), 3)

    def windows(a, win=None):  # -> (nT, S lines, M, S), halo positions inf: slices and reshapes, no gather
        win = jnp.where(interior[:, None, :], halos(a) if win is None else win, INF)
        return jnp.transpose(win, (1, 3, 2, 0, 4)).reshape(ny * nx, s, m, s)

    def transposed(win):  # column sweeps: the same window with rows and columns swapped
        return jnp.swapaxes(win, 1, 3)

    raw = [halos(mv[:, i]) for i in range(len(DIRS))]
    w8 = tuple(windows(None, win) for win in raw)  # row layout, DIRS order (row sweeps use 6 of them)
    ring = []  # the halo cells' own weights of the moves into the tile, per side (see _ring_gain), (nT, M, S) each
    for side, dirs in _RING_DIRS.items():
        for d in dirs:
            win = raw[_IDX[d]]  # halo not masked
            if side in ("top", "bottom"):
                line = win[:, :, 0 if side == "top" else s - 1]  # (M, ny, nx, S)
                ring.append(jnp.transpose(line, (1, 2, 0, 3)).reshape(ny * nx, m, s))
            else:
                line = win[..., 0 if side == "left" else s - 1]  # (M, ny, S, nx)
                ring.append(jnp.transpose(line, (1, 3, 0, 2)).reshape(ny * nx, m, s))
    wc = tuple(tuple(transposed(w8[_IDX[d]]) for d in _COL_DIRS[k]) for k in (1, -1))
    sw = [windows(jnp.pad(jnp.stack([switch[a, (a + d) % m] for a in range(m)]), ((0, 0),) + pad,
                          constant_values=INF)) for d in range(1, m)]  # (M, Hp, Wp) each
    return w8, wc, tuple(sw), tuple(transposed(a) for a in sw), jnp.stack(ring, axis=1), ny, nx


# Per side of a window, the moves from its halo cells into the tile: top row (1, dc), bottom row (-1, dc), left
# column (dr, 1), right column (dr, -1), for offsets -1, 0, 1 along the side.
_RING_DIRS = {
    "top": ((1, -1), (1, 0), (1, 1)),
    "bottom": ((-1, -1), (-1, 0), (-1, 1)),
    "left": ((-1, 1), (0, 1), (1, 1)),
    "right": ((-1, -1), (0, -1), (1, -1)),
}


def _ring_gain(x0, x, ring):
    """Per side, the halo cells (neighbours' edge cells) that the relaxed tile can improve by one move into it.

    A neighbour at its fixed point can only leave it through a cell next to the values that just changed, so it
    needs relaxing again iff one of its cells in this halo improves in one step: ``min_d w_d(h) + x(h + d) <
    x0(h)``. That keeps a neighbour that merely saw new, but no better, values from being relaxed again (most of
    the work when neighbours were marked by any value that dropped). Returns ``{side: (P, S)}``, the improved
    value where the halo cell improves (min over modes), else inf; ``x0``, ``x``: (P, S, M, S) before/after,
    ``ring``: (P, 12, M, S) from :func:`_prepare`."""
    s = x.shape[1]
    lines = {  # (halo line before, the tile's line next to it after), each (P, M, S) along the side
        "top": (x0[:, 0], x[:, 1]),
        "bottom": (x0[:, s - 1], x[:, s - 2]),
        "left": (jnp.swapaxes(x0[..., 0], 1, 2), jnp.swapaxes(x[..., 1], 1, 2)),
        "right": (jnp.swapaxes(x0[..., s - 1], 1, 2), jnp.swapaxes(x[..., s - 2], 1, 2)),
    }
    gain = {}
    for k, (side, (halo, inner)) in enumerate(lines.items()):
        cand = None
        for o in (-1, 0, 1):  # the move's offset along the side
            term = ring[:, 3 * k + o + 1] + _along(inner, o)
            cand = term if cand is None else jnp.minimum(cand, term)
        gain[side] = jnp.min(jnp.where(cand < halo, cand, INF), axis=1)
    return gain


def _neighbour_keys(gain, s: int):
    """The new key each of the eight neighbours gets from :func:`_ring_gain` (the corners belong to two sides)."""
    mid = slice(1, s - 1)
    lo, hi = 0, s - 1
    g = gain
    return {
        (-1, 0): jnp.min(g["top"][:, mid], axis=1),
        (1, 0): jnp.min(g["bottom"][:, mid], axis=1),
        (0, -1): jnp.min(g["left"][:, mid], axis=1),
        (0, 1): jnp.min(g["right"][:, mid], axis=1),
        (-1, -1): jnp.minimum(g["top"][:, lo], g["left"][:, lo]),
        (-1, 1): jnp.minimum(g["top"][:, hi], g["right"][:, lo]),
        (1, -1): jnp.minimum(g["bottom"][:, lo], g["left"][:, hi]),
        (1, 1): jnp.minimum(g["bottom"][:, hi], g["right"][:, hi]),
    }


def _neighbours(ny: int, nx: int):
    """Index of each tile's neighbour (dr, dc) in the tile grid, ``nT`` (an all-inf dummy) off the grid."""
    ty, tx = np.divmod(np.arange(ny * nx), nx)
    out = {}
    for da in (-1, 0, 1):
        for db in (-1, 0, 1):
            ok = (ty + da >= 0) & (ty + da < ny) & (tx + db >= 0) & (tx + db < nx)
            out[(da, db)] = np.where(ok, (ty + da) * nx + tx + db, ny * nx)
    return out


def _window(vt, idx, nb):
    """The (P, S, M, S) windows of tiles ``idx`` from interiors ``vt`` (nT+1, T, M, T) and their neighbours'
    edges (only the edge cells are gathered)."""
    t = vt.shape[1]
    g = lambda k: nb[k][idx]  # noqa: E731
    last, first = t - 1, 0
    mid = jnp.concatenate([vt[g((0, -1)), :, :, last:], vt[idx], vt[g((0, 1)), :, :, :1]], axis=-1)  # (P, T, M, S)
    top = jnp.concatenate([vt[g((-1, -1)), last, :, last:], vt[g((-1, 0)), last], vt[g((-1, 1)), last, :, :1]], axis=-1)
    bot = jnp.concatenate([vt[g((1, -1)), first, :, last:], vt[g((1, 0)), first], vt[g((1, 1)), first, :, :1]], axis=-1)
    return jnp.concatenate([top[:, None], mid, bot[:, None]], axis=1)


KERNEL_DEFAULT = {"fused": True, "select": True, "shuffle": True, "depth": 4, "bulk": True, "steps": 4, "lean": True,
                  "lean_test": True, "tau_iters": 10, "inner": 4, "relaxed": True, "compact": True, "gpu_count": True}
"""The kernel variant used on GPUs (see _tile_kernel). H100, 1024^2, two modes, 24 x 24 tiles, two rounds per batch
(the schedule then; now 20 x 20 and one round, see ``GPU_TILE``), every variant bit-identical to the XLA path.
``packed``: slower, 6.35 ms against 4.71 (H100, 20 x 20 tiles, one round, interleaved A/B, see ``GPU_TILE``);
first call 113 s against 94 s (fifteen compiles side by side).
The H100 lease before (XLA path 41.07 ms): this **5.43 ms** (96 batches, 57 us each; first compile 144 s with twelve
other compiles beside it); the default before it (no ``gpu_count``) 5.70 and 5.54 (timed first and last); + at most
one batch of relax programs (``cap``) 5.44; one launch a batch (``fuse``: every relax program bisects and lists the
batch itself, one more carries the other keys over; three key buffers rotate, so 3 batches a trip) 5.67 (3 x 5 batches
per loop test), 5.71 (6 x 2), with 1.25 batches of programs 5.62 (``cap`` and ``fuse`` dropped, in the history at
c71c10f). The lease before (XLA path 41.16 ms): the default before 5.63; the one before it (no ``compact``) 7.06; +
``compact`` with the next batch selected by the last program of each batch (one launch a batch; dropped, in the
history at 65d8404) 8.57. An H200 lease (XLA path 39.24 ms): the default before 5.62, the one before it 6.77, the
default before at batch 132 5.85 (101 batches).
Clock stamps (H200): with ``compact`` at most 2 relaxed tiles share an SM (before: 4-5), the slowest program of a
batch takes 88k cycles instead of 117-124k, and a batch's programs span 45 us instead of 60-63.
The lease before (XLA path 41.60 ms): the default before 6.85 ms (6.74 ms on an H200, XLA path 38.33, compiled
alone in 100 s); the one before it 7.91, + ``relaxed`` 7.25, + ``relaxed`` and depth 3 7.01, + ``relaxed``, depth 4
and ``warm`` 6.91, + ``relaxed`` and ``warm`` 7.65, + ``relaxed``, depth 4 and ``round_loop`` 7.19. In-kernel clock
stamps (``tprof``) of the default before (H200): the keys' atomics took 11.5k of a program's 101k cycles; line
steps 343 cycles (rows) and 480 (columns); on the H100, 1.8k with ``relaxed``, line steps 274 / 422 with depth 4
and ``warm``.
An H200 lease: the default before 7.73 ms, + ``warm`` 7.69, + ``tcol`` 8.20, + ``round_loop`` 7.88. The two leases
before (XLA path 41.30 / 41.22 ms): the default before 7.95 / 7.97 ms (first call 48 s); in the first of them the
previous default (no ``lean_test``, ``tau_iters`` or ``inner``) 8.93, + ``inner`` 4 8.68, + ``inner`` and
``lean_test`` 8.23, + ``inner`` and ``tau_iters`` 10 8.41 (first call 25 s without ``lean_test``). ``lean`` with depth
8 had not compiled after ~3.5 minutes. The lease before (XLA path 41.6 ms): ``lean`` alone 8.76, without it 10.66,
without it and with 8 batches per trip 10.28; ``lean`` with depth 3 and 4 8.90 / 9.22 (two steps per trip then, so the
queue rotated through moves). The lease before that (XLA path 41.0 ms): ``{"fused", "prefetch"}`` (relax_tiles) 12.55
ms; + shuffle, depth 2, bulk 11.62; + select (relax_select: no sort, no scatter) 10.99; + steps 4 9.87; local_rounds 3
12.71 ms (93 batches), batch 256 11.15, XLA's command buffers for the while loop
(``--xla_gpu_enable_command_buffer=+WHILE, +CONDITIONAL``) 10.03. Profile of the previous default's solve (last
lease): relax kernel 72.0 us per batch (median 72.7, 48-88 for the middle 80 %), threshold kernel 5.6 us, idle gaps
1.08 ms of the 9.02 ms span."""

# Kernel variants for GPU A/B runs, set before calling solve_tiles (it passes a copy as a static argument):
# ``fused`` (relax_tiles: windows and neighbour keys on chip), ``select`` (relax_select, with fused), ``prefetch``
# / ``depth`` (loads issued 1 / depth line steps early), ``shuffle``, ``bulk``, ``lean``, ``tcol`` (the column
# sweeps' weights from a transposed copy), ``lean_test``, ``tau_iters``, ``round_loop``, ``warps``, ``steps``
# (batches per loop trip), ``inner`` (trips per loop test: a loop of known trip count, which XLA runs without a
# device-to-host test), ``compact`` (the chosen tiles listed first), ``gpu_count`` (with compact: the batches counted
# by the threshold kernel), ``packed`` (a line step's weights in one 2-D load each mode, split in registers).
_KERNEL_OPTS: dict = dict(KERNEL_DEFAULT)
KERNEL_OPTIONS = (*KERNEL_DEFAULT, "packed", "prefetch", "tcol", "round_loop", "warps", "warm", "regs")
"""Every option name ``_KERNEL_OPTS`` takes: the default's, then those off by default (above)."""


GPU_TILE = 20
"""Tile side with the GPU kernel (with ``GPU_LOCAL_ROUNDS``). H100, 1024^2, the current kernel, interleaved A/B
(``m4jax bench kernel-ab``, BENCHMARKS.md kernel-ab-gpu: median of 3 passes of 30 solves, each bit-identical to the
XLA path): 20 x 20 tiles, one round, auto batch (208) 4.71 ms (127 batches, 37 us each); tile 16 4.83 (153); tile 18
4.84 (156); tile 22 5.36 (122); batch 160 4.88 (133); batch 272 4.76 (127); ``packed`` 6.35; 24 x 24 tiles, two
rounds (the default before) 5.83 ms (96 batches, 61 us). BENCHMARKS.md planner-gpu, same lease (medians of 50 solves
after a compile run and one more): 4.6 ms. The planner-gpu run before (median of only 3 solves right after the
compile, fresh process): 20 x 20 tiles and one round 5.18 ms (127 batches, 41 us each); in the lease before, the
same run with 24 x 24 and two rounds (the default then) 5.58 ms (96 batches, 58 us). In the 20 / one-round lease the
24 / two-round solve took 5.45-5.98 ms (medians of 30 solves, 30 times), so the gain is not the lease. Over the
benchmark's other maps, 20 / one round against 24 / two: 2048^2 14.47 vs 14.68 ms, 512^2 2.48 vs 2.64, 256^2 1.51 vs
1.40, scenarios 0.68-0.87 vs 0.88-1.29. (An A/B scripted in that lease timed only the first config: it went through
``solve_value``, whose own jit keeps the first trace.) Earlier kernels, H100, 1024^2, default batches: relax_tiles
with shuffle, depth 2 and bulk, two rounds, one lease: 24 -> 11.41 ms (96 batches), 20 -> 11.88 (102), 16 -> 13.55
(133). Earlier, relax_tiles with prefetch, one round, one lease: 24 -> 14.3 ms (119 batches), 16 -> 16.1 ms (153),
20 -> 14.9 ms (127), 30 -> 17.2 ms (102), 32 -> 18.0 ms (101); the other lease 12 -> 20.9 ms (196); earlier, with
relax_windows, 48 -> 21.0 and 62 -> 26.0 ms. Smaller tiles mean more batches but fewer dependent line steps per
batch. The CPU keeps 32."""


GPU_LOCAL_ROUNDS = 1
"""Rounds of sweeps per batch with the GPU kernel (see :func:`solve_tiles` and ``GPU_TILE``): a batch with one
round is shorter, so with the current kernel's small per-batch overhead more, shorter batches win."""


def auto_batch(n_tiles: int, backend: str = "cpu") -> int:
    """Tiles relaxed at once. CPU: ~sqrt(tiles) / 2, 4..64, measured on the 2-core VM (32 x 32 tiles; minimum of
    3-7 runs): 4-6 best at 256^2 (64 tiles), 4-12 equal at 512^2, 8-16 at 1024^2, 32 at 2048^2. Bigger batches
    relax tiles before their inputs settle (more relaxations per tile); smaller ones pay the per-batch cost more
    often. GPU: ~4 sqrt(tiles), 8..512, since a batch costs about the same whatever its size there, so wide
    batches win (H100, 1024^2 = 1024 tiles: batch 32 took 188 batches, 260 ms; 128: 101 batches, 149 ms; 192-512:
    101 batches, 147-157 ms. 2048^2: 64 took 371 batches, 519 ms; 256: 206 batches, 302 ms)."""
    if backend == "cpu":
        return int(min(64, max(4, round(n_tiles**0.5 / 2))))
    return int(min(512, max(8, round(4 * n_tiles**0.5))))


def solve_tiles(move, switch, goal_value, *, tile: int | None = None, batch: int | None = None,
                local_rounds: int | None = None, max_iters: int = 1_000_000, unroll: bool | None = None,
                kernel: bool | None = None):
    """Cost-to-go ``(M, H, W)`` and the number of tile batches relaxed (see module docstring).

    ``tile``: side of the tiles, cells; default 32, or ``GPU_TILE`` with the GPU kernel.

    ``batch``: tiles relaxed together, default :func:`auto_batch`.

    ``local_rounds``: rounds of the four sweeps per batch before the exact local fixed-point test (a tile not
    yet settled simply stays pending). Default 1 (fastest at 512^2 and 1024^2 on the CPU), ``GPU_LOCAL_ROUNDS``
    with the GPU kernel (1 now, with 20 x 20 tiles; earlier kernels, H100, 1024^2, 24 x 24 tiles: relax_tiles
    two rounds 13.40 vs 13.96 ms and 13.81 vs 14.34 ms in two leases, 96 instead of 119 batches; relax_select,
    3 rounds 12.71 vs 10.99 ms for two).

    ``unroll``: unroll the sweeps' line loops (default: on accelerators only). On a GPU each trip of a loop is a
    few kernel launches plus a loop test; unrolled, XLA runs the 128 line steps of a batch as straight-line code
    (H100, 1024^2, batch 128: 55 ms instead of 146 ms, same values; compiling takes ~6 s instead of ~1.5 s). On
    the CPU it is 18x slower (20 vs 370 ms at 128^2) and compiles for ~25 s.

    ``kernel``: relax each batch in one Pallas kernel (:mod:`._tile_kernel`; default: on GPUs only). Elsewhere
    it runs in Pallas' interpreter, for tests only (slow)."""
    m, _, h, w = move.shape
    kernel = jax.default_backend() == "gpu" if kernel is None else bool(kernel)
    on_gpu = kernel and jax.default_backend() == "gpu"
    tile = (GPU_TILE if on_gpu else 32) if tile is None else tile
    local_rounds = (GPU_LOCAL_ROUNDS if on_gpu else 1) if local_rounds is None else local_rounds
    if tile < 1 or (batch is not None and batch < 1) or local_rounds < 1:
        raise ValueError(f"tile, batch and local_rounds must be >= 1, got {tile}, {batch}, {local_rounds}")
    return _solve_tiles(move, switch, goal_value, tile=tile,
                        batch=batch or auto_batch(-(-h // tile) * -(-w // tile), jax.default_backend()),
                        local_rounds=local_rounds,
                        unroll=jax.default_backend() != "cpu" if unroll is None else bool(unroll),
                        kernel=kernel, variant=tuple(sorted(_KERNEL_OPTS.items())), max_iters=max_iters)


@partial(jax.jit, static_argnames=("tile", "batch", "local_rounds", "max_iters", "unroll", "kernel", "variant"))
def _solve_tiles(move, switch, goal_value, *, tile, batch, local_rounds, max_iters, unroll, kernel, variant=()):
    m, _, h, w = move.shape
    t = tile
    w8, wc, swr, swc, ring, ny, nx = _prepare(move, switch, t)
    nt = ny * nx
    p = min(batch, nt)
    nb = {k: jnp.asarray(v) for k, v in _neighbours(ny, nx).items()}
    v0 = jnp.asarray(goal_value, jnp.float32)
    v0 = relax_switches(v0, switch)
    vp = jnp.pad(v0, ((0, 0), (0, ny * t - h), (0, nx * t - w)), constant_values=INF)  # (M, Hp, Wp)
    vt = jnp.transpose(vp.reshape(m, ny, t, nx, t), (1, 3, 2, 0, 4)).reshape(nt, t, m, t)
    vt = jnp.concatenate([vt, jnp.full((1, t, m, t), INF, jnp.float32)])  # + the dummy tile
    # Pending at the start: every tile whose window (halo included) holds a finite value, keyed by the least.
    inner = jnp.min(vt, axis=(1, 2, 3))
    pending = jnp.append(jnp.min(jnp.stack([inner[v] for v in nb.values()]), axis=0), INF)
    take = lambda tree, idx: jax.tree.map(lambda a: a[idx], tree)  # noqa: E731
    if kernel:
        from m4jax.planning._tile_kernel import (
            _NB_ORDER,
            MAX_SELECT_TILES,
            column_weights,
            packed_weights,
            relax_select,
            relax_tiles,
            relax_windows,
        )

        w8_all = jnp.stack(w8)
        sw_all = jnp.stack(swr) if swr else jnp.zeros((0,) + w8_all.shape[1:], jnp.float32)
        nb_all = jnp.stack([nb[d][:nt] for d in _NB_ORDER])
    variant = dict(variant)  # a static copy of _KERNEL_OPTS: part of the jit cache key
    opts = {k: v for k, v in variant.items()
            if k not in ("steps", "inner", "fused", "select", "tcol", "gpu_count", "packed")}
    select = kernel and variant.get("select", False) and nt <= MAX_SELECT_TILES
    if select and variant.get("tcol", False):  # built once per solve, outside the loop
        opts["wt"] = column_weights(w8_all, sw_all)
    if select and variant.get("packed", False):
        opts["pk"] = packed_weights(w8_all, sw_all)

    # ``gpu_count``: the threshold kernel counts the batches, so no XLA op runs between launches.
    counted = select and variant.get("compact", False) and variant.get("gpu_count", False)

    def relax(state):
        vt, pending, it = state
        if counted:
            return relax_select(vt, pending, nb_all, w8_all, sw_all, ring, it=it, batch=p, rounds=local_rounds,
                                interpret=jax.default_backend() != "gpu", **opts)
        if select:
            vt, pending = relax_select(vt, pending, nb_all, w8_all, sw_all, ring, batch=p, rounds=local_rounds,
                                       interpret=jax.default_backend() != "gpu", **opts)
            return vt, pending, it + 1
        _, idx = jax.lax.top_k(-pending[:nt], p)
        if kernel and variant.get("fused", False):
            x, keys = relax_tiles(vt, idx, nb_all, w8_all, sw_all, ring, rounds=local_rounds,
                                  interpret=jax.default_backend() != "gpu", **opts)
        else:
            x0 = _window(vt, idx, nb)
            if kernel:
                ring_b = ring[idx]
                x, left = relax_windows(x0, idx, w8_all, sw_all, rounds=local_rounds,
                                        interpret=jax.default_backend() != "gpu", **opts)
            else:
                w8_b, wc_b, swr_b, swc_b, ring_b = take((w8, wc, swr, swc, ring), idx)
                wr_b = tuple(tuple(w8_b[_IDX[d]] for d in _ROW_DIRS[k]) for k in (1, -1))  # the row sweeps' six
                x = x0
                for _ in range(local_rounds):
                    x = _local_round(x, wr_b, wc_b, swr_b, swc_b, unroll)
                best, xi = _best_step(x, w8_b, swr_b)
                left = jnp.min(jnp.where(best < xi, best, INF), axis=(1, 2, 3))  # (P,) inf = at its fixed point
            nbk = _neighbour_keys(_ring_gain(x0, x, ring_b), x.shape[1])
            keys = jnp.stack([left] + [nbk[d] for d in KEY_ORDER], axis=1)  # (P, 9) as relax_tiles
        vt = vt.at[idx].set(x[:, 1:-1, :, 1:-1])
        # A tile not yet at its local fixed point (round cap hit) stays pending, keyed by its best open step.
        # One scatter-min for the batch's own keys and its neighbours' (a kernel each on a GPU).
        at = jnp.concatenate([idx] + [nb[d][idx] for d in KEY_ORDER])
        pending = pending.at[idx].set(INF).at[at].min(keys.T.reshape(-1))
        return vt, pending.at[nt].set(INF), it + 1

    def go_on(state):
        return jnp.any(state[1] < INF) & jnp.all(state[2] < max_iters)

    def batches(state):
        # Several batches per loop trip: on a GPU each trip pays a device-to-host copy of the loop test. A batch
        # taken when nothing is pending relaxes tiles at their fixed point (no change) and is not counted.
        for _ in range(variant.get("steps", 1)):
            if counted:
                state = relax(state)
                continue
            more = jnp.any(state[1] < INF)
            vt, pending, it = relax(state)
            state = vt, pending, it - 1 + more
        return state

    def trip(state):  # ``inner``: a loop with a known trip count, which XLA runs without testing on the host; only
        # with the kernel, where a batch past the fixed point is nearly free (the XLA path would relax P tiles)
        inner = variant.get("inner", 1) if kernel else 1
        return batches(state) if inner == 1 else jax.lax.fori_loop(0, inner, lambda _, c: batches(c), state)

    it0 = jnp.zeros((1,), jnp.int32) if counted else jnp.array(0)
    vt, _, iters = jax.lax.while_loop(go_on, trip, (vt, pending, it0))
    vp = jnp.transpose(vt[:nt].reshape(ny, nx, t, m, t), (3, 0, 2, 1, 4)).reshape(m, ny * t, nx * t)
    return vp[:, :h, :w], iters.reshape(())

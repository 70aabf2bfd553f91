"""The ``"tiles"`` schedule of :func:`m4jax.planning.solve_value`: exact cost-to-go by tile-ordered relaxation.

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

Two paths relax a batch, with the same values bit for bit: XLA ops (:func:`_local_round`, :func:`_best_step`,
:func:`_ring_gain`; the CPU default) and one Pallas kernel per batch (:func:`.tile_kernel.relax_select`; the GPU
default). :class:`KernelOptions` sets how the loop and the kernel lay out the work.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve.relax import INF, KEY_ORDER, relax_switches
from m4jax.planning.solve.window_sweep import _COL_DIRS, _IDX, _ROW_DIRS, _along, _sweep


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


def _prepare(move, switch, tile: int, lattice=None):
    """Weights of every tile's window (one-cell halo, inf at halo positions), tile-major (nT, S, M, S) with
    lines on axis 1, so a batch of tiles is one gather of whole blocks. With a ``lattice`` the switch weights are
    its pairs' (:func:`.tiles_lattice.prepare`) and the dense per-offset ones are not built."""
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
        return jnp.transpose(win, (1, 3, 2, 0, 4)).reshape(ny * nx, s, -1, s)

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
    if lattice is not None:
        from m4jax.planning.solve.tiles_lattice import prepare

        lat = prepare(mv, switch, pad, lattice, windows, transposed)
        return w8, (), lat, (), jnp.stack(ring, axis=1), ny, nx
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


@dataclasses.dataclass(frozen=True)
class KernelOptions:
    """Loop and kernel options of the ``"tiles"`` schedule: a frozen (hashable) static argument of
    :func:`solve_tiles` and :func:`m4jax.planning.solve_value`, so each value is its own compiled program. None of
    them changes the values; they change how the work is laid out."""

    steps: int = 4
    """Tile batches per trip of the solve's while loop (XLA path and kernel). A batch taken when nothing is pending
    relaxes no tile and is not counted."""
    inner: int = 4
    """With the kernel: trips of ``steps`` batches in a loop of known trip count per while-loop test (XLA runs such
    a loop without a device-to-host test)."""
    depth: int = 4
    """With the kernel: line steps ahead that a sweep step's own values and weights are loaded; the sweeps run
    ``depth`` line steps per loop trip."""
    tau_iters: int = 10
    """With the kernel: bisection steps of the batch threshold (fewer: coarser, possibly a larger batch)."""

    def __post_init__(self):
        for name in ("steps", "inner", "depth"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"KernelOptions.{name} must be an int >= 1, got {getattr(self, name)!r}")
        if not (isinstance(self.tau_iters, int) and self.tau_iters >= 0):
            raise ValueError(f"KernelOptions.tau_iters must be an int >= 0, got {self.tau_iters!r}")


KERNEL_DEFAULT = KernelOptions()
"""The options :func:`solve_tiles` and ``solve_value`` use unless given others."""


GPU_TILE = 20
"""Tile side, cells, with the GPU kernel (the CPU keeps 32)."""


GPU_LOCAL_ROUNDS = 1
"""Rounds of sweeps per batch with the GPU kernel (see :func:`solve_tiles`)."""


GPU_XLA_TILE = 48
"""Tile side, cells, of the XLA path on a GPU (heading lattices). On an H100, 1024² with 9 layers, warm / first call
in a fresh process: 16: 58 ms / 8.1 s, 24: 46 ms / 11.6 s, 32: 44 ms / 10.3 s, 48: 38 ms / 7.7 s (one batch per
loop trip; BENCHMARKS.md, planner-gpu)."""


GPU_XLA_OPTIONS = KernelOptions(steps=1)
"""Loop options of the XLA path on a GPU: one tile batch per trip of the while loop. On an H100 (1024², 9 layers,
32-cell tiles) 4 batches a trip gave 47 ms warm and 28 s to compile, 2 gave 45 ms / 16 s, 1 gave 44 ms / 10 s."""


def auto_batch(n_tiles: int, backend: str = "cpu") -> int:
    """Tiles relaxed at once (an int) for a map of ``n_tiles`` tiles of ``(tile, tile)`` cells. CPU: ~sqrt(tiles) / 2, 4..64 (bigger batches relax
    tiles before their inputs settle, smaller ones pay the per-batch cost more often). Other backends: ~4
    sqrt(tiles), 8..512, since there a batch costs about the same whatever its size."""
    if backend == "cpu":
        return int(min(64, max(4, round(n_tiles**0.5 / 2))))
    return int(min(512, max(8, round(4 * n_tiles**0.5))))


def solve_tiles(move, switch, goal_value, *, tile: int | None = None, batch: int | None = None,
                local_rounds: int | None = None, max_iters: int = 1_000_000, unroll: bool | None = None,
                kernel: bool | None = None, options: KernelOptions | None = None, lattice=None):
    """Cost-to-go by tile-ordered relaxation (see module docstring).

    Args:
        move: ``(M, 8, H, W)`` move costs; switch: ``(M, M, H, W)`` switch costs (inf = forbidden).
        goal_value: ``(M, H, W)`` initial values (0 at the goal states, inf elsewhere).
        tile: side of the tiles, cells; default 32, ``GPU_TILE`` with the kernel on a GPU, ``GPU_XLA_TILE`` on the
            XLA path on a GPU.
        batch: tiles relaxed together, default :func:`auto_batch`.
        local_rounds: rounds of the four sweeps per batch before the exact local fixed-point test (a tile not yet
            settled stays pending). Default 1, ``GPU_LOCAL_ROUNDS`` with the kernel on a GPU.
        max_iters: most tile batches.
        unroll: unroll the XLA path's line loops (default: on accelerators only; same values).
        kernel: relax each batch in one Pallas kernel (:mod:`.tile_kernel`; default: on GPUs, for graphs without a
            sparse ``lattice``). The kernel relaxes every move and switch pair densely: with the 9 layers of a heading
            lattice (81 switch pairs a cell) its compile took over 2.5 minutes on an H200, while the XLA path, which
            skips what the lattice rules out, compiles in about 16 s (BENCHMARKS.md, planner-gpu). Elsewhere it
            runs in Pallas' interpreter, for tests only (slow). It handles maps of at most
            ``tile_kernel.MAX_SELECT_TILES`` tiles (ValueError beyond).
        options: :class:`KernelOptions` (static); default ``KERNEL_DEFAULT``, ``GPU_XLA_OPTIONS`` on the XLA path on
            a GPU.
        lattice: optional static :class:`~m4jax.planning.lattice.Lattice`: the XLA path skips the switches it rules
            out (the kernel reads the dense arrays; the same values).
    Returns:
        ``(value (M, H, W) float32, batches)``: the number of tile batches that relaxed a tile.
    """
    m, _, h, w = move.shape
    sparse = lattice is not None and not lattice.is_dense()
    kernel = (jax.default_backend() == "gpu" and not sparse) if kernel is None else bool(kernel)
    on_gpu = kernel and jax.default_backend() == "gpu"
    xla_gpu = not kernel and jax.default_backend() == "gpu"
    tile = (GPU_TILE if on_gpu else GPU_XLA_TILE if xla_gpu else 32) if tile is None else tile
    if options is None:
        options = GPU_XLA_OPTIONS if xla_gpu else KERNEL_DEFAULT
    local_rounds = (GPU_LOCAL_ROUNDS if on_gpu else 1) if local_rounds is None else local_rounds
    if tile < 1 or (batch is not None and batch < 1) or local_rounds < 1:
        raise ValueError(f"tile, batch and local_rounds must be >= 1, got {tile}, {batch}, {local_rounds}")
    if not isinstance(options, KernelOptions):
        raise TypeError(f"options must be a KernelOptions, got {type(options).__name__}")
    return _solve_tiles(move, switch, goal_value, tile=tile,
                        batch=batch or auto_batch(-(-h // tile) * -(-w // tile), jax.default_backend()),
                        local_rounds=local_rounds,
                        unroll=jax.default_backend() != "cpu" if unroll is None else bool(unroll),
                        kernel=kernel, options=options, max_iters=max_iters,
                        lattice=None if lattice is None or lattice.is_dense() else lattice)


@partial(jax.jit, static_argnames=("tile", "batch", "local_rounds", "max_iters", "unroll", "kernel", "options",
                                   "lattice"))
def _solve_tiles(move, switch, goal_value, *, tile, batch, local_rounds, max_iters, unroll, kernel, options,
                 lattice=None):
    m, _, h, w = move.shape
    t = tile
    lattice = None if kernel else lattice  # the kernel reads the dense arrays
    w8, wc, swr, swc, ring, ny, nx = _prepare(move, switch, t, lattice)
    nt = ny * nx
    p = min(batch, nt)
    nb = {k: jnp.asarray(v) for k, v in _neighbours(ny, nx).items()}
    v0 = jnp.asarray(goal_value, jnp.float32)
    v0 = relax_switches(v0, switch, pairs=None if lattice is None else lattice.sweep_order())
    vp = jnp.pad(v0, ((0, 0), (0, ny * t - h), (0, nx * t - w)), constant_values=INF)  # (M, Hp, Wp)
    vt = jnp.transpose(vp.reshape(m, ny, t, nx, t), (1, 3, 2, 0, 4)).reshape(nt, t, m, t)
    vt = jnp.concatenate([vt, jnp.full((1, t, m, t), INF, jnp.float32)])  # + the dummy tile
    # Pending at the start: every tile whose window (halo included) holds a finite value, keyed by the least.
    inner = jnp.min(vt, axis=(1, 2, 3))
    pending = jnp.append(jnp.min(jnp.stack([inner[v] for v in nb.values()]), axis=0), INF)
    take = lambda tree, idx: jax.tree.map(lambda a: a[idx], tree)  # noqa: E731
    if kernel:
        from m4jax.planning.solve.tile_kernel import _NB_ORDER, relax_select

        w8_all = jnp.stack(w8)
        sw_all = jnp.stack(swr) if swr else jnp.zeros((0,) + w8_all.shape[1:], jnp.float32)
        nb_all = jnp.stack([nb[d][:nt] for d in _NB_ORDER])

    def relax(state):
        vt, pending, it = state
        if kernel:  # one batch in place, counted on the device: no XLA op between the kernel's launches
            return relax_select(vt, pending, nb_all, w8_all, sw_all, ring, it=it, batch=p, rounds=local_rounds,
                                interpret=jax.default_backend() != "gpu", depth=options.depth,
                                tau_iters=options.tau_iters)
        _, idx = jax.lax.top_k(-pending[:nt], p)
        x0 = _window(vt, idx, nb)
        w8_b, wc_b, swr_b, swc_b, ring_b = take((w8, wc, swr, swc, ring), idx)
        wr_b = tuple(tuple(w8_b[_IDX[d]] for d in _ROW_DIRS[k]) for k in (1, -1))  # the row sweeps' six
        x = x0
        if lattice is not None:
            from m4jax.planning.solve import tiles_lattice as tl

            for _ in range(local_rounds):
                x = tl.local_round(x, swr_b, lattice, unroll)
            best, xi = tl.best_step(x, w8_b, swr_b, lattice)
        else:
            for _ in range(local_rounds):
                x = _local_round(x, wr_b, wc_b, swr_b, swc_b, unroll)
            best, xi = _best_step(x, w8_b, swr_b)
        left = jnp.min(jnp.where(best < xi, best, INF), axis=(1, 2, 3))  # (P,) inf = at its fixed point
        nbk = _neighbour_keys(_ring_gain(x0, x, ring_b), x.shape[1])
        keys = jnp.stack([left] + [nbk[d] for d in KEY_ORDER], axis=1)  # (P, 9): own key, then KEY_ORDER
        vt = vt.at[idx].set(x[:, 1:-1, :, 1:-1])
        # A tile not yet at its local fixed point (round cap hit) stays pending, keyed by its best open step.
        # One scatter-min for the batch's own keys and its neighbours'.
        at = jnp.concatenate([idx] + [nb[d][idx] for d in KEY_ORDER])
        pending = pending.at[idx].set(INF).at[at].min(keys.T.reshape(-1))
        return vt, pending.at[nt].set(INF), it + 1

    def go_on(state):
        return jnp.any(state[1] < INF) & jnp.all(state[2] < max_iters)

    def batches(state):
        # ``steps`` batches per loop trip. A batch taken when nothing is pending relaxes tiles at their fixed point
        # (no change) and is not counted (the kernel counts only batches that relax a tile).
        for _ in range(options.steps):
            if kernel:
                state = relax(state)
                continue
            more = jnp.any(state[1] < INF)
            vt, pending, it = relax(state)
            state = vt, pending, it - 1 + more
        return state

    def trip(state):  # ``inner``: a loop with a known trip count, which XLA runs without testing on the host; only
        # with the kernel, where a batch past the fixed point is nearly free (the XLA path would relax P tiles)
        inner = options.inner if kernel else 1
        return batches(state) if inner == 1 else jax.lax.fori_loop(0, inner, lambda _, c: batches(c), state)

    it0 = jnp.zeros((1,), jnp.int32) if kernel else jnp.array(0)
    vt, _, iters = jax.lax.while_loop(go_on, trip, (vt, pending, it0))
    vp = jnp.transpose(vt[:nt].reshape(ny, nx, t, m, t), (3, 0, 2, 1, 4)).reshape(m, ny * t, nx * t)
    return vp[:, :h, :w], iters.reshape(())

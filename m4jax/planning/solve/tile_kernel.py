"""One batch of ``"tiles"`` relaxations in Pallas (Triton) kernels: the GPU path of :mod:`.tiles`.

In XLA every line step of a Gauss-Seidel sweep is at least one kernel launch. Here :func:`relax_select` runs a
batch in two launches:

1. a one-program kernel (:func:`select_tiles`) bisects the pending keys for the least threshold that admits
   ``batch`` of them (no sort), lists the tiles keyed at or under it first, carries every other key over into
   the next pending array and counts the batch;
2. one program per tile: program p relaxes the p-th listed tile (the others exit). It gathers the window (tile
   plus one-cell halo) from the tile array, runs all line steps of the four sweeps (rows down, rows up, columns
   right, columns left; morphs after each line), the exact local fixed-point test (as
   :func:`.tiles._best_step`), writes the new interior back in place and min-combines its own and its
   neighbours' new keys (as :func:`.tiles._ring_gain`) into the next pending array with one relaxed integer
   atomic each (:mod:`._atomics`).

A program keeps the line it just wrote in registers. Where the window fits one warp (32 lanes, windows of 17 to
32 cells a side) the neighbours at +-1 along the previous line come from the other lanes by a warp shuffle
(inline PTX ``shfl.sync``; Triton puts element i of a 32-element vector on lane i of a one-warp program);
otherwise they are read back from the program's window after a block barrier. Each line step's own values and
weights are loaded ``depth`` steps ahead, ``depth`` steps per loop trip (so the queue of loads never rotates
through register moves), with unmasked loads and shifts: lanes past the window read its last (halo) position,
whose weights are inf, and are never stored. The test does the same with six rows per loop trip.

Any order of monotone relaxations reaches the same fixed point, and a tile leaves the pending set only once its
test passes, so the values are bit-identical to the XLA path's (checked in Pallas' interpreter by the tests).
A program may read a neighbour's edge while the neighbour rewrites it: every value either holds is the cost of
some path, and a tile's key for a neighbour compares against what it read, which is never below the
neighbour's new values, so no improvement goes unmarked.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plgpu

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve._atomics import atomic_min_keys
from m4jax.planning.solve.relax import KEY_ORDER

_IDX = {d: i for i, d in enumerate(DIRS)}
# (rows?, reverse?, three directions in order of offset -1, 0, +1 along the line): rows down, rows up,
# columns right, columns left; a reverse sweep visits lines from the far end and reads line l + 1.
_SWEEPS = (
    (True, True, ((1, -1), (1, 0), (1, 1))),
    (True, False, ((-1, -1), (-1, 0), (-1, 1))),
    (False, True, ((-1, 1), (0, 1), (1, 1))),
    (False, False, ((-1, -1), (0, -1), (1, -1))),
)

_NB_ORDER = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1))
"""The order of the ``(9, nT)`` neighbour table :func:`relax_select` takes: (dy, dx) row-major."""

MAX_SELECT_TILES = 16384
"""Most tiles :func:`relax_select` handles: its threshold kernel holds every key in one program's registers."""

_REFS = ("sel", "vt_in", "nb", "w8", "sw", "ring", "fill", "vt", "new", "x")
"""The relax kernel's refs: its inputs, then its outputs; "vt" and "new" alias "vt_in" and "fill" (updated in
place)."""


def _shift_lanes(v, k: int, interpret: bool):
    """``v[lane + k]`` (k = +-1) across the lanes of one warp, by a register shuffle on the GPU (Triton puts
    element i of a 32-element vector on lane i of a one-warp program); the last/first lane gets its own value."""
    if interpret:
        return jnp.concatenate([v[1:], v[-1:]]) if k > 0 else jnp.concatenate([v[:1], v[:-1]])
    asm = "shfl.sync.down.b32 $0, $1, 1, 31, 0xffffffff;" if k > 0 else "shfl.sync.up.b32 $0, $1, 1, 0, 0xffffffff;"
    [out] = plgpu.elementwise_inline_asm(asm, args=[v], constraints="=f,f", pack=1,
                                         result_shape_dtypes=[jax.ShapeDtypeStruct(v.shape, v.dtype)])
    return out


def _repeat(step, first, n: int, carry):
    """``step(first + k, carry)`` for k = 0..n-1, unrolled."""
    for k in range(n):
        carry = step(first + k, carry)
    return carry


def _kernel(*refs, s, m, n_tiles, lanes, rounds, interpret, depth, shuffle):
    """Program p relaxes the p-th tile :func:`select_tiles` listed, if there is one."""
    r = dict(zip(_REFS, refs, strict=True))
    p = pl.program_id(0)

    @pl.when(p < r["sel"][0])
    def _():
        _relax(r, p, r["sel"][1 + p], s=s, m=m, n_tiles=n_tiles, lanes=lanes, rounds=rounds, interpret=interpret,
               depth=depth, shuffle=shuffle)


def _relax(r, p, t, *, s, m, n_tiles, lanes, rounds, interpret, depth, shuffle):
    """Relax tile ``t`` in window slot ``p`` of ``x`` (see the module docstring); ``r``: the refs by name."""
    x_ref, w8_ref, sw_ref = r["x"], r["w8"], r["sw"]
    vt_ref, nb_ref, ring_ref, new_ref = r["vt"], r["nb"], r["ring"], r["new"]
    inf = jnp.float32(jnp.inf)
    win = s * m * s
    xb, wb, plane = p * win, t * win, n_tiles * win
    lane = jnp.arange(lanes, dtype=jnp.int32)
    on = lane < s
    lane_c = jnp.minimum(lane, s - 1)  # loads: masked lanes still get in-window addresses

    def barrier():
        if not interpret:  # the interpreter runs programs one after another
            plgpu.debug_barrier()

    def cell(rows, line, mode, pos):  # offset in a window of the cell at position ``pos`` on a row/column line
        return ((line * m + mode) * s + pos) if rows else ((pos * m + mode) * s + line)

    def load_x(rows, line, mode, off=0, masked=True):
        q = lane + off
        ok = on & (q >= 0) & (q < s)
        at = x_ref.at[xb + cell(rows, line, mode, jnp.clip(q, 0, s - 1))]
        return plgpu.load(at, mask=ok, other=inf) if masked else plgpu.load(at)

    def near(v, k):  # v at lane + k, inf off the window: the line's neighbours without a memory round trip
        ok = on & (lane + k >= 0) & (lane + k < s)
        return jnp.where(ok, _shift_lanes(v, k, interpret), inf)

    def load_w(ref, k, rows, line, mode, masked=True):
        at = ref.at[k * plane + wb + cell(rows, line, mode, lane_c)]
        return plgpu.load(at, mask=on, other=inf) if masked else plgpu.load(at)

    tt = s - 2
    i32 = lambda b: jnp.asarray(b).astype(jnp.int32)  # noqa: E731  (Triton lowering: no int x bool products)
    # The window straight from the tiles: interior from tile t, halo from its neighbours' edges.
    nbs = [nb_ref[k * n_tiles + t] for k in range(9)]  # (dy, dx) row-major over -1, 0, 1
    dx = 1 - i32(lane == 0) + i32(lane >= s - 1)
    cc = jnp.clip(lane - 1 + tt * i32(lane == 0) - tt * i32(lane == s - 1), 0, tt - 1)

    def fetch(r):  # row r of the window, per mode
        dy = 1 - i32(r == 0) + i32(r == s - 1)
        rr = r - 1 + tt * i32(r == 0) - tt * i32(r == s - 1)
        k = 3 * dy + dx
        src = nbs[0]
        for j in range(1, 9):
            src = jnp.where(k == j, nbs[j], src)
        return [plgpu.load(vt_ref.at[((src * tt + rr) * m + a) * tt + cc], mask=on, other=inf) for a in range(m)]

    def put(r, vs):
        for a in range(m):
            plgpu.store(x_ref.at[xb + cell(True, r, a, lane)], vs[a], mask=on)

    # Copy-in: every load first, then every store, unrolled, so the loads' latencies overlap.
    rows0 = [fetch(r) for r in range(s)]
    for r, vs in enumerate(rows0):
        put(r, vs)
    barrier()

    per = 4 + (m - 1)  # per mode: own value, three move weights, m - 1 switch weights
    ahead_n = depth  # line steps a step's loads are issued early

    def sweep(rows, reverse, dirs):
        ks = [_IDX[d] for d in dirs]
        start, step = (s - 2, -1) if reverse else (1, 1)
        # Loads without masks (lanes past the window read its last, halo, position, whose weights are inf, and
        # are never stored) and shifts without masks (the halo positions' weights are inf, so what they read
        # never counts): fewer instructions per step, same values.
        masked = False

        def ahead(j):  # what the sweep's j-th line step reads that no step of this sweep writes, issued
            # ``depth`` steps early, so its latency overlaps the steps before
            line = start + step * jnp.minimum(j, s - 3)
            out = []
            for a in range(m):
                out += [load_x(rows, line, a, masked=masked)]
                out += [load_w(w8_ref, k, rows, line, a, masked=masked) for k in ks]
                out += [load_w(sw_ref, d - 1, rows, line, a, masked=masked) for d in range(1, m)]
            return tuple(out)

        def relax_line(line, src, prev, got):
            ys = []
            for a in range(m):
                x, w_lo, w_mid, w_hi = got[per * a : per * a + 4]
                # the previous line's neighbours at +-1: shuffled between lanes, or read back from the window
                if not shuffle:
                    lo, hi = load_x(rows, src, a, -1), load_x(rows, src, a, 1)
                else:
                    lo, hi = _shift_lanes(prev[a], -1, interpret), _shift_lanes(prev[a], 1, interpret)
                ys.append(jnp.minimum(jnp.minimum(x, w_mid + prev[a]), jnp.minimum(w_lo + lo, w_hi + hi)))
            for d in range(1, m):  # morphs, as tiles._morph
                sw = [got[per * a + 4 + d - 1] for a in range(m)]
                ys = [jnp.minimum(ys[a], sw[a] + ys[(a + d) % m]) for a in range(m)]
            for a in range(m):
                plgpu.store(x_ref.at[xb + cell(rows, line, a, lane)], ys[a], mask=on)
            if not shuffle:
                barrier()  # the next line reads this one's neighbours at +-1 (other threads' cells)
            return tuple(ys)

        def body(i, carry):
            prev, queue = carry
            line = start + step * i
            src = line - step
            got, queue = queue[0], queue[1:] + (ahead(i + ahead_n),)
            return relax_line(line, src, prev, got), queue

        def body_run(j, carry):  # ``ahead_n`` steps a trip, each step's loads issued after its line is relaxed, so
            # the queue ends a trip in the registers it started in (no moves to rotate it)
            prev, queue = carry
            for i in [ahead_n * j + k if k else ahead_n * j for k in range(ahead_n)]:  # (no "+ 0": same IR as timed)
                got, queue = queue[0], queue[1:]
                prev = relax_line(start + step * i, start + step * (i - 1), prev, got)
                queue = queue + (ahead(i + ahead_n),)
            return prev, queue

        first = tuple(load_x(rows, s - 1 if reverse else 0, a) for a in range(m))
        carry = (first, tuple(ahead(j) for j in range(ahead_n)))
        trips = (s - 2) // ahead_n
        carry = jax.lax.fori_loop(0, trips, body_run, carry)
        for i in range(trips * ahead_n, s - 2):  # the steps left over, unrolled
            carry = body(i, carry)
        if shuffle:
            barrier()  # the next sweep runs across these lines: other threads' cells

    for _ in range(rounds):
        for rows, reverse, dirs in _SWEEPS:
            sweep(rows, reverse, dirs)

    masked = False  # the test too loads and shifts without masks (exact as in the sweeps)

    def test_weights(r):  # row r's weights for the test: eight moves, then m - 1 switches, per mode
        return [[load_w(w8_ref, k, True, r, a, masked) for k in range(len(DIRS))]
                + [load_w(sw_ref, d - 1, True, r, a, masked) for d in range(1, m)] for a in range(m)]

    def test_row(r, rows3, wts, acc):  # the best one-step value per interior cell of row r (tiles._best_step);
        # rows3: rows r - 1, r, r + 1 per mode
        xs = rows3[1]

        def nbr(a, dr, dc):
            if not shuffle:
                return load_x(True, r + dr, a, dc)
            if dc == 0:
                return rows3[1 + dr][a]
            return _shift_lanes(rows3[1 + dr][a], dc, interpret)

        for a in range(m):
            best = inf
            for k, (dr, dc) in enumerate(DIRS):
                best = jnp.minimum(best, wts[a][k] + nbr(a, dr, dc))
            for d in range(1, m):
                best = jnp.minimum(best, wts[a][len(DIRS) + d - 1] + xs[(a + d) % m])
            acc = jnp.minimum(acc, jnp.where(best < xs[a], best, inf))
        return acc

    def x_row(r):
        return [load_x(True, r, a, masked=masked) for a in range(m)]

    def write_back(r, xs):  # row r's new interior straight into the tile array; lane j takes window position
        # j + 1 (unclipped addresses, as _spill says; the dummy tile after the last one takes the overrun)
        for a in range(m):
            if shuffle:
                v = _shift_lanes(xs[a], 1, interpret)
            else:
                v = load_x(True, r, a, 1)
            plgpu.store(vt_ref.at[((t * tt + r - 1) * m + a) * tt + lane], v, mask=lane < tt)

    def test(r, carry):  # without shuffles: the next row's loads issued one row early
        acc, rows3, wts = carry
        nxt_x, nxt_w = x_row(jnp.minimum(r + 2, s - 1)), test_weights(jnp.minimum(r + 1, s - 2))
        acc = test_row(r, rows3, wts, acc)
        write_back(r, rows3[1])
        return acc, rows3[1:] + [nxt_x], nxt_w

    def test_step(r, carry):  # with shuffles: a row's loads issued after its test, into the registers it freed;
        # rows three, weights two rows ahead, six rows per loop trip so both queues end a trip where they began
        acc, xq, wq = carry
        acc = test_row(r, xq, wq[0], acc)
        write_back(r, xq[1])
        return acc, xq[1:] + [x_row(jnp.minimum(r + 2, s - 1))], wq[1:] + [test_weights(jnp.minimum(r + 2, s - 2))]

    acc = jnp.full((lanes,), inf)
    if shuffle:
        carry = (acc, [x_row(0), x_row(1), x_row(2)], [test_weights(1), test_weights(2)])
        trips = (s - 2) // 6
        carry = jax.lax.fori_loop(0, trips, lambda j, c: _repeat(test_step, 1 + 6 * j, 6, c), carry)
        acc = _repeat(test_step, 1 + 6 * trips, s - 2 - 6 * trips, carry)[0]
    else:
        init = (acc, [x_row(0), x_row(1), x_row(2)], test_weights(1))
        acc = jax.lax.fori_loop(1, s - 1, test, init)[0]

    def gain(rows, halo_line, inner_line, k):  # tiles._ring_gain for one side: (lanes,) along the side
        g = jnp.full((lanes,), inf)
        for a in range(m):
            cand = inf
            inner = load_x(rows, inner_line, a)
            for o in (-1, 0, 1):
                wgt = plgpu.load(ring_ref.at[((t * 12 + 3 * k + o + 1) * m + a) * s + lane_c], mask=on, other=inf)
                x_o = inner if o == 0 else (near(inner, o) if shuffle else load_x(rows, inner_line, a, o))
                cand = jnp.minimum(cand, wgt + x_o)
            g = jnp.minimum(g, jnp.where(cand < load_x(rows, halo_line, a), cand, inf))
        return g

    top, bottom = gain(True, 0, 1, 0), gain(True, s - 1, s - 2, 1)
    left, right = gain(False, 0, 1, 2), gain(False, s - 1, s - 2, 3)
    mid = (lane >= 1) & (lane <= s - 2)
    pick = lambda g, where: jnp.min(jnp.where(where, g, inf))  # noqa: E731
    first, last = lane == 0, lane == s - 1
    keys = (jnp.min(acc), pick(top, mid), pick(bottom, mid), pick(left, mid), pick(right, mid),
            jnp.minimum(pick(top, first), pick(left, first)), jnp.minimum(pick(top, last), pick(right, first)),
            jnp.minimum(pick(bottom, first), pick(left, last)), jnp.minimum(pick(bottom, last), pick(right, last)))
    # into the next pending keys, which other programs update at the same time
    for key, d in zip(keys, ((0, 0),) + KEY_ORDER):
        atomic_min_keys(new_ref, nbs[3 * (d[0] + 1) + d[1] + 1], key, True)


def _bisect(v, p, iters):
    """The least key t with at least min(p, finite keys) of ``v`` <= t, by ``iters`` halvings (-1 if none)."""
    inf = jnp.float32(jnp.inf)
    count = lambda t: jnp.sum((v <= t).astype(jnp.int32))  # noqa: E731
    n_open = jnp.sum((v < inf).astype(jnp.int32))
    target = jnp.minimum(n_open, p)
    lo, hi = jnp.min(v), jnp.max(jnp.where(v < inf, v, jnp.float32(-jnp.inf)))

    def halve(_, c):
        lo, hi = c
        mid = lo + 0.5 * (hi - lo)
        ok = count(mid) >= target
        return jnp.where(ok, lo, mid), jnp.where(ok, mid, hi)

    lo, hi = jax.lax.fori_loop(0, iters, halve, (lo, hi))
    return jnp.where(n_open > 0, hi, -1.0)


def _tau_compact_kernel(pend_ref, it_in_ref, sel_ref, new_ref, it_ref, *, n, lanes, p, iters):
    """The threshold ``tau`` (:func:`_bisect`), then ``sel_ref[0]`` = how many tiles are chosen (key <= tau) and
    ``sel_ref[1:]`` every lane's tile, chosen first (a stable partition: a permutation of the lanes, so no two
    stores meet, masked or not), ``new_ref`` = the keys carried over (inf where chosen; the relax programs min
    their new keys into it) and ``it_ref`` (aliasing ``it_in_ref``) + 1 if any tile is chosen: the batch count,
    without an XLA op between the launches."""
    inf = jnp.float32(jnp.inf)
    i = jnp.arange(lanes, dtype=jnp.int32)
    valid = i < n
    v = plgpu.load(pend_ref.at[jnp.minimum(i, n - 1)], mask=valid, other=inf)
    tau = _bisect(v, p, iters)
    chosen = (v <= tau) & valid
    c = jnp.cumsum(chosen.astype(jnp.int32))  # chosen lanes up to and including this one
    count = jnp.sum(chosen.astype(jnp.int32))
    pos = jnp.where(chosen, c - 1, count + i - c)
    plgpu.store(sel_ref.at[1 + pos], i)
    sel_ref[0] = count
    it_ref[0] = it_ref[0] + (count > 0).astype(jnp.int32)
    # Lanes past the tiles address the dummy, written last (the interpreter writes masked lanes back too).
    plgpu.store(new_ref.at[jnp.where(valid, i, n)], jnp.where(chosen, inf, v), mask=valid)
    new_ref[n] = jnp.maximum(jnp.max(v), inf)  # inf, but traced: Triton's lowering takes a numpy float32 for an int


def select_tiles(keys, batch: int, *, n: int, it=None, interpret: bool = False, iters: int = 30):
    """A batch's head: choose the tiles with the least keys, in one program.

    Args:
        keys: ``(n + 1,)`` float32 pending keys >= 0 (inf = not pending; the last, a dummy's, inf).
        batch: how many to admit; n: the number of tiles; iters: bisection steps of the threshold (fewer may
            admit more keys, never fewer than min(batch, finite keys)).
        it: ``(1,)`` int32 batch count (default 0).
    Returns:
        ``((sel,), new, it)``: ``sel`` ``(1 + lanes,)`` int32, ``sel[0]`` the number of keys of ``keys[:n]`` at or
        under the threshold, ``sel[1:1 + sel[0]]`` their indices in order, the rest the other indices in order;
        ``new`` ``(n + 1,)``: ``keys`` with the chosen ones (and ``keys[n]``) set to inf; ``it`` plus one if any
        key was chosen.
    """
    lanes = max(16, 1 << (n - 1).bit_length())
    it = jnp.zeros((1,), jnp.int32) if it is None else it
    sel, new, it = pl.pallas_call(
        partial(_tau_compact_kernel, n=n, lanes=lanes, p=batch, iters=iters),
        out_shape=(jax.ShapeDtypeStruct((1 + lanes,), jnp.int32), jax.ShapeDtypeStruct((n + 1,), jnp.float32),
                   jax.ShapeDtypeStruct((1,), jnp.int32)),
        grid=(1,),
        input_output_aliases={1: 2},
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=min(8, max(1, lanes // 256)), num_stages=1),
    )(keys, it)
    return (sel,), new, it


def _switch_weights(w8, sw):
    """``sw``, or for one mode an all-inf plane: the kernel still takes a ref."""
    return jnp.full((1,) + w8.shape[1:], jnp.inf, jnp.float32) if sw.shape[0] == 0 else sw


def _lanes(s, interpret):
    """Vector width for windows of ``s`` cells a side, and whether the warp shuffle is exact there."""
    lanes = max(16, 1 << (s - 1).bit_length())
    # A shuffle stays within one warp; on the GPU it is used with 32 lanes (windows of 17 to 32 cells). The
    # interpreter's stand-in shifts any vector, so the tests run it on small windows.
    return lanes, interpret or lanes == 32


def _spill(s, m, lanes):
    """How far the stores may run past the last window: they address masked lanes too, unclipped (the
    interpreter writes every lane back, masked ones with the value it read, so clipped addresses would collide)."""
    return (lanes - s) * m * s + lanes


@partial(jax.jit, static_argnames=("batch", "rounds", "interpret", "depth", "tau_iters"))
def relax_select(vt, pending, nb, w8, sw, ring, it, *, batch: int, rounds: int = 1, interpret: bool = False,
                 depth: int, tau_iters: int):
    """One batch without a sort or a scatter: relax the ``batch`` tiles with the least pending keys, in place.

    Args:
        vt: ``(nT + 1, T, M, T)`` tile interiors (the last an all-inf dummy).
        pending: ``(nT + 1,)`` keys (inf = at its fixed point; the dummy's inf).
        nb: ``(9, nT)`` int each tile's neighbour (dy, dx) in ``_NB_ORDER``, ``nT`` (the dummy) off the grid.
        w8: ``(8, nT, S, M, S)`` move weights per tile window (S = T + 2) in row layout, ``DIRS`` order, inf at
            halo cells; sw: ``(M-1, nT, S, M, S)`` switch weights a -> a+d (d = 1..M-1), same layout.
        ring: ``(nT, 12, M, S)`` the halo cells' weights of the moves into the tile, as ``tiles._prepare``.
        it: ``(1,)`` int32 batch count.
        batch: tiles to relax; rounds: rounds of the four sweeps before the fixed-point test; interpret: run in
            Pallas' interpreter; depth, tau_iters: as :class:`.tiles.KernelOptions`.
    Returns:
        ``(vt, pending, it)`` after the batch: new interiors, the next pending keys (a tile's own key inf once it
        passed its local fixed-point test) and the count plus one if any tile was relaxed.
    """
    n1, t, m, _ = vt.shape
    nt = n1 - 1
    if nt > MAX_SELECT_TILES:
        raise ValueError(f"relax_select handles at most {MAX_SELECT_TILES} tiles, got {nt}")
    s = t + 2
    sw = _switch_weights(w8, sw)
    head, fill, it = select_tiles(pending, batch, n=nt, it=it, interpret=interpret, iters=tau_iters)
    lanes, shuffle = _lanes(s, interpret)
    spill = _spill(s, m, lanes)
    kernel = partial(_kernel, s=s, m=m, n_tiles=nt, lanes=lanes, rounds=rounds, interpret=interpret, depth=depth,
                     shuffle=shuffle)
    vt_new, new, x = pl.pallas_call(
        kernel,
        out_shape=(jax.ShapeDtypeStruct((vt.size,), jnp.float32), jax.ShapeDtypeStruct((n1,), jnp.float32),
                   jax.ShapeDtypeStruct((nt * s * m * s + spill,), jnp.float32)),
        grid=(nt,),
        input_output_aliases={1: 0, 6: 1},  # vt_in -> vt, fill -> new
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=max(1, lanes // 32), num_stages=1),
    )(*head, vt.reshape(-1), nb.astype(jnp.int32).reshape(-1), w8.reshape(-1), sw.reshape(-1),
      ring.reshape(-1), fill)
    return vt_new.reshape(vt.shape), new, it

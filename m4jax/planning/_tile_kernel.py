"""One batch of ``"tiles"`` relaxations as a single Pallas (Triton) kernel: the GPU path of :mod:`.tiled`.

Why a kernel: in XLA every line step of a Gauss-Seidel sweep is at least one kernel launch, so a batch's
4 x 32 dependent line steps cost ~0.5 ms on an H100 however few cells they touch. Here one program relaxes one
window (tile plus halo): it keeps the line it just wrote in registers, reads the neighbours' values at +-1 along
the line back from its own output after a block barrier (the "memory" exchange), and runs all line steps in
one launch. Measured on an H100 (1024^2, two modes, 32 x 32 tiles, batch 128): 18.5 ms per solve instead of
54.9 ms for the unrolled XLA path, same 101 batches, bit-identical values; ~121 us of a batch's ~182 us is
this kernel (~0.6 us per dependent line step: a store, barrier and reload through the cache each step).

Same relaxations as the XLA path (rows down, rows up, columns right, columns left, morphs after each line
instead of after each sweep), then the same exact local fixed-point test (:func:`.tiled._best_step`). Any order
of monotone relaxations reaches the same fixed point, and a window is only left once its test passes, so the
values are bit-identical to the XLA path's (checked on the H100 and, in Pallas' interpreter, by the tests).

Further variants, each aimed at part of the remaining per-step latency or per-batch glue, pass the same
interpreter tests (selected through ``tiled._KERNEL_OPTS``): ``prefetch`` issues a line's own values and
weights one step early; ``exchange="reduce"`` computes the 3-point stencil as a banded (min, +) product over the
previous line held in registers (Triton does the cross-lane exchange; no barrier per step); ``parallel`` runs
the four cone sweeps side by side in their own buffers and takes their minimum (a quarter of the dependent line
steps per round, four chains to overlap; a few more batches: 73 instead of 62 at 480^2 in the interpreter);
:func:`relax_tiles` (``fused``) gathers the window from the tiles and computes the neighbours' keys on chip,
and with ``inplace`` writes the new interiors straight back into the tile array.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plgpu

from m4jax.planning.costmap import DIRS

_IDX = {d: i for i, d in enumerate(DIRS)}
# (rows?, reverse?, three directions in order of offset -1, 0, +1 along the line): rows down, rows up,
# columns right, columns left; a reverse sweep visits lines from the far end and reads line l + 1.
_SWEEPS = (
    (True, True, ((1, -1), (1, 0), (1, 1))),
    (True, False, ((-1, -1), (-1, 0), (-1, 1))),
    (False, True, ((-1, 1), (0, 1), (1, 1))),
    (False, False, ((-1, -1), (0, -1), (1, -1))),
)


def _kernel(*refs, s, m, n_tiles, lanes, rounds, interpret, exchange, fused, prefetch, parallel, inplace,
            transposed):
    refs = list(refs)
    if transposed:  # the weights again with rows and columns swapped, for coalesced column sweeps
        w8t_ref, swt_ref = refs.pop(6 if fused else 4), refs.pop(6 if fused else 4)
    if fused:
        if inplace:  # vt_ref is also the output ``out_ref`` (aliased): the new interior goes straight back
            idx_ref, vt_ref, nb_ref, w8_ref, sw_ref, ring_ref, out_ref, x_ref, keys_ref = refs
        else:
            idx_ref, vt_ref, nb_ref, w8_ref, sw_ref, ring_ref, x_ref, keys_ref = refs
    else:
        idx_ref, x0_ref, w8_ref, sw_ref, x_ref, left_ref = refs
    inf = jnp.float32(jnp.inf)
    p = pl.program_id(0)
    t = idx_ref[p]
    win = s * m * s
    # parallel: + 4 sweep buffers; transposed: + the window with rows and columns swapped
    xb, wb, plane = p * win * (5 if parallel else 2 if transposed else 1), t * win, n_tiles * win
    lane = jnp.arange(lanes, dtype=jnp.int32)
    on = lane < s
    lane_c = jnp.minimum(lane, s - 1)  # loads: masked lanes still get in-window addresses

    def barrier():
        if not interpret:  # the interpreter runs programs one after another
            plgpu.debug_barrier()

    def cell(rows, line, mode, pos):  # offset in a window of the cell at position ``pos`` on a row/column line
        return ((line * m + mode) * s + pos) if rows else ((pos * m + mode) * s + line)

    def load_x(rows, line, mode, off=0, buf=0):
        q = lane + off
        ok = on & (q >= 0) & (q < s)
        return plgpu.load(x_ref.at[xb + buf * win + cell(rows, line, mode, jnp.clip(q, 0, s - 1))], mask=ok,
                          other=inf)

    def load_w(ref, k, rows, line, mode):
        return plgpu.load(ref.at[k * plane + wb + cell(rows, line, mode, lane_c)], mask=on, other=inf)

    tt = s - 2
    i32 = lambda b: b.astype(jnp.int32)  # noqa: E731  (Triton lowering: no int x bool products)
    if fused:  # the window straight from the tiles: interior from tile t, halo from its neighbours' edges
        nbs = [nb_ref[k * n_tiles + t] for k in range(9)]  # (dy, dx) row-major over -1, 0, 1
        dx = 1 - i32(lane == 0) + i32(lane >= s - 1)
        cc = jnp.clip(lane - 1 + tt * i32(lane == 0) - tt * i32(lane == s - 1), 0, tt - 1)

    def copy(r, _):
        if fused:
            dy = 1 - i32(r == 0) + i32(r == s - 1)
            rr = r - 1 + tt * i32(r == 0) - tt * i32(r == s - 1)
            k = 3 * dy + dx
            src = nbs[0]
            for j in range(1, 9):
                src = jnp.where(k == j, nbs[j], src)
        for a in range(m):
            if fused:
                v = plgpu.load(vt_ref.at[((src * tt + rr) * m + a) * tt + cc], mask=on, other=inf)
            else:
                v = plgpu.load(x0_ref.at[p * win + cell(True, r, a, lane_c)], mask=on, other=inf)
            plgpu.store(x_ref.at[xb + cell(True, r, a, lane)], v, mask=on)
        return 0

    jax.lax.fori_loop(0, s, copy, 0)
    barrier()

    row, col = lane[:, None], lane[None, :]
    per = 4 + (m - 1)  # per mode: own value, three move weights, m - 1 switch weights

    def ahead(rows, ks, line, buf):  # what step ``line`` reads that no step of its sweep writes; with
        # ``prefetch`` it is issued a step early, so its L2 latency overlaps the previous step
        w_ref, s_ref = (w8t_ref, swt_ref) if transposed and buf == 1 else (w8_ref, sw_ref)
        out = []
        for a in range(m):
            out += [load_x(rows, line, a, buf=buf)] + [load_w(w_ref, k, rows, line, a) for k in ks]
            out += [load_w(s_ref, d - 1, rows, line, a) for d in range(1, m)]
        return tuple(out)

    def lay(sweep, buf):  # in the transposed buffer a column sweep reads and writes its lines as rows
        rows, reverse, dirs = sweep
        return (True, reverse, dirs) if transposed and buf == 1 else sweep

    def step(sweep, i, carry, buf):  # line ``i`` of one sweep; ``carry``: the line before and prefetched loads
        rows, reverse, dirs = lay(sweep, buf)
        ks = [_IDX[d] for d in dirs]
        prev, got = carry
        line = s - 2 - i if reverse else 1 + i
        src = line + 1 if reverse else line - 1
        if prefetch:
            nxt = ahead(rows, ks, jnp.clip(line - 1 if reverse else line + 1, 1, s - 2), buf)
        else:
            got, nxt = ahead(rows, ks, line, buf), ()
        ys = []
        for a in range(m):
            x, w_lo, w_mid, w_hi = got[per * a : per * a + 4]
            if exchange == "reduce":
                # The 3-point stencil as a banded (min, +) product over the previous line: no memory trip.
                band = jnp.where(col == row - 1, w_lo[:, None], jnp.where(
                    col == row, w_mid[:, None], jnp.where(col == row + 1, w_hi[:, None], inf)))
                ys.append(jnp.minimum(x, jnp.min(band + prev[a][None, :], axis=1)))
            else:  # the previous line's neighbours at +-1 read back from this window's output
                ys.append(jnp.minimum(jnp.minimum(x, w_mid + prev[a]), jnp.minimum(
                    w_lo + load_x(rows, src, a, -1, buf), w_hi + load_x(rows, src, a, 1, buf))))
        for d in range(1, m):  # morphs, as tiled._morph
            sw = [got[per * a + 4 + d - 1] for a in range(m)]
            ys = [jnp.minimum(ys[a], sw[a] + ys[(a + d) % m]) for a in range(m)]
        for a in range(m):
            plgpu.store(x_ref.at[xb + buf * win + cell(rows, line, a, lane)], ys[a], mask=on)
        return tuple(ys), nxt

    def start(sweep, buf):
        rows, reverse, dirs = lay(sweep, buf)
        first = tuple(load_x(rows, s - 1 if reverse else 0, a, buf=buf) for a in range(m))
        return first, ahead(rows, [_IDX[d] for d in dirs], s - 2 if reverse else 1, buf) if prefetch else ()

    def sweeps(group):  # sweeps ``group`` (index, buffer) side by side, one line step of each per trip
        def body(i, carries):
            out = tuple(step(_SWEEPS[k], i, c, buf) for (k, buf), c in zip(group, carries))
            if exchange != "reduce":
                barrier()  # the next line reads this one's neighbours at +-1 (other threads' cells)
            return out

        jax.lax.fori_loop(0, s - 2, body, tuple(start(_SWEEPS[k], buf) for k, buf in group))
        if exchange == "reduce":
            barrier()  # the next sweep reads this one's lines across

    def spread(r, _):  # parallel: each sweep starts from the window in its own buffer
        for a in range(m):
            v = load_x(True, r, a)
            for buf in range(1, 5):
                plgpu.store(x_ref.at[xb + buf * win + cell(True, r, a, lane)], v, mask=on)
        return 0

    def gather(r, _):  # parallel: the window is the least of the four sweeps' results
        for a in range(m):
            v = load_x(True, r, a, buf=1)
            for buf in range(2, 5):
                v = jnp.minimum(v, load_x(True, r, a, buf=buf))
            plgpu.store(x_ref.at[xb + cell(True, r, a, lane)], v, mask=on)
        return 0

    def flip(src, dst):  # line r of buffer dst = the r-th column of buffer src
        def body(r, _):
            for a in range(m):
                plgpu.store(x_ref.at[xb + dst * win + cell(True, r, a, lane)], load_x(False, r, a, buf=src),
                            mask=on)
            return 0

        return body

    for _ in range(rounds):
        if parallel:
            # Four independent cone sweeps at once from the same window, then their minimum: a quarter of the
            # dependent line steps per round (four chains overlap their latency), fewer paths settled per round.
            jax.lax.fori_loop(0, s, spread, 0)
            barrier()
            sweeps([(k, k + 1) for k in range(4)])
            jax.lax.fori_loop(0, s, gather, 0)
            barrier()
        elif transposed:
            # Column lines are strided in the row layout: 32 lanes on 32 cache lines per load. Two strided
            # copies (s x M loads each) instead of ~2 x s x 7M in the column sweeps.
            sweeps([(0, 0)])
            sweeps([(1, 0)])
            jax.lax.fori_loop(0, s, flip(0, 1), 0)
            barrier()
            sweeps([(2, 1)])
            sweeps([(3, 1)])
            jax.lax.fori_loop(0, s, flip(1, 0), 0)
            barrier()
        else:
            for k in range(4):
                sweeps([(k, 0)])

    def test(r, acc):  # the best one-step value per interior cell of row r (tiled._best_step)
        xs = [load_x(True, r, a) for a in range(m)]
        for a in range(m):
            best = inf
            for k, (dr, dc) in enumerate(DIRS):
                best = jnp.minimum(best, load_w(w8_ref, k, True, r, a) + load_x(True, r + dr, a, dc))
            for d in range(1, m):
                best = jnp.minimum(best, load_w(sw_ref, d - 1, True, r, a) + xs[(a + d) % m])
            acc = jnp.minimum(acc, jnp.where(best < xs[a], best, inf))
        return acc

    acc = jax.lax.fori_loop(1, s - 1, test, jnp.full((lanes,), inf))
    if not fused:
        left_ref[p] = jnp.min(acc)
        return

    def gain(rows, halo_line, inner_line, k):  # tiled._ring_gain for one side: (lanes,) along the side
        g = jnp.full((lanes,), inf)
        for a in range(m):
            cand = inf
            for o in (-1, 0, 1):
                wgt = plgpu.load(ring_ref.at[((t * 12 + 3 * k + o + 1) * m + a) * s + lane_c], mask=on, other=inf)
                cand = jnp.minimum(cand, wgt + load_x(rows, inner_line, a, o))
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
    for j, key in enumerate(keys):  # own key, then the neighbours in tiled.KEY_ORDER
        keys_ref[p * 9 + j] = key
    if inplace:
        # Other programs of this launch may read this tile's edge as their halo meanwhile: old or new, either is
        # a valid upper bound, and a neighbour that read old values is marked by this tile's keys above.
        def put(r, _):  # interior row r: lane j holds window column j + 1 (unclipped store addresses, as above)
            for a in range(m):
                plgpu.store(out_ref.at[((t * tt + r - 1) * m + a) * tt + lane], load_x(True, r, a, 1),
                            mask=lane < tt)
            return 0

        jax.lax.fori_loop(1, s - 1, put, 0)


_NB_ORDER = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1))


def _launch(p, s, m, w8, sw, n_keys, ins, *, fused, rounds, interpret, exchange, warps, prefetch, parallel,
            inplace=False, wt=None):
    """Run :func:`_kernel` over ``p`` windows; returns the (P, S, M, S) windows and (P, n_keys) keys."""
    if sw.shape[0] == 0:  # one mode: the kernel still takes a ref
        sw = jnp.full((1,) + w8.shape[1:], jnp.inf, jnp.float32)
        wt = None if wt is None else (wt[0], sw)
    lanes = max(16, 1 << (s - 1).bit_length())
    # Stores address masked lanes too, unclipped: the interpreter writes every lane back (masked ones with the
    # value it read), so clipped addresses would collide; they may run past the last window by this much.
    spill = (lanes - s) * m * s + lanes
    transposed = wt is not None and not parallel
    nbuf = 5 if parallel else 2 if transposed else 1
    kernel = partial(_kernel, s=s, m=m, n_tiles=w8.shape[1], lanes=lanes, rounds=rounds, interpret=interpret,
                     exchange=exchange, fused=fused, prefetch=prefetch, parallel=parallel,
                     inplace=inplace, transposed=transposed)
    ins = [a.reshape(-1) for a in ins]
    ins = ins[:-1] + [w8.reshape(-1), sw.reshape(-1)] + ins[-1:] if fused else ins + [w8.reshape(-1), sw.reshape(-1)]
    if transposed:
        ins += [a.reshape(-1) for a in wt]
    shapes = (jax.ShapeDtypeStruct((p * nbuf * s * m * s + spill,), jnp.float32),
              jax.ShapeDtypeStruct((p * n_keys,), jnp.float32))
    out = pl.pallas_call(
        kernel,
        out_shape=((jax.ShapeDtypeStruct(ins[1].shape, jnp.float32),) if inplace else ()) + shapes,
        grid=(p,),
        input_output_aliases={1: 0} if inplace else {},
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=warps or max(1, lanes // 32), num_stages=1),
    )(*ins)
    x, keys = out[-2:]
    x = out[0] if inplace else x[: p * nbuf * s * m * s].reshape(p, nbuf, s, m, s)[:, 0]
    return x, keys.reshape(p, n_keys)


@partial(jax.jit, static_argnames=("rounds", "interpret", "exchange", "warps", "prefetch", "parallel", "inplace"))
def relax_tiles(vt, idx, nb, w8, sw, ring, wt=None, *, rounds: int = 1, interpret: bool = False,
                exchange: str = "memory", warps: int | None = None, prefetch: bool = False, parallel: bool = False,
                inplace: bool = False):
    """Relax tiles ``idx`` in one kernel, windows gathered and neighbour keys computed on chip.

    Args:
        vt: ``(nT + 1, T, M, T)`` tile interiors (the last an all-inf dummy); ``nb``: ``(9, nT)`` each tile's
            neighbour (dy, dx) row-major, ``nT`` off the grid; ``ring``: ``(nT, 12, M, S)`` as tiled._prepare.
        Others as :func:`relax_windows`.
    Returns:
        ``(x, keys)``: the relaxed ``(P, S, M, S)`` windows and ``(P, 9)`` keys: the tile's own (inf = at its
        local fixed point), then the value it offers each neighbour in ``tiled.KEY_ORDER`` (inf = none improved).
        With ``inplace``, ``x`` is ``vt`` with the new interiors written by the kernel itself (no scatter).
    """
    _, t, m, _ = vt.shape
    ins = [idx.astype(jnp.int32), vt, nb.astype(jnp.int32), ring]
    x, keys = _launch(idx.shape[0], t + 2, m, w8, sw, 9, ins, fused=True, rounds=rounds, interpret=interpret,
                      exchange=exchange, warps=warps, prefetch=prefetch, parallel=parallel, inplace=inplace, wt=wt)
    return (x.reshape(vt.shape) if inplace else x), keys


@partial(jax.jit, static_argnames=("rounds", "interpret", "exchange", "warps", "prefetch", "parallel"))
def relax_windows(x0, idx, w8, sw, wt=None, *, rounds: int = 1, interpret: bool = False, exchange: str = "memory",
                  warps: int | None = None, prefetch: bool = False, parallel: bool = False):
    """Relax a batch of windows in one kernel.

    Args:
        x0: ``(P, S, M, S)`` windows (tile plus one-cell halo), lines on axis 1.
        idx: ``(P,)`` int32, each window's tile.
        w8: ``(8, nT, S, M, S)`` move weights per tile window in row layout, ``DIRS`` order, inf at halo cells.
        sw: ``(M-1, nT, S, M, S)`` switch weights a -> a+d (d = 1..M-1), same layout.
        wt: optional ``(w8, sw)`` with axes 2 and 4 swapped: column sweeps then run on a transposed copy of
            the window, every load coalesced.
        rounds: rounds of the four sweeps before the fixed-point test.
    Returns:
        ``(x, left)``: the relaxed windows and, per window, the least value one more step would still improve
        (inf = at its local fixed point).
    """
    p, s, m, _ = x0.shape
    x, left = _launch(p, s, m, w8, sw, 1, [idx.astype(jnp.int32), x0], fused=False, rounds=rounds,
                      interpret=interpret, exchange=exchange, warps=warps, prefetch=prefetch, parallel=parallel,
                      wt=wt)
    return x, left[:, 0]

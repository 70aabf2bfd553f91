"""One batch of ``"tiles"`` relaxations as a single Pallas (Triton) kernel: the GPU path of :mod:`.tiled`.

Why a kernel: in XLA every line step of a Gauss-Seidel sweep is at least one kernel launch, so a batch's
4 x 32 dependent line steps cost ~0.5 ms on an H100 however few cells they touch. Here one program relaxes one
window (tile plus halo): it keeps the line it just wrote in registers, reads the neighbours' values at +-1 along
the line back from its own output after a block barrier, and runs all line steps in one launch.

Same relaxations as the XLA path (rows down, rows up, columns right, columns left, morphs after each line
instead of after each sweep), then the same exact local fixed-point test (:func:`.tiled._best_step`). Any order
of monotone relaxations reaches the same fixed point, and a window is only left once its test passes, so the
values are bit-identical to the XLA path's (checked on the H100 and, in Pallas' interpreter, by the tests).

Two entry points: :func:`relax_windows` takes windows XLA gathered; :func:`relax_tiles` (the GPU default,
``tiled.KERNEL_DEFAULT``) gathers each window from the tile array itself and computes the neighbours' keys on
chip, so a batch is a top_k, this kernel and two scatters. ``prefetch`` issues a line's own values and weights
one step early. Measured on an H100 (1024^2, two modes, 24 x 24 tiles, one lease, bit-identical): 14.85 ms per
solve with relax_windows, 13.96 ms with relax_tiles + prefetch (the XLA path with unrolled loops: 40.6 ms); the
kernel is ~71 us of a batch's ~120 us, top_k's sort ~16 us.

Tried on the same H100 and dropped (each slower; the code is in the history at 03efa57): the 3-point stencil as
a banded (min, +) product over the previous line in registers, no barrier per step (29.5 ms); the four sweeps
side by side in their own buffers, then their minimum (19.9 ms, 149 batches instead of 119); column sweeps on a
transposed copy of the window so every load is coalesced (16.5 vs 14.3 ms); the interiors written by the
kernel into the tile array instead of a scatter (no change). This suggests the kernel's time follows the loads
and instructions its single warp issues, rather than the number of dependent line steps or uncoalesced loads.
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


def _kernel(*refs, s, m, n_tiles, lanes, rounds, interpret, fused, prefetch):
    if fused:
        idx_ref, vt_ref, nb_ref, w8_ref, sw_ref, ring_ref, x_ref, keys_ref = refs
    else:
        idx_ref, x0_ref, w8_ref, sw_ref, x_ref, left_ref = refs
    inf = jnp.float32(jnp.inf)
    p = pl.program_id(0)
    t = idx_ref[p]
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

    def load_x(rows, line, mode, off=0):
        q = lane + off
        ok = on & (q >= 0) & (q < s)
        return plgpu.load(x_ref.at[xb + cell(rows, line, mode, jnp.clip(q, 0, s - 1))], mask=ok, other=inf)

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
                v = plgpu.load(x0_ref.at[xb + cell(True, r, a, lane_c)], mask=on, other=inf)
            plgpu.store(x_ref.at[xb + cell(True, r, a, lane)], v, mask=on)
        return 0

    jax.lax.fori_loop(0, s, copy, 0)
    barrier()

    per = 4 + (m - 1)  # per mode: own value, three move weights, m - 1 switch weights

    def sweep(rows, reverse, dirs):
        ks = [_IDX[d] for d in dirs]

        def ahead(line):  # what step ``line`` reads that no step of this sweep writes; with ``prefetch`` it is
            # issued a step early, so its L2 latency overlaps the previous step
            out = []
            for a in range(m):
                out += [load_x(rows, line, a)] + [load_w(w8_ref, k, rows, line, a) for k in ks]
                out += [load_w(sw_ref, d - 1, rows, line, a) for d in range(1, m)]
            return tuple(out)

        def body(i, carry):
            prev, got = carry
            line = s - 2 - i if reverse else 1 + i
            src = line + 1 if reverse else line - 1
            if prefetch:
                nxt = ahead(jnp.clip(line - 1 if reverse else line + 1, 1, s - 2))
            else:
                got, nxt = ahead(line), ()
            ys = []
            for a in range(m):
                x, w_lo, w_mid, w_hi = got[per * a : per * a + 4]
                # the previous line's neighbours at +-1 read back from this window's output
                ys.append(jnp.minimum(jnp.minimum(x, w_mid + prev[a]), jnp.minimum(
                    w_lo + load_x(rows, src, a, -1), w_hi + load_x(rows, src, a, 1))))
            for d in range(1, m):  # morphs, as tiled._morph
                sw = [got[per * a + 4 + d - 1] for a in range(m)]
                ys = [jnp.minimum(ys[a], sw[a] + ys[(a + d) % m]) for a in range(m)]
            for a in range(m):
                plgpu.store(x_ref.at[xb + cell(rows, line, a, lane)], ys[a], mask=on)
            barrier()  # the next line reads this one's neighbours at +-1 (other threads' cells)
            return tuple(ys), nxt

        first = tuple(load_x(rows, s - 1 if reverse else 0, a) for a in range(m))
        jax.lax.fori_loop(0, s - 2, body, (first, ahead(s - 2 if reverse else 1) if prefetch else ()))

    for _ in range(rounds):
        for rows, reverse, dirs in _SWEEPS:
            sweep(rows, reverse, dirs)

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


_NB_ORDER = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1))


def _launch(p, s, m, w8, sw, n_keys, ins, *, fused, rounds, interpret, warps, prefetch):
    """Run :func:`_kernel` over ``p`` windows; returns the (P, S, M, S) windows and (P, n_keys) keys."""
    if sw.shape[0] == 0:  # one mode: the kernel still takes a ref
        sw = jnp.full((1,) + w8.shape[1:], jnp.inf, jnp.float32)
    lanes = max(16, 1 << (s - 1).bit_length())
    # Stores address masked lanes too, unclipped: the interpreter writes every lane back (masked ones with the
    # value it read), so clipped addresses would collide; they may run past the last window by this much.
    spill = (lanes - s) * m * s + lanes
    kernel = partial(_kernel, s=s, m=m, n_tiles=w8.shape[1], lanes=lanes, rounds=rounds, interpret=interpret,
                     fused=fused, prefetch=prefetch)
    ins = [a.reshape(-1) for a in ins]
    ins = ins[:-1] + [w8.reshape(-1), sw.reshape(-1)] + ins[-1:] if fused else ins + [w8.reshape(-1), sw.reshape(-1)]
    x, keys = pl.pallas_call(
        kernel,
        out_shape=(jax.ShapeDtypeStruct((p * s * m * s + spill,), jnp.float32),
                   jax.ShapeDtypeStruct((p * n_keys,), jnp.float32)),
        grid=(p,),
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=warps or max(1, lanes // 32), num_stages=1),
    )(*ins)
    return x[: p * s * m * s].reshape(p, s, m, s), keys.reshape(p, n_keys)


@partial(jax.jit, static_argnames=("rounds", "interpret", "warps", "prefetch"))
def relax_tiles(vt, idx, nb, w8, sw, ring, *, rounds: int = 1, interpret: bool = False, warps: int | None = None,
                prefetch: bool = False):
    """Relax tiles ``idx`` in one kernel, windows gathered and neighbour keys computed on chip.

    Args:
        vt: ``(nT + 1, T, M, T)`` tile interiors (the last an all-inf dummy); ``nb``: ``(9, nT)`` each tile's
            neighbour (dy, dx) row-major, ``nT`` off the grid; ``ring``: ``(nT, 12, M, S)`` as tiled._prepare.
        Others as :func:`relax_windows`.
    Returns:
        ``(x, keys)``: the relaxed ``(P, S, M, S)`` windows and ``(P, 9)`` keys: the tile's own (inf = at its
        local fixed point), then the value it offers each neighbour in ``tiled.KEY_ORDER`` (inf = none improved).
    """
    _, t, m, _ = vt.shape
    ins = [idx.astype(jnp.int32), vt, nb.astype(jnp.int32), ring]
    return _launch(idx.shape[0], t + 2, m, w8, sw, 9, ins, fused=True, rounds=rounds, interpret=interpret,
                   warps=warps, prefetch=prefetch)


@partial(jax.jit, static_argnames=("rounds", "interpret", "warps", "prefetch"))
def relax_windows(x0, idx, w8, sw, *, rounds: int = 1, interpret: bool = False, warps: int | None = None,
                  prefetch: bool = False):
    """Relax a batch of windows in one kernel.

    Args:
        x0: ``(P, S, M, S)`` windows (tile plus one-cell halo), lines on axis 1.
        idx: ``(P,)`` int32, each window's tile.
        w8: ``(8, nT, S, M, S)`` move weights per tile window in row layout, ``DIRS`` order, inf at halo cells.
        sw: ``(M-1, nT, S, M, S)`` switch weights a -> a+d (d = 1..M-1), same layout.
        rounds: rounds of the four sweeps before the fixed-point test.
        prefetch: issue each line's own values and weights one line step early.
    Returns:
        ``(x, left)``: the relaxed windows and, per window, the least value one more step would still improve
        (inf = at its local fixed point).
    """
    p, s, m, _ = x0.shape
    x, left = _launch(p, s, m, w8, sw, 1, [idx.astype(jnp.int32), x0], fused=False, rounds=rounds,
                      interpret=interpret, warps=warps, prefetch=prefetch)
    return x, left[:, 0]

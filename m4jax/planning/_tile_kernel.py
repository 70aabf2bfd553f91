"""One batch of ``"tiles"`` relaxations as a single Pallas (Triton) kernel: the GPU path of :mod:`.tiled`.

Why a kernel: in XLA every line step of a Gauss-Seidel sweep is at least one kernel launch, so a batch's
4 x 32 dependent line steps cost ~0.5 ms on an H100 however few cells they touch. Here one program relaxes one
window: it keeps the line it just wrote in registers, reads the neighbours' values at +-1 along the line back
from its own output (L1) after a block barrier, and never leaves the chip between line steps.

Same relaxations as the XLA path (rows down, rows up, columns right, columns left, morphs after each line
instead of after each sweep), then the same exact local fixed-point test (:func:`.tiled._best_step`). Any order
of monotone relaxations reaches the same fixed point, and the caller only uses a window's result once its
test passes, so values are bit-identical to the XLA path's.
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


def _kernel(idx_ref, x0_ref, w8_ref, sw_ref, x_ref, left_ref, *, s, m, n_tiles, lanes, rounds, interpret,
            exchange):
    inf = jnp.float32(jnp.inf)
    p = pl.program_id(0)
    t = idx_ref[p]
    win = s * m * s
    xb, wb, plane = p * win, t * win, n_tiles * win
    lane = jnp.arange(lanes, dtype=jnp.int32)
    on = lane < s
    lane_c = jnp.minimum(lane, s - 1)  # loads: masked lanes still get in-window addresses
    row, col = lane[:, None], lane[None, :]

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

    def copy(r, _):
        for a in range(m):
            v = plgpu.load(x0_ref.at[xb + cell(True, r, a, lane_c)], mask=on, other=inf)
            plgpu.store(x_ref.at[xb + cell(True, r, a, lane)], v, mask=on)
        return 0

    jax.lax.fori_loop(0, s, copy, 0)
    barrier()

    def sweep(rows, reverse, dirs):
        ks = [_IDX[d] for d in dirs]

        def ahead(line):  # what step ``line`` reads that no step of this sweep writes: issued a step early,
            # so the L2 latency of the weights overlaps the previous step's barrier
            out = []
            for a in range(m):
                out += [load_x(rows, line, a)] + [load_w(w8_ref, k, rows, line, a) for k in ks]
                out += [load_w(sw_ref, d - 1, rows, line, a) for d in range(1, m)]
            return tuple(out)

        per = 4 + (m - 1)

        def body(i, carry):
            prev, got = carry
            line = s - 2 - i if reverse else 1 + i
            src = line + 1 if reverse else line - 1
            nxt = ahead(jnp.clip(line - 1 if reverse else line + 1, 1, s - 2))
            ys = []
            for a in range(m):
                x, w_lo, w_mid, w_hi = got[per * a : per * a + 4]
                if exchange == "reduce":  # the 3-point stencil as a banded (min, +) product: no memory trip
                    band = jnp.where(col == row - 1, w_lo[:, None], jnp.where(
                        col == row, w_mid[:, None], jnp.where(col == row + 1, w_hi[:, None], inf)))
                    y = jnp.minimum(x, jnp.min(band + prev[a][None, :], axis=1))
                else:
                    y = jnp.minimum(jnp.minimum(x, w_mid + prev[a]),
                                    jnp.minimum(w_lo + load_x(rows, src, a, -1), w_hi + load_x(rows, src, a, 1)))
                ys.append(y)
            for d in range(1, m):  # morphs, as tiled._morph
                sw = [got[per * a + 4 + d - 1] for a in range(m)]
                ys = [jnp.minimum(ys[a], sw[a] + ys[(a + d) % m]) for a in range(m)]
            for a in range(m):
                plgpu.store(x_ref.at[xb + cell(rows, line, a, lane)], ys[a], mask=on)
            if exchange != "reduce":
                barrier()  # the next line reads this one's neighbours at +-1 (other threads' cells)
            return tuple(ys), nxt

        first = tuple(load_x(rows, s - 1 if reverse else 0, a) for a in range(m))
        jax.lax.fori_loop(0, s - 2, body, (first, ahead(s - 2 if reverse else 1)))
        barrier()  # the next sweep reads this one's lines across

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
    left_ref[p] = jnp.min(acc)


@partial(jax.jit, static_argnames=("rounds", "interpret", "exchange", "warps"))
def relax_windows(x0, idx, w8, sw, *, rounds: int = 1, interpret: bool = False, exchange: str = "reduce",
                  warps: int | None = None):
    """Relax a batch of windows in one kernel.

    Args:
        x0: ``(P, S, M, S)`` windows (tile plus one-cell halo), lines on axis 1.
        idx: ``(P,)`` int32, each window's tile.
        w8: ``(8, nT, S, M, S)`` move weights per tile window in row layout, ``DIRS`` order, inf at halo cells.
        sw: ``(M-1, nT, S, M, S)`` switch weights a -> a+d (d = 1..M-1), same layout.
        rounds: rounds of the four sweeps before the fixed-point test.
    Returns:
        ``(x, left)``: the relaxed windows and, per window, the least value one more step would still improve
        (inf = at its local fixed point).
    """
    p, s, m, _ = x0.shape
    n_tiles = w8.shape[1]
    if sw.shape[0] == 0:  # one mode: the kernel still takes a ref
        sw = jnp.full((1,) + w8.shape[1:], jnp.inf, jnp.float32)
    lanes = max(16, 1 << (s - 1).bit_length())
    # Stores address masked lanes too, unclipped: the interpreter writes every lane back (masked ones with the
    # value it read), so clipped addresses would collide; they may run past the last window by this much.
    spill = (lanes - s) * m * s + lanes
    kernel = partial(_kernel, s=s, m=m, n_tiles=n_tiles, lanes=lanes, rounds=rounds, interpret=interpret,
                     exchange=exchange)
    x, left = pl.pallas_call(
        kernel,
        out_shape=(jax.ShapeDtypeStruct((p * s * m * s + spill,), jnp.float32),
                   jax.ShapeDtypeStruct((p,), jnp.float32)),
        grid=(p,),
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=warps or max(1, lanes // 32), num_stages=1),
    )(idx.astype(jnp.int32), x0.reshape(-1), w8.reshape(-1), sw.reshape(-1))
    return x[: p * s * m * s].reshape(p, s, m, s), left

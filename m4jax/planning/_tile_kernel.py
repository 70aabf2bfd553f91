"""One batch of ``"tiles"`` relaxations in Pallas (Triton) kernels: the GPU path of :mod:`.tiled`.

Why a kernel: in XLA every line step of a Gauss-Seidel sweep is at least one kernel launch, so a batch's
4 x 32 dependent line steps cost ~0.5 ms on an H100 however few cells they touch. Here one program relaxes one
window (tile plus halo): it keeps the line it just wrote in registers and runs all line steps in one launch.
The neighbours at +-1 along the previous line come from the other lanes by a warp shuffle (``shuffle``: inline
PTX ``shfl.sync``; Triton puts element i of a 32-element vector on lane i of a one-warp program), or are read
back from the program's own output after a block barrier.

Same relaxations as the XLA path (rows down, rows up, columns right, columns left, morphs after each line
instead of after each sweep), then the same exact local fixed-point test (:func:`.tiled._best_step`). Any order
of monotone relaxations reaches the same fixed point, and a window is only left once its test passes, so the
values are bit-identical to the XLA path's (checked on the H100 and, in Pallas' interpreter, by the tests).

Three entry points: :func:`relax_windows` takes windows XLA gathered; :func:`relax_tiles` gathers each window
from the tile array itself and computes the neighbours' keys on chip (a batch is then a top_k, this kernel and
two scatters); :func:`relax_select` (the GPU default, ``tiled.KERNEL_DEFAULT``) drops the sort and the scatters:
a one-program kernel bisects for the batch's key threshold, one program per tile relaxes the tiles under it in
place and min-combines the new keys with atomics. ``depth`` issues a line's own values and weights that many
steps early (default 4); ``bulk`` copies the window in with every load before the stores and prefetches the
test's rows; ``lean`` (default) runs ``depth`` line steps per loop trip with each step's loads issued after its
line, so the prefetch queue never rotates through register moves (a move waits for its load: that is why depth 2
alone gained nothing), and loads and shifts without masks: 105 -> 68 SASS instructions per line step;
``lean_test`` (default) does the same for the fixed-point test, six rows per trip (205 -> 134 per row);
``tau_iters`` (default 10) bisects the threshold coarser; ``relaxed`` (default) min-combines the keys with one
relaxed integer atomic each (:mod:`._atomics`) instead of Pallas' two acquire-release ones, whose SASS
(``MEMBAR`` + ``ATOMG`` + ``CCTL.IVALL``) waits on each and invalidates the SM's L1 every time.
``compact`` (default): the threshold kernel lists the chosen tiles first and carries the other keys over, and
program p relaxes the p-th chosen tile, so the chosen ones spread over the SMs (at most 2 an SM instead of 4-5);
``gpu_count`` (default): it also counts the batches, so no XLA op runs between a batch's two launches.
Measured on an H100 (1024^2, two modes, 24 x 24 tiles, two rounds per batch, all bit-identical to the XLA path):
the default 5.43 ms per solve, without ``gpu_count`` 5.54-5.70 in the same run (5.63 in the lease before, against
7.06 without ``compact``; 5.62 against 6.77 on an H200); the history is in ``tiled.KERNEL_DEFAULT``'s docstring.
With 20 x 20 tiles and one round (now the default schedule, ``tiled.GPU_TILE``): 4.71 ms, 127 batches of 37 us
(interleaved A/B; BENCHMARKS.md planner-gpu 4.6 ms).
Where the time goes: ``tprof`` (profiling only) reads the SM's clock inside each program at every phase. With the
default before (H200, 1.98 GHz): 101k cycles per program (51 us): copy-in 1.8k, row sweeps 343 cycles per line step,
column sweeps 480, test 7.3k, keys 11.5k. On an H100 (1.98 GHz): ``relaxed`` cut the keys to 1.8k; depth 4 (with
``warm``) the line steps to 274 / 422 cycles. A line step is a handful of dependent instructions; the rest is
waiting on loads (the values a step reads were stored by the sweep before, and column lines are strided). ``regs``
(tested in the interpreter, not yet timed) therefore keeps the window in registers, one orientation at a time: each
orientation's two sweeps unrolled, its lines loaded at once and stored at once, so a step waits only on its weights,
loaded far ahead. Its compile had not finished after 250 s on the GPU host (with ``round_loop``), nor after 38
minutes on the 2-core VM.
Why the default compiles slowly: Triton's coalesce pass takes, for every memory op, the whole connected def-use
slice of the function, so its time grows as memory ops x function size (the default at 16 x 16 tiles, one round:
54 s in that pass, every other TTGIR pass under 0.1 s). ``regs`` unrolled, same size: 187 s in that pass, 2 s for
everything else (LLVM, PTX, cubin); at 24 x 24 and two rounds it has 2.1x the default's memory ops (2479 vs 1187)
and 1.9x its ops (with ``round_loop`` 1.24x and 1.14x, yet > 2.5x the compile time on the GPU host: not
explained). Fewer, wider memory ops cut it: ``packed`` (tested in the interpreter) loads
a line step's m + 2 weights of a mode in one 2-D load and splits them in registers. Static sm_90 builds on the VM
(Triton 3.9, 16 x 16 tiles, one round, both started together beside a CI run): 619 s against 872 s for the
default's kernel; 427 global loads (64 of them 128-bit) against 619, 3384 SASS instructions against 3848, 130
registers against 144. Yet on the GPU host (JAX 0.11.2, 24 x 24 tiles, two rounds, 16 compiles side by side) its
first call took 171 s against 127 s. And it solves slower: 6.35 ms against 4.71 at 1024^2 (H100, 20 x 20 tiles,
one round, interleaved ``m4jax bench kernel-ab``; 50 us a batch against 37): the split in registers costs more than
the loads it saves.
Timed and not kept: ``fuse``, one launch a batch with every relax program bisecting and listing the batch itself
(the same list in all) and one more carrying the other keys over, three key buffers rotating (5.62-5.71 vs 5.43 ms;
in the history at c71c10f; its static sm_90 build, 16 x 16 tiles, one round: 210 registers, 255 and a stack while
the key vectors stayed live through the relaxation); ``cap``, one batch of relax programs instead of one per tile
(5.44); the last program of a batch (told by an atomic counter) selecting the next batch, one launch a batch instead
of two (8.57 vs 5.63 ms; in the history at 65d8404; built for sm_90 at 16 x 16 tiles, one round, it needs 254
registers a thread against 130, no spills), ``round_loop`` (the rounds as a loop: less code, 7.19 vs 6.85 ms),
``warm`` (touch the window's weights into L1 first: 6.91), ``tcol`` (column sweeps' weights from a transposed copy,
contiguous: 8.20 vs 7.73 on an H200). Triton compiles the default before in 443 s on a 2-core VM
(48 s on the GPU host); ``lean`` with loads 8 steps ahead had not compiled after ~3.5 minutes there.

Tried on the H100 and dropped (each slower; the code is in the history at 03efa57): the 3-point stencil as
a banded (min, +) product over the previous line in registers, no barrier per step (29.5 ms vs 14.3 then); the
four sweeps side by side in their own buffers, then their minimum (19.9 ms, 149 batches instead of 119); column
sweeps on a transposed copy of the window so every load is coalesced (16.5 vs 14.3 ms).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plgpu

from m4jax.planning._atomics import atomic_min_keys
from m4jax.planning.costmap import DIRS
from m4jax.planning.tiled import KEY_ORDER

_IDX = {d: i for i, d in enumerate(DIRS)}
# (rows?, reverse?, three directions in order of offset -1, 0, +1 along the line): rows down, rows up,
# columns right, columns left; a reverse sweep visits lines from the far end and reads line l + 1.
_SWEEPS = (
    (True, True, ((1, -1), (1, 0), (1, 1))),
    (True, False, ((-1, -1), (-1, 0), (-1, 1))),
    (False, True, ((-1, 1), (0, 1), (1, 1))),
    (False, False, ((-1, -1), (0, -1), (1, -1))),
)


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


def _refs(refs, fused: bool, select: bool, tcol: bool = False, compact: bool = False, packed: bool = False) -> dict:
    """The kernel's refs by name: its inputs, then its outputs, as the entry points pass them."""
    if select:  # "vt" and "new" alias the inputs "vt_in" and "fill": the kernel updates them in place
        names = ("sel",) if compact else ("pend", "tau")
        names += ("vt_in", "nb", "w8", "sw", "ring") + (("w8t", "swt") if tcol else ()) + (("pk",) if packed else ())
        names += ("fill", "vt", "new", "x")
    elif fused:
        names = ("idx", "vt", "nb", "w8", "sw", "ring", "x", "keys")
    else:
        names = ("idx", "x0", "w8", "sw", "x", "left")
    return dict(zip(names, refs, strict=True))


def _kernel(*refs, s, m, n_tiles, lanes, rounds, interpret, fused, select=False, **tune):
    r = _refs(refs, fused, select, tune.get("tcol", False), tune.get("compact", False), tune.get("packed", False))
    inf = jnp.float32(jnp.inf)
    p = pl.program_id(0)
    if not select:
        _relax(refs, p, r["idx"][p], s=s, m=m, n_tiles=n_tiles, lanes=lanes, rounds=rounds, interpret=interpret,
               fused=fused, **tune)
        return
    if tune.get("compact", False):  # program p relaxes the p-th chosen tile; the threshold kernel carried the
        # other keys over

        @pl.when(p < r["sel"][0])
        def _():
            _relax(refs, p, r["sel"][1 + p], s=s, m=m, n_tiles=n_tiles, lanes=lanes, rounds=rounds,
                   interpret=interpret, fused=True, select=True, **tune)

        return
    # One program per tile; only those keyed at most tau work, the others carry their key over.
    key, tau = r["pend"][p], r["tau"][0]

    @pl.when((key > tau) & (key < inf))
    def _():
        atomic_min_keys(r["new"], p, key, tune.get("relaxed", False))

    @pl.when(key <= tau)
    def _():
        _relax(refs, p, p, s=s, m=m, n_tiles=n_tiles, lanes=lanes, rounds=rounds, interpret=interpret,
               fused=True, select=True, **tune)


def _relax(refs, p, t, *, s, m, n_tiles, lanes, rounds, interpret, fused, select=False, prefetch=False,
           shuffle=False, depth=None, bulk=False, lean=False, tcol=False, lean_test=False,
           round_loop=False, warm=False, tprof=False, relaxed=False, regs=False, compact=False, packed=False):
    """Relax window ``p`` (tile ``t``): see the module docstring; ``refs`` as :func:`_kernel`, options as
    :func:`relax_windows`."""
    r = _refs(refs, fused, select, tcol, compact, packed)
    x_ref, w8_ref, sw_ref = r["x"], r["w8"], r["sw"]
    vt_ref, nb_ref, ring_ref, x0_ref = r.get("vt"), r.get("nb"), r.get("ring"), r.get("x0")
    keys_ref, left_ref, new_ref = r.get("keys"), r.get("left"), r.get("new")
    w8t_ref, swt_ref, pk_ref = r.get("w8t"), r.get("swt"), r.get("pk")
    inf = jnp.float32(jnp.inf)
    win = s * m * s
    xb, wb, plane = p * win, t * win, n_tiles * win
    lane = jnp.arange(lanes, dtype=jnp.int32)
    on = lane < s
    lane_c = jnp.minimum(lane, s - 1)  # loads: masked lanes still get in-window addresses

    def stamp(j, dep, reg="%clock"):  # tprof: the SM's clock (or the global ns timer) once ``dep`` is computed,
        # into slot j of this program's 16 after the windows (see relax_select)
        if tprof:
            [c] = plgpu.elementwise_inline_asm(f"mov.u32 $0, {reg};", args=[dep], constraints="=r,f", pack=1,
                                               result_shape_dtypes=[jax.ShapeDtypeStruct(dep.shape, jnp.int32)])
            x_ref[n_tiles * win + _spill(s, m, lanes) + 16 * t + j] = jax.lax.bitcast_convert_type(
                jnp.min(c), jnp.float32)

    stamp(14, lane.astype(jnp.float32), "%globaltimer_lo")
    stamp(12, lane.astype(jnp.float32), "%smid")
    stamp(0, lane.astype(jnp.float32))
    if warm:  # touch every weight of the window once (one load per 128-byte line, all independent), so the
        # sweeps' and the test's loads hit L1 instead of waiting on L2 or HBM one line step at a time
        touched = jnp.full((lanes,), inf)
        for ref, n in ((w8_ref, len(DIRS)), (sw_ref, max(1, m - 1))):
            for k in range(n):
                for j in range(-(-win // (32 * lanes))):
                    q = jnp.minimum(32 * (lane + lanes * j), win - 1)
                    touched = jnp.minimum(touched, plgpu.load(ref.at[k * plane + wb + q]))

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
    if fused:  # the window straight from the tiles: interior from tile t, halo from its neighbours' edges
        nbs = [nb_ref[k * n_tiles + t] for k in range(9)]  # (dy, dx) row-major over -1, 0, 1
        dx = 1 - i32(lane == 0) + i32(lane >= s - 1)
        cc = jnp.clip(lane - 1 + tt * i32(lane == 0) - tt * i32(lane == s - 1), 0, tt - 1)

    def fetch(r):  # row r of the window, per mode
        if not fused:
            return [plgpu.load(x0_ref.at[xb + cell(True, r, a, lane_c)], mask=on, other=inf) for a in range(m)]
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

    if regs and packed:
        raise ValueError("packed weights are for the sweeps in memory, not regs")
    if regs and not shuffle:
        raise ValueError("regs needs shuffle (windows of 17 to 32 cells on a GPU): the previous line's neighbours "
                         "come from the other lanes")
    rows0 = None  # regs: the window's rows as fetched, the first sweeps' registers
    if bulk:  # every load first, then every store, unrolled: the loads' latencies overlap
        rows0 = [fetch(r) for r in range(s)]
        for r, vs in enumerate(rows0):
            put(r, vs)
    else:
        jax.lax.fori_loop(0, s, lambda r, _: (put(r, fetch(r)), 0)[1], 0)
    barrier()
    stamp(1, plgpu.load(x_ref.at[xb + lane_c]) if tprof else None)

    per = 4 + (m - 1)  # per mode: own value, three move weights, m - 1 switch weights
    ahead_n = (1 if prefetch else 0) if depth is None else depth  # line steps a step's loads are issued early

    kp = _packed_width(m)

    def load_pk(j, line, a, masked):  # packed: a line's m + 2 weights of sweep j, mode a, in one 2-D load, then
        # split in registers: one memory op instead of m + 2
        k = jnp.arange(kp, dtype=jnp.int32)
        at = pk_ref.at[((((j * n_tiles + t) * s + line) * m + a) * s + lane_c[:, None]) * kp + k[None, :]]
        w = plgpu.load(at, mask=jnp.broadcast_to(on[:, None], (lanes, kp)), other=inf) if masked else plgpu.load(at)
        return [part.reshape(lanes) for part in jnp.split(w, kp, axis=1)[: m + 2]]

    def sweep(rows, reverse, dirs, which=0):  # which: the sweep's index in _SWEEPS (packed)
        ks = [_IDX[d] for d in dirs]
        start, step = (s - 2, -1) if reverse else (1, 1)
        # lean: loads without masks (lanes past the window read its last, halo, position, whose weights are inf,
        # and are never stored) and shifts without masks (the halo positions' weights are inf, so what they
        # read never counts): fewer instructions per step, same values
        masked = not lean

        def ahead(j):  # what the sweep's j-th line step reads that no step of this sweep writes; with ``depth`` it
            # is issued that many steps early, so its L2 latency overlaps the steps before
            line = start + step * jnp.minimum(j, s - 3)
            out = []
            for a in range(m):
                out += [load_x(rows, line, a, masked=masked)]
                if packed:
                    out += load_pk(which, line, a, masked)
                    continue
                if tcol and not rows:  # the column sweeps' weights from their transposed copy: lines contiguous
                    out += [load_w(w8t_ref, _TCOL.index(DIRS[k]), True, line, a, masked=masked) for k in ks]
                    out += [load_w(swt_ref, d - 1, True, line, a, masked=masked) for d in range(1, m)]
                    continue
                out += [load_w(w8_ref, k, rows, line, a, masked=masked) for k in ks]
                out += [load_w(sw_ref, d - 1, rows, line, a, masked=masked) for d in range(1, m)]
            return tuple(out)

        def relax_line(line, src, prev, got):
            ys = []
            for a in range(m):
                x, w_lo, w_mid, w_hi = got[per * a : per * a + 4]
                # the previous line's neighbours at +-1: shuffled between lanes, or read back from the output
                if not shuffle:
                    lo, hi = load_x(rows, src, a, -1), load_x(rows, src, a, 1)
                elif lean:
                    lo, hi = _shift_lanes(prev[a], -1, interpret), _shift_lanes(prev[a], 1, interpret)
                else:
                    lo, hi = near(prev[a], -1), near(prev[a], 1)
                ys.append(jnp.minimum(jnp.minimum(x, w_mid + prev[a]), jnp.minimum(w_lo + lo, w_hi + hi)))
            for d in range(1, m):  # morphs, as tiled._morph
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
            if not ahead_n:
                return relax_line(line, src, prev, ahead(i)), queue
            got, queue = queue[0], queue[1:] + (ahead(i + ahead_n),)
            return relax_line(line, src, prev, got), queue

        def body_run(j, carry):  # lean: ``ahead_n`` steps a trip, each step's loads issued after its line is
            # relaxed, so the queue ends a trip in the registers it started in (no moves to rotate it)
            prev, queue = carry
            for i in [ahead_n * j + k if k else ahead_n * j for k in range(ahead_n)]:  # (no "+ 0": same IR as timed)
                got, queue = queue[0], queue[1:]
                prev = relax_line(start + step * i, start + step * (i - 1), prev, got)
                queue = queue + (ahead(i + ahead_n),)
            return prev, queue

        first = tuple(load_x(rows, s - 1 if reverse else 0, a) for a in range(m))
        carry = (first, tuple(ahead(j) for j in range(ahead_n)))
        if lean and ahead_n:
            trips = (s - 2) // ahead_n
            carry = jax.lax.fori_loop(0, trips, body_run, carry)
            for i in range(trips * ahead_n, s - 2):  # the steps left over, unrolled
                carry = body(i, carry)
        else:
            carry = jax.lax.fori_loop(0, s - 2, body, carry)
        if shuffle:
            barrier()  # the next sweep runs across these lines: other threads' cells
        return carry[0][0]  # the last line written, mode 0 (tprof stamps after it)

    def one_round(k, c):
        for j, (rows, reverse, dirs) in enumerate(_SWEEPS):
            stamp(2 + 4 * k + j, sweep(rows, reverse, dirs, j))
        return c

    def weights(rows, line, a, ks):  # regs: a line's three move weights, then its m - 1 switch weights, mode a
        if tcol and not rows:
            return ([load_w(w8t_ref, _TCOL.index(DIRS[k]), True, line, a, masked=False) for k in ks]
                    + [load_w(swt_ref, d - 1, True, line, a, masked=False) for d in range(1, m)])
        return ([load_w(w8_ref, k, rows, line, a, masked=False) for k in ks]
                + [load_w(sw_ref, d - 1, rows, line, a, masked=False) for d in range(1, m)])

    def reg_phase(rows, win):  # regs: both sweeps of one orientation with the window in registers, ``win[line]
        # [mode]`` (lines along ``rows``), unrolled so every line is a fixed register: no loads of the values a
        # step reads and no store per line, only the weights' loads, which the compiler issues far ahead
        for rows_k, reverse, dirs in _SWEEPS:
            if rows_k != rows:
                continue
            ks, step = [_IDX[d] for d in dirs], -1 if reverse else 1
            for line in range(s - 2, 0, -1) if reverse else range(1, s - 1):
                prev, got = win[line - step], [weights(rows, line, a, ks) for a in range(m)]
                ys = []
                for a in range(m):  # as relax_line, lean
                    w_lo, w_mid, w_hi = got[a][:3]
                    lo, hi = _shift_lanes(prev[a], -1, interpret), _shift_lanes(prev[a], 1, interpret)
                    ys.append(jnp.minimum(jnp.minimum(win[line][a], w_mid + prev[a]),
                                          jnp.minimum(w_lo + lo, w_hi + hi)))
                for d in range(1, m):  # morphs
                    ys = [jnp.minimum(ys[a], got[a][3 + d - 1] + ys[(a + d) % m]) for a in range(m)]
                win[line] = ys
        for line in range(1, s - 1):  # halo lines never change
            for a in range(m):
                plgpu.store(x_ref.at[xb + cell(rows, line, a, lane)], win[line][a], mask=on)
        barrier()  # the other orientation reads these lines across: other threads' cells
        return win[s - 2][0]

    def load_window(rows):  # lanes past the window hold its last (halo) position, as lean's loads
        return [[load_x(rows, line, a, masked=False) for a in range(m)] for line in range(s)]

    def reg_round(k, first=None):  # stamps: rows after both row sweeps (slots 2, 3), columns after both (4, 5)
        done = reg_phase(True, first if first is not None else load_window(True))
        stamp(2 + 4 * k, done)
        stamp(3 + 4 * k, done)
        done = reg_phase(False, load_window(False))
        stamp(4 + 4 * k, done)
        stamp(5 + 4 * k, done)
        return 0

    if regs and round_loop:  # one round's code in a loop: each round loads its rows from the window
        jax.lax.fori_loop(0, rounds, lambda k, c: reg_round(k), 0)
    elif regs:
        for k in range(rounds):
            reg_round(k, rows0 if k == 0 else None)
    elif round_loop:  # the rounds as a loop: half the code of two unrolled rounds, so compiling takes less time
        jax.lax.fori_loop(0, rounds, one_round, 0)
    else:
        for k in range(rounds):
            one_round(k, 0)

    masked = not lean_test  # lean_test: the test too loads and shifts without masks (exact as in the sweeps)

    def test_weights(r):  # row r's weights for the test: eight moves, then m - 1 switches, per mode
        return [[load_w(w8_ref, k, True, r, a, masked) for k in range(len(DIRS))]
                + [load_w(sw_ref, d - 1, True, r, a, masked) for d in range(1, m)] for a in range(m)]

    def test_row(r, rows3, wts, acc):  # the best one-step value per interior cell of row r (tiled._best_step);
        # rows3: rows r - 1, r, r + 1 per mode
        xs = rows3[1]

        def nbr(a, dr, dc):
            if not shuffle:
                return load_x(True, r + dr, a, dc)
            if dc == 0:
                return rows3[1 + dr][a]
            return _shift_lanes(rows3[1 + dr][a], dc, interpret) if lean_test else near(rows3[1 + dr][a], dc)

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

    def write_back(r, xs):  # select: row r's new interior straight into the tile array; lane j takes window
        # position j + 1 (unclipped addresses, as _launch's spill says; the dummy tile after the last one takes
        # the overrun)
        for a in range(m):
            if shuffle:
                v = _shift_lanes(xs[a], 1, interpret) if lean_test else near(xs[a], 1)
            else:
                v = load_x(True, r, a, 1)
            plgpu.store(vt_ref.at[((t * tt + r - 1) * m + a) * tt + lane], v, mask=lane < tt)

    def test(r, carry):
        acc, rows3, wts = carry
        if not bulk:
            acc = test_row(r, [x_row(r - 1), x_row(r), x_row(r + 1)], test_weights(r), acc)
            if select:
                write_back(r, x_row(r))
            return acc, rows3, wts
        # the next row's loads issued one row early, so their latency overlaps this row's work
        nxt_x, nxt_w = x_row(jnp.minimum(r + 2, s - 1)), test_weights(jnp.minimum(r + 1, s - 2))
        acc = test_row(r, rows3, wts, acc)
        if select:
            write_back(r, rows3[1])
        return acc, rows3[1:] + [nxt_x], nxt_w

    def test_step(r, carry):  # lean_test: a row's loads issued after its test, into the registers it freed; rows
        # three, weights two rows ahead, six rows per loop trip so both queues end a trip where they began
        acc, xq, wq = carry
        acc = test_row(r, xq, wq[0], acc)
        if select:
            write_back(r, xq[1])
        return acc, xq[1:] + [x_row(jnp.minimum(r + 2, s - 1))], wq[1:] + [test_weights(jnp.minimum(r + 2, s - 2))]

    # warm: the touched weights (never < 0) count here, so the compiler keeps their loads
    acc = jnp.where(touched < 0, touched, inf) if warm else jnp.full((lanes,), inf)
    if lean_test and bulk and shuffle:
        carry = (acc, [x_row(0), x_row(1), x_row(2)], [test_weights(1), test_weights(2)])
        trips = (s - 2) // 6
        carry = jax.lax.fori_loop(0, trips, lambda j, c: _repeat(test_step, 1 + 6 * j, 6, c), carry)
        acc = _repeat(test_step, 1 + 6 * trips, s - 2 - 6 * trips, carry)[0]
    else:
        init = (acc, [x_row(0), x_row(1), x_row(2)] if bulk else [], test_weights(1) if bulk else [])
        acc = jax.lax.fori_loop(1, s - 1, test, init)[0]
    stamp(10, acc)
    if not fused:
        left_ref[p] = jnp.min(acc)
        return
    def gain(rows, halo_line, inner_line, k):  # tiled._ring_gain for one side: (lanes,) along the side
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
    if select:  # into the next pending keys, which other programs update at the same time
        for key, d in zip(keys, ((0, 0),) + KEY_ORDER):
            atomic_min_keys(new_ref, nbs[3 * (d[0] + 1) + d[1] + 1], key, relaxed)
        stamp(11, jnp.minimum(top, left))
        stamp(15, jnp.minimum(top, left), "%globaltimer_lo")
        return
    for j, key in enumerate(keys):  # own key, then the neighbours in tiled.KEY_ORDER
        keys_ref[p * 9 + j] = key


def _tau_kernel(pend_ref, tau_ref, *, n, lanes, p, iters):
    """tau_ref[0] = the least key t with at least min(P, pending) keys <= t (bisection; -1 if none pending)."""
    i = jnp.arange(lanes, dtype=jnp.int32)
    v = plgpu.load(pend_ref.at[jnp.minimum(i, n - 1)], mask=i < n, other=jnp.inf)
    tau_ref[0] = _bisect(v, p, iters)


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
    """``compact``: the threshold as :func:`_tau_kernel`, then ``sel_ref[0]`` = how many tiles are chosen (key <=
    tau) and ``sel_ref[1:]`` every lane's tile, chosen first (a stable partition: a permutation of the lanes, so
    no two stores meet, masked or not), ``new_ref`` = the keys carried over (inf where chosen; the relax programs
    min their new keys into it) and ``it_ref`` (aliasing ``it_in_ref``) + 1 if any tile is chosen: the batch count,
    without an XLA op between the launches (``gpu_count``)."""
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


# The directions of the column sweeps, in the order of relax_select's ``w8t``.
_TCOL = tuple(d for _, _, dirs in _SWEEPS[2:] for d in dirs)

_NB_ORDER = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1))


def _switch_weights(w8, sw):
    """``sw``, or for one mode an all-inf plane: the kernel still takes a ref."""
    return jnp.full((1,) + w8.shape[1:], jnp.inf, jnp.float32) if sw.shape[0] == 0 else sw


def _lanes(s, interpret, tune):
    """Vector width for windows of ``s`` cells a side, and ``tune`` with ``shuffle`` only where it is exact."""
    lanes = max(16, 1 << (s - 1).bit_length())
    # A shuffle stays within one warp; on the GPU it was checked with 32 lanes (windows of 17 to 32 cells). The
    # interpreter's stand-in shifts any vector, so the tests run it on small windows.
    return lanes, {**tune, "shuffle": tune.get("shuffle", False) and (interpret or lanes == 32)}


def _spill(s, m, lanes):
    """How far the stores may run past the last window: they address masked lanes too, unclipped (the
    interpreter writes every lane back, masked ones with the value it read, so clipped addresses would collide)."""
    return (lanes - s) * m * s + lanes


def _launch(p, s, m, w8, sw, n_keys, ins, *, fused, rounds, interpret, warps, **tune):
    """Run :func:`_kernel` over ``p`` windows; returns the (P, S, M, S) windows and (P, n_keys) keys."""
    sw = _switch_weights(w8, sw)
    lanes, tune = _lanes(s, interpret, tune)
    spill = _spill(s, m, lanes)
    kernel = partial(_kernel, s=s, m=m, n_tiles=w8.shape[1], lanes=lanes, rounds=rounds, interpret=interpret,
                     fused=fused, **tune)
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


@partial(jax.jit, static_argnames=("rounds", "interpret", "warps", "prefetch", "shuffle", "depth", "bulk", "lean"))
def relax_tiles(vt, idx, nb, w8, sw, ring, *, rounds: int = 1, interpret: bool = False, warps: int | None = None,
                prefetch: bool = False, shuffle: bool = False, depth: int | None = None, bulk: bool = False,
                lean: bool = False):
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
                   warps=warps, prefetch=prefetch, shuffle=shuffle, depth=depth, bulk=bulk,
                   lean=lean)


@partial(jax.jit, static_argnames=("rounds", "interpret", "warps", "prefetch", "shuffle", "depth", "bulk", "lean"))
def relax_windows(x0, idx, w8, sw, *, rounds: int = 1, interpret: bool = False, warps: int | None = None,
                  prefetch: bool = False, shuffle: bool = False, depth: int | None = None, bulk: bool = False,
                lean: bool = False):
    """Relax a batch of windows in one kernel.

    Args:
        x0: ``(P, S, M, S)`` windows (tile plus one-cell halo), lines on axis 1.
        idx: ``(P,)`` int32, each window's tile.
        w8: ``(8, nT, S, M, S)`` move weights per tile window in row layout, ``DIRS`` order, inf at halo cells.
        sw: ``(M-1, nT, S, M, S)`` switch weights a -> a+d (d = 1..M-1), same layout.
        rounds: rounds of the four sweeps before the fixed-point test.
        prefetch: issue each line's own values and weights one line step early.
        shuffle: take the previous line's neighbours at +-1 from the other lanes' registers (a warp shuffle)
            instead of reading them back from memory after a barrier; windows of 17 to 32 cells a side.
        depth: line steps ahead that a step's loads are issued (default 1 with ``prefetch``, else 0).
        bulk: copy the window in with all loads before the stores, and issue the test's loads a row early.
        lean: sweeps with unmasked loads and shifts and ``depth`` line steps per loop trip (no queue rotation).
    Returns:
        ``(x, left)``: the relaxed windows and, per window, the least value one more step would still improve
        (inf = at its local fixed point).
    """
    p, s, m, _ = x0.shape
    x, left = _launch(p, s, m, w8, sw, 1, [idx.astype(jnp.int32), x0], fused=False, rounds=rounds,
                      interpret=interpret, warps=warps, prefetch=prefetch, shuffle=shuffle, depth=depth, bulk=bulk,
                   lean=lean)
    return x, left[:, 0]


def batch_threshold(keys, batch: int, *, n: int | None = None, interpret: bool = False, iters: int = 30):
    """``(1,)``: the least threshold with at least min(batch, finite keys) of ``keys[:n]`` at or below it (to
    within 2^-iters of the keys' range, by bisection in one program: fewer iterations may admit more keys), -1 if
    every key is inf; keys >= 0."""
    n = keys.shape[0] if n is None else n
    lanes = max(16, 1 << (n - 1).bit_length())
    return pl.pallas_call(
        partial(_tau_kernel, n=n, lanes=lanes, p=batch, iters=iters),
        out_shape=jax.ShapeDtypeStruct((1,), jnp.float32),
        grid=(1,),
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=min(8, max(1, lanes // 256)), num_stages=1),
    )(keys)


def select_tiles(keys, batch: int, *, n: int, it=None, interpret: bool = False, iters: int = 30):
    """relax_select's ``compact`` head: ``((sel,), new, it)``, where ``sel[0]`` counts the keys of ``keys[:n]`` at
    or under :func:`batch_threshold`'s threshold, ``sel[1:1 + sel[0]]`` are their indices in order, the rest the
    other indices in order, ``new`` is ``keys`` with the chosen ones (and ``keys[n]``) set to inf, and ``it`` the
    ``(1,)`` int32 batch count ``it`` (default 0) plus one if any key was chosen."""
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


def column_weights(w8, sw):
    """relax_select's ``wt``: the column sweeps' weights ``(6, nT, S, M, S)`` and the switch weights, each
    window with lines and positions swapped."""
    w8t = jnp.stack([w8[_IDX[d]] for d in _TCOL])
    return jnp.swapaxes(w8t, 2, 4), jnp.swapaxes(_switch_weights(w8, sw), 2, 4)


def _packed_width(m: int) -> int:
    """``packed``: weights a cell (m + 2), padded to a power of two (Pallas' split on Triton needs one)."""
    return 1 << (m + 1).bit_length()


def packed_weights(w8, sw):
    """relax_select's ``pk``: ``(4, nT, S, M, S, K)``, for each sweep (``_SWEEPS`` order) each cell's weights
    in the order a line step uses them, the sweep's three move weights then the m - 1 switch weights, inf-padded to
    K = a power of two >= M + 2; column sweeps with lines and positions swapped, so a line is contiguous."""
    m = w8.shape[3]
    sw = _switch_weights(w8, sw)
    kp = _packed_width(m)
    planes = []
    for rows, _, dirs in _SWEEPS:
        ws = [w8[_IDX[d]] for d in dirs] + [sw[d - 1] for d in range(1, m)]
        p = jnp.stack(ws + [jnp.full_like(w8[0], jnp.inf)] * (kp - len(ws)), axis=-1)  # (nT, S, M, S, K)
        planes.append(p if rows else jnp.swapaxes(p, 1, 3))
    return jnp.stack(planes)


MAX_SELECT_TILES = 16384
"""Most tiles :func:`relax_select` handles: its threshold kernel holds every key in one program's registers."""


@partial(jax.jit, static_argnames=("batch", "rounds", "interpret", "warps", "prefetch", "shuffle", "depth", "bulk",
                                   "lean", "lean_test", "tau_iters", "round_loop", "warm", "tprof",
                                   "relaxed", "regs", "compact"))
def relax_select(vt, pending, nb, w8, sw, ring, wt=None, it=None, pk=None, *, batch: int, rounds: int = 1,
                 interpret: bool = False,
                 warps: int | None = None, prefetch: bool = False, shuffle: bool = False, depth: int | None = None,
                 bulk: bool = False, lean: bool = False, lean_test: bool = False, tau_iters: int = 30,
                 round_loop: bool = False, warm: bool = False, tprof: bool = False, relaxed: bool = False,
                 regs: bool = False, compact: bool = False):
    """One batch without a sort or a scatter: relax the ``batch`` tiles with the least pending keys, in place.

    A one-program kernel bisects for the least key ``tau`` with at least ``batch`` keys <= it; then one program
    per tile relaxes its tile if its key is <= tau, writes the interior back into ``vt`` and min-combines its own
    and its neighbours' new keys into the next pending array with atomics; the other programs carry their key
    over. A program may read a neighbour's edge while the neighbour rewrites it: every value either holds is the
    cost of some path, so the relaxation stays exact, and a tile's keys for a neighbour compare against what it
    read, which is never below the neighbour's new values, so no improvement goes unmarked.

    Args:
        vt: ``(nT + 1, T, M, T)`` tile interiors (the last an all-inf dummy); ``pending``: ``(nT + 1,)`` keys
            (inf = at its fixed point; the dummy's inf). Others as :func:`relax_tiles`.
        wt: optional ``(w8t, swt)``: the column sweeps' move weights (``_TCOL`` order) and the switch weights
            with lines and positions swapped (:func:`column_weights`), so column sweeps load contiguous lines.
        pk: optional :func:`packed_weights` (``packed``): a line step loads its m + 2 weights of a mode in one
            2-D load and splits them in registers, one memory op instead of m + 2 (fewer ops for Triton's
            coalesce pass, whose time grows as memory ops x function size).
        lean_test: the fixed-point test with :func:`relax_windows`' ``lean`` treatment: unmasked loads and shifts,
            rows loaded after the row they free, six rows per loop trip (no register moves).
        tau_iters: bisection steps for the threshold (fewer: a coarser threshold, possibly a larger batch).
        round_loop: run the ``rounds`` of sweeps as a loop instead of unrolled (less code to compile).
        warm: first touch every weight of the window once, all loads independent, so later loads hit L1.
        relaxed: min-combine the keys with one relaxed integer atomic each (:mod:`._atomics`), not two
            acquire-release ones that each invalidate the SM's L1.
        regs: the sweeps with the window in registers, one orientation at a time (needs ``shuffle``): each
            orientation's two sweeps unrolled, its lines loaded at once and stored at once.
        compact: the threshold kernel also lists the chosen tiles first and carries the other keys over, and
            program p relaxes the p-th chosen tile, so the chosen ones are the first programs the GPU places,
            spread over the SMs (at most 2 an SM, measured), instead of wherever their tile's program lands (up to
            4-5 an SM, the slowest of which sets the batch's time).
        it: with ``compact``, a ``(1,)`` int32 batch count, returned after ``pending`` plus one if the batch
            relaxed any tile (counted on the GPU: no XLA op between the launches).
        tprof: profile (GPU only, at most two rounds): also return ``(nT, 16)`` int32 stamps per program, the
            SM clock at its start (0), after the copy-in (1), after each sweep (2..), the test (10) and the keys
            (11), the SM's id (12), and the global ns timer at start (14) and end (15); undefined for tiles
            not relaxed.
    Returns:
        ``(vt, pending)`` after the batch (and the stamps with ``tprof``).
    """
    n1, t, m, _ = vt.shape
    nt = n1 - 1
    if nt > MAX_SELECT_TILES:
        raise ValueError(f"relax_select handles at most {MAX_SELECT_TILES} tiles, got {nt}")
    s = t + 2
    if tprof and (interpret or rounds > 2):
        raise ValueError("tprof reads the GPU's clocks and has slots for at most two rounds")
    tune = dict(prefetch=prefetch, shuffle=shuffle, depth=depth, bulk=bulk, lean=lean, lean_test=lean_test,
                tcol=wt is not None, packed=pk is not None, round_loop=round_loop, warm=warm, tprof=tprof,
                relaxed=relaxed, regs=regs, compact=compact)

    sw = _switch_weights(w8, sw)
    counted = it is not None
    if counted and not compact:
        raise ValueError("the batch count ``it`` needs compact")
    if compact:
        head, fill, it = select_tiles(pending, batch, n=nt, it=it, interpret=interpret, iters=tau_iters)
    else:
        head = (pending, batch_threshold(pending, batch, n=nt, interpret=interpret, iters=tau_iters))
        fill = jnp.full((n1,), jnp.inf, jnp.float32)
    lanes, tune = _lanes(s, interpret, tune)
    spill = _spill(s, m, lanes) + 16 * nt * tprof
    kernel = partial(_kernel, s=s, m=m, n_tiles=nt, lanes=lanes, rounds=rounds, interpret=interpret, fused=True,
                     select=True, **tune)
    vt_new, new, x = pl.pallas_call(
        kernel,
        out_shape=(jax.ShapeDtypeStruct((vt.size,), jnp.float32), jax.ShapeDtypeStruct((n1,), jnp.float32),
                   jax.ShapeDtypeStruct((nt * s * m * s + spill,), jnp.float32)),
        grid=(nt,),
        input_output_aliases={len(head): 0, len(head) + 5 + 2 * (wt is not None) + (pk is not None): 1},
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=warps or max(1, lanes // 32), num_stages=1),
    )(*head, vt.reshape(-1), nb.astype(jnp.int32).reshape(-1), w8.reshape(-1), sw.reshape(-1),
      ring.reshape(-1), *[a.reshape(-1) for a in (wt or ()) + (() if pk is None else (pk,))], fill)
    if tprof:
        stamps = jax.lax.bitcast_convert_type(x[x.size - 16 * nt :], jnp.int32).reshape(nt, 16)
        return (vt_new.reshape(vt.shape), new) + ((it,) if counted else ()) + (stamps,)
    return (vt_new.reshape(vt.shape), new) + ((it,) if counted else ())

"""Exact cost-to-go over (mode, cell) states by value iteration without a heap: :func:`solve_value`.

``value[m, r, c]`` is the least energy from state (m, r, c) to the goal. It is the unique fixed point of

    V[m, c] = min( min_d move[m, d, c] + V[m, c + d],  min_b switch[m, b, c] + V[b, c] ),  V[goal] = 0,

reached from V = inf by monotone relaxation; since all costs are >= 0 the fixed point is the shortest-path
distance (what Dijkstra computes). Three schedules reach the same fixed point, each in its own module:

* ``"lines"`` (:mod:`.lines`; default on the CPU below ``TILES_MIN_CELLS``): rounds of four Gauss-Seidel sweeps
  over whole map lines (:mod:`.lines_lattice` with a heading lattice: each sweep over the layers that move in it).
* ``"scan"`` (:mod:`.scan`; default on accelerators other than GPUs below ``GPU_TILES_MIN_CELLS``): every sweep
  fully parallel, by associative (min, +) scans.
* ``"tiles"`` (:mod:`.tiles`; default on GPUs, and from ``TILES_MIN_CELLS`` on the CPU): the map cut into tiles
  relaxed a batch at a time in the order of the least value a move into them would improve; on GPUs each batch
  runs in one Pallas kernel (:mod:`.tile_kernel`).

All stop when nothing changes any more (bit-exact), so the result does not depend on a tolerance.
:mod:`.relax` holds what they share.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from m4jax.planning.lattice import Lattice
from m4jax.planning.solve.lines import solve_lines
from m4jax.planning.solve.lines_lattice import solve_lines_lattice
from m4jax.planning.solve.relax import INF, KEY_ORDER, relax_switches
from m4jax.planning.solve.scan import solve_scan
from m4jax.planning.solve.tiles import KERNEL_DEFAULT, KernelOptions, solve_tiles

__all__ = [
    "GPU_BUCKETS", "GPU_TILES_MIN_CELLS", "INF", "KERNEL_DEFAULT", "KEY_ORDER", "KernelOptions", "TILES_MIN_CELLS",
    "bucket_shape", "default_method", "goal_values", "pad_graph", "relax_switches", "solve_tiles", "solve_value",
]


@partial(jax.jit, static_argnames=("method", "max_rounds", "tile", "batch", "options", "lattice"))
def solve_value(move, switch, goal_value, *, method: str = "lines", max_rounds: int = 100_000,
                tile: int | None = None, batch: int | None = None, options: KernelOptions | None = None,
                lattice: Lattice | None = None):
    """Cost-to-go from an initial value array (0 at goal states, inf elsewhere).

    Args:
        move: ``(M, 8, H, W)`` move costs, inf = forbidden.
        switch: ``(M, M, H, W)`` switch costs, inf = forbidden.
        goal_value: ``(M, H, W)`` initial values (0 at the goal states, inf elsewhere; other finite
            values act as exit costs).
        method: ``"lines"``, ``"scan"`` or ``"tiles"`` (see module docstring).
        max_rounds: most rounds (``"tiles"``: tile batches) before it stops unconverged.
        tile, batch: ``"tiles"`` only: tile side in cells (default 32, ``tiles.GPU_TILE`` with the GPU kernel,
            ``tiles.GPU_XLA_TILE`` on the XLA path on a GPU) and tiles relaxed at once (default
            :func:`.tiles.auto_batch`).
        options: ``"tiles"`` only: the loop and kernel options (:class:`KernelOptions`, static; default
            :func:`.tiles.solve_tiles`'s).
        lattice: which moves and switches can be finite (:class:`~m4jax.planning.lattice.Lattice`, static;
            ``Graph`` layers: ``lattice(energy)``); the solvers skip the rest, which must be inf. ``None``: all may be.
    Returns:
        ``(value (M, H, W) float32, rounds)``; rounds == max_rounds means it stopped before converging. For
        ``"tiles"``, rounds counts tile batches.
    """
    if lattice is not None:
        if lattice.n_layers != move.shape[0]:
            raise ValueError(f"lattice has {lattice.n_layers} layers, the graph {move.shape[0]}")
        if lattice.is_dense():
            lattice = None
    if method == "tiles":
        return solve_tiles(move, switch, goal_value, tile=tile, batch=batch, max_iters=max_rounds, options=options,
                           lattice=lattice)
    if method not in ("lines", "scan"):
        raise ValueError(f"unknown method {method!r}; use 'lines', 'scan' or 'tiles'")
    v0 = jnp.asarray(goal_value, jnp.float32)
    v0 = relax_switches(v0, switch, pairs=None if lattice is None else lattice.switch_pairs)
    if method == "scan":
        return solve_scan(move, switch, v0, max_rounds, lattice)
    if lattice is not None:
        return solve_lines_lattice(move, switch, v0, max_rounds, lattice)
    return solve_lines(move, switch, v0, max_rounds)


TILES_MIN_CELLS = 384 * 384
"""From this many cells per mode on, the CPU default is ``"tiles"``; below it ``"lines"`` (BENCHMARKS.md,
planner-cpu, has the timings behind the choice)."""


GPU_TILES_MIN_CELLS = 1024 * 1024
"""From this many cells per mode on, the default on accelerators other than GPUs is ``"tiles"``; below it
``"scan"``. On GPUs ``"tiles"`` (with the Pallas kernel) is the default at every size (BENCHMARKS.md,
planner-gpu)."""


def default_method(shape_hw: tuple[int, int] | None = None) -> str:
    """The schedule used when none is given, for maps of ``shape_hw`` = ``(H, W)`` cells: on the CPU ``"lines"`` below
    ``TILES_MIN_CELLS`` cells and ``"tiles"`` from there on; on GPUs ``"tiles"``; on other accelerators
    ``"scan"`` below ``GPU_TILES_MIN_CELLS`` and ``"tiles"`` from there."""
    cells = 0 if shape_hw is None else shape_hw[0] * shape_hw[1]
    if jax.default_backend() == "gpu":
        return "tiles"
    if jax.default_backend() != "cpu":
        return "tiles" if cells >= GPU_TILES_MIN_CELLS else "scan"
    return "tiles" if cells >= TILES_MIN_CELLS else "lines"


GPU_BUCKETS = (128, 192, 256, 384, 512, 768, 1024, 1536, 2048, 3072, 4096)
"""Map sides (cells) that :func:`bucket_shape` rounds up to on GPUs: every map within one bucket shares one compiled
tile kernel (a kernel compiles for a minute or more per shape). Consecutive sizes differ by 1.33-1.5x."""


def bucket_shape(shape_hw: tuple[int, int]) -> tuple[int, int]:
    """The padded ``(H, W)`` a GPU solve of a ``shape_hw`` map runs on: each side rounded up to the next of
    ``GPU_BUCKETS`` (beyond the last, to a multiple of it). Padding cells are forbidden (inf costs, inf values),
    so the values on the map are exactly those of the unpadded graph."""
    def up(n: int) -> int:
        for b in GPU_BUCKETS:
            if n <= b:
                return b
        return -(-n // GPU_BUCKETS[-1]) * GPU_BUCKETS[-1]

    return up(int(shape_hw[0])), up(int(shape_hw[1]))


def pad_graph(move, switch, goal_value, shape_hw: tuple[int, int]):
    """``move (L, 8, H, W)``, ``switch (L, L, H, W)``, ``goal_value (L, H, W)`` padded on the bottom and right to
    ``shape_hw`` = ``(H', W')`` with inf (forbidden) cells: an exact embedding of the graph (no finite edge touches
    a padding cell)."""
    h, w = move.shape[-2:]
    pad = ((0, shape_hw[0] - h), (0, shape_hw[1] - w))
    lead = lambda x: ((0, 0),) * (x.ndim - 2)  # noqa: E731
    return tuple(jnp.pad(x, lead(x) + pad, constant_values=INF) for x in (move, switch, goal_value))


def goal_values(shape_mhw, goal_rc, goal_modes_mask):
    """``(M, H, W)`` float32: 0 at (m, goal) for the modes in ``goal_modes_mask`` (``(M,)`` bool), inf elsewhere;
    ``goal_rc``: ``(2,)`` row and column. Works under vmap/jit."""
    m, h, w = shape_mhw
    rr = jnp.arange(h)[:, None] == goal_rc[0]
    cc = jnp.arange(w)[None, :] == goal_rc[1]
    at_goal = (rr & cc)[None] & jnp.asarray(goal_modes_mask)[:, None, None]
    return jnp.where(at_goal, 0.0, INF).astype(jnp.float32)

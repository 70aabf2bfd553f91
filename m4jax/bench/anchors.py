"""Anchor solvers for ``m4jax bench planner``: shortest paths over the planner's exposed (mode, cell) graph.

All take the graph exactly as :mod:`m4jax.planning.costmap` exposes it - ``move (M, 8, H, W)`` (edge
(r, c) -> (r + dr, c + dc) in mode m, ``DIRS`` order, inf = forbidden) and ``switch (M, M, H, W)`` (morph
a -> b at a cell) - plus ``goal_value (M, H, W)``: 0 at the goal states, inf elsewhere (other finite values
act as exit costs), the same input :func:`m4jax.planning.solve_value` takes. They return the cost-to-go
``value (M, H, W)`` (or one start-to-goal cost, for A*), so each can be compared with the jitted solver.

* :func:`wavefront_value`: plain synchronous Bellman-Ford on the grid (jitted). Every round relaxes every
  state from its 8 neighbours and across modes once, so it needs one round per edge of the longest
  optimal path - the cost the planner's sweeps avoid.
* :func:`python_dijkstra_value` / :func:`python_astar`: a binary-heap Dijkstra / A* in pure Python over
  the grid, expanding neighbours on the fly, like the thesis's planner. The A* heuristic is the least
  energy per cell-length of any finite move times the octile distance to the goal: admissible and
  consistent, because no edge costs less than that rate times its length and switches cost >= 0.
* scipy's Dijkstra is the reference of the solver's tests as well: :mod:`m4jax.planning.reference`
  (``scipy_graph``, ``scipy_value``; build and solve timed separately by the benchmark).
* :func:`pyastar2d_path`: the C++ pyastar2d on a single-mode cell-weight grid. A *different, simpler*
  problem: one mode, the cost of entering a cell is that cell's weight, diagonals cost the same as straight
  moves. :func:`ground_weights` derives such a grid from a ground mode's move costs and
  :func:`path_cost` prices the returned path on the real graph.
"""

from __future__ import annotations

import heapq
import math
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve.relax import relax_switches

INF = float("inf")


class TimeLimitExceeded(RuntimeError):
    """A baseline gave up after its wall-clock budget (the benchmark reports it as skipped)."""

    def __init__(self, what: str, limit_s: float, progress: str = ""):
        super().__init__(f"{what} stopped after {limit_s:g} s{': ' + progress if progress else ''}")
        self.limit_s = limit_s


def _check_graph(move, switch, goal_value):
    move, switch, goal = np.asarray(move), np.asarray(switch), np.asarray(goal_value)
    if move.ndim != 4 or move.shape[1] != 8:
        raise ValueError(f"move must be (M, 8, H, W), got {move.shape}")
    m, _, h, w = move.shape
    if switch.shape != (m, m, h, w):
        raise ValueError(f"switch must be (M, M, H, W) = {(m, m, h, w)}, got {switch.shape}")
    if goal.shape != (m, h, w):
        raise ValueError(f"goal_value must be (M, H, W) = {(m, h, w)}, got {goal.shape}")
    for name, a in (("move", move), ("switch", switch), ("goal_value", goal)):
        if np.isnan(a).any() or (a < 0).any():
            raise ValueError(f"{name} must be >= 0 or inf (no NaN, no negative costs)")
    return move, switch, goal


# ------------------------------------------------------------------------------------------- wavefront


def _shift_inf(x, dr: int, dc: int):
    """``out[..., r, c] = x[..., r + dr, c + dc]``, inf off the map."""
    h, w = x.shape[-2:]
    xp = jnp.pad(x, [(0, 0)] * (x.ndim - 2) + [(1, 1), (1, 1)], constant_values=jnp.inf)
    return xp[..., 1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]


def _wave_round(v, move, switch):
    nv = v
    for d, (dr, dc) in enumerate(DIRS):
        nv = jnp.minimum(nv, move[:, d] + _shift_inf(v, dr, dc))
    return relax_switches(v, switch, nv)  # Jacobi: switches read the old v too


@partial(jax.jit, static_argnames=("max_rounds",))
def _wave_chunk(v, move, switch, max_rounds: int):
    """Up to ``max_rounds`` synchronous rounds; stops early at the fixed point. Returns (v, rounds, changed)."""

    def cond(c):
        return c[2] & (c[1] < max_rounds)

    def body(c):
        v, k, _ = c
        nv = _wave_round(v, move, switch)
        return nv, k + 1, jnp.any(nv != v)

    return jax.lax.while_loop(cond, body, (v, jnp.array(0), jnp.array(True)))


def wavefront_value(move, switch, goal_value, *, chunk: int = 256, time_limit_s: float | None = None,
                    max_rounds: int = 10_000_000):
    """Plain cell-by-cell wavefront: ``V <- min(V, move + V[neighbour], switch + V[other mode])`` in lockstep.

    Runs jitted chunks of ``chunk`` rounds so a wall-clock limit can stop it between chunks.

    Returns:
        ``(value (M, H, W) float32 numpy, rounds)``; rounds counts every round run, including the last
        one that changed nothing (the same count :func:`m4jax.planning.solve_value` reports).

    Raises:
        TimeLimitExceeded: ``time_limit_s`` passed before the fixed point.
    """
    move, switch, goal = _check_graph(move, switch, goal_value)
    move, switch = jnp.asarray(move, jnp.float32), jnp.asarray(switch, jnp.float32)
    v = jnp.asarray(goal, jnp.float32)
    t0, rounds = time.perf_counter(), 0
    while True:
        v, k, changed = _wave_chunk(v, move, switch, chunk)
        rounds += int(k)
        if not bool(changed) or rounds >= max_rounds:
            return np.asarray(v), rounds
        if time_limit_s is not None and time.perf_counter() - t0 > time_limit_s:
            raise TimeLimitExceeded("wavefront", time_limit_s, f"{rounds} rounds, not converged")


# --------------------------------------------------------------------------------------- Python heaps


def _flat_lists(move, switch):
    """Costs as Python lists (indexing numpy scalars one by one is much slower than lists)."""
    m, _, h, w = move.shape
    mv = [[move[a, d].ravel().tolist() for d in range(8)] for a in range(m)]
    sw = [[switch[a, b].ravel().tolist() for b in range(m)] for a in range(m)]
    return mv, sw


def python_dijkstra_value(move, switch, goal_value, *, time_limit_s: float | None = None) -> np.ndarray:
    """Cost-to-go ``(M, H, W)`` float64 by a binary-heap Dijkstra in pure Python, run backwards from every goal state.

    Raises:
        TimeLimitExceeded: ``time_limit_s`` passed (checked every 4096 pops).
    """
    move, switch, goal = _check_graph(move, switch, goal_value)
    m, _, h, w = move.shape
    hw = h * w
    mv, sw = _flat_lists(move, switch)
    dist = goal.astype(np.float64).ravel().tolist()
    heap = [(d, s) for s, d in enumerate(dist) if d < INF]
    heapq.heapify(heap)
    done = [False] * (m * hw)
    dirs = [(d, dr, dc, dr * w + dc) for d, (dr, dc) in enumerate(DIRS)]
    t0, pops = time.perf_counter(), 0
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        d, s = pop(heap)
        if done[s]:
            continue
        done[s] = True
        pops += 1
        if time_limit_s is not None and not pops & 4095 and time.perf_counter() - t0 > time_limit_s:
            raise TimeLimitExceeded("python Dijkstra", time_limit_s, f"{pops} of {m * hw} states settled")
        a, cell = divmod(s, hw)
        r, c = divmod(cell, w)
        base = a * hw
        mva = mv[a]
        for k, dr, dc, off in dirs:  # predecessor (r - dr, c - dc) moving along DIRS[k] reaches (r, c)
            pr, pc = r - dr, c - dc
            if 0 <= pr < h and 0 <= pc < w:
                p = cell - off
                nd = d + mva[k][p]
                if nd < dist[base + p]:
                    dist[base + p] = nd
                    push(heap, (nd, base + p))
        for b in range(m):  # predecessor (b, cell) morphing b -> a
            if b != a:
                nd = d + sw[b][a][cell]
                q = b * hw + cell
                if nd < dist[q]:
                    dist[q] = nd
                    push(heap, (nd, q))
    return np.asarray(dist, np.float64).reshape(m, h, w)


def min_cost_per_cell(move) -> float:
    """Least energy per cell-length over all finite moves (straight length 1, diagonal sqrt 2); 0 if none."""
    move = np.asarray(move, np.float64)
    lengths = np.array([math.hypot(dr, dc) for dr, dc in DIRS])[None, :, None, None]
    rate = move / lengths
    finite = np.isfinite(rate)
    return float(rate[finite].min()) if finite.any() else 0.0


def python_astar(move, switch, goal_value, start_rc, start_modes, *, time_limit_s: float | None = None):
    """Start-to-goal cost by A* in pure Python (the thesis's planner, on this graph).

    Args:
        goal_value: ``(M, H, W)``: finite at the goal states (their exit cost, usually 0), inf elsewhere.
            Every finite entry must lie in one cell: the heuristic aims at it.
        start_rc: ``(row, col)`` of the start.
        start_modes: mode indices the robot may start in (cost 0).

    Returns:
        ``(cost, path, expanded)``: the least energy (inf if unreachable), the states ``(mode, row, col)``
        from start to goal, and how many states were expanded.
    """
    move, switch, goal = _check_graph(move, switch, goal_value)
    m, _, h, w = move.shape
    hw = h * w
    cells = np.unique(np.argwhere(np.isfinite(goal))[:, 1:], axis=0)
    if len(cells) != 1:
        raise ValueError(f"python_astar needs the goal states in exactly one cell, got {len(cells)} cells")
    gr, gc = (int(x) for x in cells[0])
    rate = min_cost_per_cell(move)
    diag = math.sqrt(2.0) - 1.0

    def heur(cell):
        dy, dx = abs(cell // w - gr), abs(cell % w - gc)
        return rate * (max(dy, dx) + diag * min(dy, dx))

    mv, sw = _flat_lists(move, switch)
    exit_cost = goal.ravel().tolist()
    sink = m * hw  # pseudo-state: "arrived"; reached from goal states through their exit cost
    g = [INF] * (sink + 1)
    parent = [-1] * (sink + 1)
    heap = []
    sr, sc = (int(x) for x in start_rc)
    for a in start_modes:
        s = a * hw + sr * w + sc
        g[s] = 0.0
        heap.append((heur(sr * w + sc), s))
    heapq.heapify(heap)
    closed = [False] * (sink + 1)
    dirs = [(k, dr, dc, dr * w + dc) for k, (dr, dc) in enumerate(DIRS)]
    t0, expanded = time.perf_counter(), 0
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, s = pop(heap)
        if closed[s]:
            continue
        if s == sink:
            break
        closed[s] = True
        expanded += 1
        if time_limit_s is not None and not expanded & 4095 and time.perf_counter() - t0 > time_limit_s:
            raise TimeLimitExceeded("python A*", time_limit_s, f"{expanded} states expanded")
        gs = g[s]
        a, cell = divmod(s, hw)
        r, c = divmod(cell, w)
        if exit_cost[s] < INF and gs + exit_cost[s] < g[sink]:
            g[sink], parent[sink] = gs + exit_cost[s], s
            push(heap, (g[sink], sink))
        base, mva = a * hw, mv[a]
        for k, dr, dc, off in dirs:
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w:
                ng = gs + mva[k][cell]
                q = base + cell + off
                if ng < g[q]:
                    g[q], parent[q] = ng, s
                    push(heap, (ng + heur(cell + off), q))
        for b in range(m):
            if b != a:
                ng = gs + sw[a][b][cell]
                q = b * hw + cell
                if ng < g[q]:
                    g[q], parent[q] = ng, s
                    push(heap, (ng + heur(cell), q))
    if g[sink] == INF:
        return INF, [], expanded
    path, s = [], parent[sink]
    while s != -1:
        a, cell = divmod(s, hw)
        path.append((a, cell // w, cell % w))
        s = parent[s]
    return g[sink], path[::-1], expanded


# ------------------------------------------------------------------------------------------- pyastar2d


def ground_weights(move, mode: int = 0) -> np.ndarray:
    """A cell-weight grid for a single-mode grid planner from one mode's move costs.

    Weight of a cell = the least cost per cell-length of entering it (over the 8 ways in), inf where the
    mode cannot enter. Scaled so the least finite weight is 1, as pyastar2d's heuristic needs.

    Returns:
        ``(weights float32 (H, W), scale)``: multiply pyastar2d's path cost by ``scale`` for joules.
    """
    move = np.asarray(move, np.float64)[mode]
    _, h, w = move.shape
    enter = np.full((h, w), np.inf)
    for d, (dr, dc) in enumerate(DIRS):
        rate = move[d] / math.hypot(dr, dc)  # edge (r, c) -> (r + dr, c + dc) enters the target cell
        r0, r1, c0, c1 = max(0, -dr), h - max(0, dr), max(0, -dc), w - max(0, dc)
        tgt = enter[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        np.minimum(tgt, rate[r0:r1, c0:c1], out=tgt)
    finite = np.isfinite(enter)
    scale = float(enter[finite].min()) if finite.any() else 1.0
    scale = scale if scale > 0 else 1.0
    return np.maximum(enter / scale, 1.0).astype(np.float32), scale


def pyastar2d_path(weights, start_rc, goal_rc):
    """pyastar2d (C++) 8-connected path on an ``(H, W)`` weight grid: ``(N, 2)`` cells from start to goal, or ``None``
    when the goal is unreachable."""
    import pyastar2d

    return pyastar2d.astar_path(np.ascontiguousarray(weights, np.float32), tuple(int(x) for x in start_rc),
                                tuple(int(x) for x in goal_rc), allow_diagonal=True)


def path_cost(move, mode: int, path_rc) -> float:
    """Energy (J) of a single-mode ``(N, 2)`` cell path on ``move (M, 8, H, W)``: the sum of its move costs in
    ``mode`` (inf if any is forbidden)."""
    move = np.asarray(move, np.float64)
    index = {d: k for k, d in enumerate(DIRS)}
    total = 0.0
    for (r0, c0), (r1, c1) in zip(path_rc[:-1], path_rc[1:]):
        k = index.get((int(r1 - r0), int(c1 - c0)))
        if k is None:
            raise ValueError(f"path step {(r0, c0)} -> {(r1, c1)} is not one of the 8 moves")
        total += move[mode, k, r0, c0]
    return total

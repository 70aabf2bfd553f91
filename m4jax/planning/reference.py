"""The exposed graph as a scipy sparse matrix, and scipy's Dijkstra on it: the one reference the solver's tests and
``m4jax bench planner`` check :func:`m4jax.planning.solve_value` against."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from m4jax.planning.costmap import DIRS


def to_scipy(move, switch) -> sp.csr_matrix:
    """Directed graph over states ``m * H * W + r * W + c`` with an edge per finite move/switch cost.

    Args:
        move: ``(M, 8, H, W)`` move costs; switch: ``(M, M, H, W)`` switch costs (inf = forbidden).
    Returns:
        ``(M*H*W, M*H*W)`` CSR matrix, float64. Zero costs are stored as 1e-30 (far below float32 resolution of
        any value), so that no sparse conversion drops them as explicit zeros.
    """
    move = np.asarray(move, np.float64)
    switch = np.asarray(switch, np.float64)
    m, _, h, w = move.shape
    n = m * h * w
    ids = np.arange(n).reshape(m, h, w)
    src, dst, cost = [], [], []
    for d, (dr, dc) in enumerate(DIRS):
        c = move[:, d]
        r0, r1 = max(0, -dr), h - max(0, dr)
        c0, c1 = max(0, -dc), w - max(0, dc)
        cc = c[:, r0:r1, c0:c1]
        ok = np.isfinite(cc)
        src.append(ids[:, r0:r1, c0:c1][ok])
        dst.append(ids[:, r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
        cost.append(cc[ok])
    for a in range(m):
        for b in range(m):
            if a == b:
                continue
            c = switch[a, b]
            ok = np.isfinite(c)
            src.append(ids[a][ok])
            dst.append(ids[b][ok])
            cost.append(c[ok])
    src, dst, cost = map(np.concatenate, (src, dst, cost))
    cost = np.where(cost == 0, 1e-30, cost)
    return sp.csr_matrix((cost, (src, dst)), shape=(n, n))


def scipy_graph(move, switch) -> sp.csr_matrix:
    """The reversed ``(M*H*W, M*H*W)`` CSR graph of :func:`to_scipy` for ``move (M, 8, H, W)`` and ``switch (M, M,
    H, W)`` (edges point from a state to its predecessors), built once per map for :func:`scipy_value`."""
    return to_scipy(move, switch).T.tocsr()


def scipy_value(reversed_graph, goal_value) -> np.ndarray:
    """Cost-to-go ``(M, H, W)`` float64 by ``scipy.sparse.csgraph.dijkstra`` on :func:`scipy_graph`'s CSR.

    ``goal_value``: ``(M, H, W)``, finite at the goal states (0, or an exit cost), inf elsewhere. All goals at 0:
    one multi-source Dijkstra (``min_only``); otherwise a sink node joined to each goal state by its exit cost."""
    from scipy.sparse.csgraph import dijkstra

    goal = np.asarray(goal_value, np.float64)
    flat = goal.ravel()
    sources = np.flatnonzero(np.isfinite(flat))
    if len(sources) == 0:
        return np.full(goal.shape, np.inf)
    if np.all(flat[sources] == 0):
        dist = dijkstra(reversed_graph, directed=True, indices=sources, min_only=True)
        return dist.reshape(goal.shape)
    n = flat.size
    coo = reversed_graph.tocoo()
    rows = np.concatenate([coo.row, np.full(len(sources), n)])
    cols = np.concatenate([coo.col, sources])
    data = np.concatenate([coo.data, flat[sources]])  # explicit zeros here are edges
    ext = sp.csr_matrix((data, (rows, cols)), shape=(n + 1, n + 1))
    return dijkstra(ext, directed=True, indices=n)[:n].reshape(goal.shape)


def dijkstra_value(move, switch, goal_rc, goal_modes) -> np.ndarray:
    """Cost-to-go ``(M, H, W)`` float64 to the cell ``goal_rc`` (row, col) in the modes ``goal_modes``, by
    :func:`scipy_value`."""
    m, _, h, w = np.shape(move)
    goal = np.full((m, h, w), np.inf)
    goal[list(goal_modes), goal_rc[0], goal_rc[1]] = 0.0
    return scipy_value(scipy_graph(move, switch), goal)

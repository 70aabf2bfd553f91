"""The exposed graph as a scipy sparse matrix, for checking the solver against Dijkstra."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from m4jax.planning.costmap import DIRS


def to_scipy(move, switch) -> sp.csr_matrix:
    """Directed graph over states ``m * H * W + r * W + c`` with an edge per finite move/switch cost.

    Zero-cost edges are kept by storing them as a tiny positive epsilon is NOT done: scipy's csgraph drops
    explicit zeros, so zero costs are replaced by 1e-30 (well below float32 resolution of any value).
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


def dijkstra_value(move, switch, goal_rc, goal_modes) -> np.ndarray:
    """Cost-to-go ``(M, H, W)`` by scipy's Dijkstra on the reversed graph from all goal states."""
    from scipy.sparse.csgraph import dijkstra

    m, _, h, w = np.shape(move)
    g = to_scipy(move, switch).T.tocsr()
    goals = [mi * h * w + goal_rc[0] * w + goal_rc[1] for mi in goal_modes]
    dist = dijkstra(g, directed=True, indices=goals, min_only=True)
    return dist.reshape(m, h, w)

"""Hand-made graphs shared by the solver tests."""

import numpy as np

from m4jax.planning.costmap import DIRS


def diagonal_corridors(n: int = 16, seed: int = 7):
    """One mode, an n x n map whose only free cells are its two diagonals (one cell wide), random move costs in
    [0.5, 1.5) along them: every path crosses tile boundaries through tile corners. Returns (move, switch)."""
    r, c = np.mgrid[0:n, 0:n]
    free = (r == c) | (r + c == n - 1)
    rng = np.random.default_rng(seed)
    move = np.full((1, 8, n, n), np.inf, np.float32)
    for k, (dr, dc) in enumerate(DIRS):
        rr, cc = r + dr, c + dc
        inside = (rr >= 0) & (rr < n) & (cc >= 0) & (cc < n)
        ok = free & inside & free[np.clip(rr, 0, n - 1), np.clip(cc, 0, n - 1)]
        move[0, k][ok] = rng.uniform(0.5, 1.5, ok.sum())
    return move, np.full((1, 1, n, n), np.inf, np.float32)

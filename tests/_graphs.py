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


def mixed_terrain(seed: int, shape):
    """Heights and a drive traversability in [0, 1] where driving is open on part of the map (10-55 % of the
    drive moves finite on the tests' maps, against none with per-cell clutter): gentle random slopes, two walls
    1 m high (drive must go round or morph and fly over), small patches the ground mode can't enter, and per-cell
    traversability above the gate elsewhere (varied drive costs). Returns (h, trav)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    height = np.cumsum(rng.normal(0, 0.008, shape), axis=1).astype(np.float32)
    for _ in range(2):
        if rng.random() < 0.5:
            r, c0 = rng.integers(h), rng.integers(w // 2)
            height[r, c0 : c0 + w // 3] += 1.0
        else:
            c, r0 = rng.integers(w), rng.integers(h // 2)
            height[r0 : r0 + h // 3, c] += 1.0
    trav = (0.5 + 0.5 * rng.random(shape)).astype(np.float32)
    for r, c in zip(rng.integers(h, size=3), rng.integers(w, size=3)):
        trav[r : r + 2, c : c + 2] = 0.0
    return height, trav

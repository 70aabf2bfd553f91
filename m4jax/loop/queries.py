"""What the closed loop asks of its current map and its current path.

* :func:`drive_score` - the loop's ground traversability (the shipped net or the classical score; see below);
* :func:`forbidden_cells` - where a ground mode may not go on this map (:func:`m4jax.planning.costmap.ground_forbidden`);
* :func:`path_blocked`, :func:`length_left` - whether the path ahead enters a forbidden cell, how much is left;
* :func:`footprint_max_fn`, :func:`landing_spot_fn` - the follower's flight floor and landing-spot search.

The loop scores the ground with :func:`m4jax.traversability.default_traversability` (``source="net"``: the
shipped net at the map's resolution where weights exist for ``drive``, else the classical score;
``source="classical"``: the classical score), and closes the cells the unknown-cell policy closes
(:func:`m4jax.planning.unknown.close_scores`). Planning and the path-validity test use the same score.
"""

from __future__ import annotations

import numpy as np

from m4jax.grid import GridSpec
from m4jax.loop.control import closest_on_path
from m4jax.planning.costmap import ground_forbidden
from m4jax.planning.modes import EnergyModel
from m4jax.planning.unknown import close_scores
from m4jax.traversability import default_traversability


def drive_score(height, resolution: float, source: str = "net", closed: np.ndarray | None = None):
    """``(H, W)`` traversability in [0, 1] of the ground layer ``"drive"`` on a ``(H, W)`` height map, scored by
    ``source`` (``"net"`` or ``"classical"``), 0 on the ``(H, W)`` bool ``closed`` cells."""
    grid = GridSpec(resolution, np.shape(height))
    return close_scores(default_traversability(height, grid, ["drive"], source=source)["drive"], closed)


def forbidden_cells(height: np.ndarray, resolution: float, energy: EnergyModel, source: str = "net",
                    closed: np.ndarray | None = None, margin: float = 0.0) -> np.ndarray:
    """``(H, W)`` bool: cells a ground mode may not enter on this ``(H, W)`` map (score below the threshold minus
    ``margin``, inflated by the robot radius; ``source`` and ``closed`` as :func:`drive_score`). The map's edge does
    not inflate here: :func:`path_blocked` asks about cells on the map only. A positive ``margin`` is the
    path-validity hysteresis: a plan avoids scores below the threshold, an existing path is invalid only where
    scores fall clearly below it, so cells scoring near the threshold do not flicker a path in and out."""
    forb = ground_forbidden(drive_score(height, resolution, source, closed), energy.traversability_threshold - margin,
                            energy.robot_radius_m / resolution, edge=False)
    return np.asarray(forb)


def path_blocked(path_xy: np.ndarray, xy: np.ndarray, forbidden: np.ndarray, grid: GridSpec, skip_m: float = 0.4,
                 horizon_m: float = 3.0) -> bool:
    """Whether the ``(k, 2)`` polyline ahead of ``xy`` (from ``skip_m`` to ``horizon_m`` along it, sampled every
    5 cm from the vertex nearest ``xy``) enters a forbidden cell of the ``(H, W)`` mask; samples off the map do
    not count. Farther changes wait for the periodic replan, so map noise far away does not make the robot
    dither."""
    pts = [xy]
    pts += list(path_xy[np.argmin(np.linalg.norm(path_xy - xy, axis=1)):])
    pts = np.asarray(pts)
    samples, run = [], 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(int(np.linalg.norm(b - a) / 0.05), 1)
        for f in np.arange(n) / n:
            p = a + f * (b - a)
            if skip_m <= run <= horizon_m:
                samples.append(p)
            run += np.linalg.norm(b - a) / n
    if not samples:
        return False
    rc = grid.world_to_cell(np.asarray(samples))
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < grid.shape[0]) & (rc[:, 1] >= 0) & (rc[:, 1] < grid.shape[1])
    rc = rc[ok]
    return bool(forbidden[rc[:, 0], rc[:, 1]].any())


def length_left(path_xy: np.ndarray, xy: np.ndarray) -> float:
    """Length of the ``(k, 2)`` polyline from its point closest to ``xy`` to its end, m."""
    if len(path_xy) < 2:
        return 0.0
    i, t, _ = closest_on_path(path_xy, xy)
    seg = np.linalg.norm(np.diff(path_xy, axis=0), axis=1)
    return float((1 - t) * seg[i] + seg[i + 1:].sum())


def footprint_max_fn(mapper, radius_m: float, ahead_m: float = 1.5):
    """``fn(xy, direction=None, ahead=ahead_m) -> float``: the highest mapped terrain within ``radius_m`` (a
    square of cells) of ``xy`` and, with a ``direction``, of points every 0.2 m along it up to ``ahead``; -inf
    where no such cell is on the map. ``mapper`` has ``grid`` and ``height() -> (H, W)``."""
    grid = mapper.grid
    k = int(np.ceil(radius_m / grid.resolution))

    def fn(xy, direction=None, ahead=ahead_m):
        h = mapper.height()
        pts = [np.asarray(xy, float)]
        if direction is not None and np.linalg.norm(direction[:2]) > 1e-6:
            u = direction[:2] / np.linalg.norm(direction[:2])
            pts += [pts[0] + u * s for s in np.arange(0.2, ahead + 1e-9, 0.2)]
        best = -np.inf
        for p in pts:
            r, c = grid.world_to_cell(p)
            r0, r1 = max(r - k, 0), min(r + k + 1, grid.shape[0])
            c0, c1 = max(c - k, 0), min(c + k + 1, grid.shape[1])
            if r0 < r1 and c0 < c1:
                best = max(best, float(h[r0:r1, c0:c1].max()))
        return best

    return fn


def landing_spot_fn(mapper, radius_m: float, search_m: float = 1.0, step_m: float = 0.15):
    """``fn(xy) -> (2,) xy or None``: the nearest cell centre within ``search_m`` of ``xy`` whose disc of
    ``radius_m`` holds no mapped terrain more than ``step_m`` above the lowest terrain at that cell (so the rotors
    clear the walls while landing); None if there is none."""
    from scipy import ndimage

    grid = mapper.grid
    k = int(np.ceil(radius_m / grid.resolution))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    disc = yy**2 + xx**2 <= k * k

    def fn(xy):
        h = mapper.height()
        clear = ndimage.maximum_filter(h, footprint=disc, mode="nearest") - ndimage.minimum_filter(h, size=3) <= step_m
        r, c = grid.world_to_cell(np.asarray(xy, float))
        s = int(np.ceil(search_m / grid.resolution))
        r0, r1 = max(r - s, 0), min(r + s + 1, grid.shape[0])
        c0, c1 = max(c - s, 0), min(c + s + 1, grid.shape[1])
        rr, cc = np.nonzero(clear[r0:r1, c0:c1])
        if len(rr) == 0:
            return None
        dist = np.hypot(rr + r0 - r, cc + c0 - c)
        i = int(np.argmin(dist))
        if dist[i] > s:
            return None
        return np.asarray(grid.cell_to_world(np.array([rr[i] + r0, cc[i] + c0])), float)

    return fn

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


def mark_blocked(blocked: np.ndarray, grid: GridSpec, xy, yaw: float, ahead_m: tuple[float, float] = (0.1, 0.55),
                 half_width_m: float = 0.25, height: np.ndarray | None = None, raised_m: float = 0.06,
                 feature_m: float = 2.5) -> None:
    """Set (in place) the cells of the ``(H, W)`` mask under the strip ahead of a blocked robot at ``xy``, heading
    ``yaw``: ``ahead_m`` along the heading from the chassis centre, ``half_width_m`` to each side; with the map's
    ``(H, W)`` ``height``, also the raised feature the strip meets (cells more than ``raised_m`` above the ground
    under the robot, 8-connected to a raised strip cell, within ``feature_m``)."""
    u = np.arange(ahead_m[0], ahead_m[1] + 1e-9, 0.5 * grid.resolution)
    v = np.arange(-half_width_m, half_width_m + 1e-9, 0.5 * grid.resolution)
    uu, vv = np.meshgrid(u, v)
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.stack([xy[0] + c * uu - s * vv, xy[1] + s * uu + c * vv], -1).reshape(-1, 2)
    rc = grid.world_to_cell(pts)
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < grid.shape[0]) & (rc[:, 1] >= 0) & (rc[:, 1] < grid.shape[1])
    blocked[rc[ok, 0], rc[ok, 1]] = True
    if height is None:
        return
    # The raised feature that stopped the robot (a rail, a bar, a low step the score let pass): every cell within
    # feature_m of the robot that stands more than raised_m above the ground under it and is connected to a raised
    # cell of the strip.
    from scipy import ndimage

    h = np.asarray(height)
    r, c = grid.world_to_cell(np.asarray(xy, float))
    k = int(np.ceil(feature_m / grid.resolution))
    r0, r1, c0, c1 = max(r - k, 0), min(r + k + 1, grid.shape[0]), max(c - k, 0), min(c + k + 1, grid.shape[1])
    win = h[r0:r1, c0:c1]
    g = int(np.ceil(0.25 / grid.resolution))
    ground = float(np.median(h[max(r - g, 0):r + g + 1, max(c - g, 0):c + g + 1]))
    raised = win > ground + raised_m
    seeds = np.zeros_like(raised)
    inside = ok & (rc[:, 0] >= r0) & (rc[:, 0] < r1) & (rc[:, 1] >= c0) & (rc[:, 1] < c1)
    seeds[rc[inside, 0] - r0, rc[inside, 1] - c0] = True
    seeds &= raised
    if not seeds.any():
        return
    labels, _ = ndimage.label(raised, structure=np.ones((3, 3)))
    hit = np.unique(labels[seeds])
    blocked[r0:r1, c0:c1] |= np.isin(labels, hit[hit > 0])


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


def unseen_ahead(path_xy: np.ndarray, xy: np.ndarray, yaw: float, known: np.ndarray, grid: GridSpec,
                 near_m: tuple[float, float] = (0.35, 0.8), facing_rad: float = 0.3) -> np.ndarray:
    """``(n, 2)`` cells (row, col) of the ``(H, W)`` map that the ``(k, 2)`` polyline ahead of ``xy`` crosses between
    ``near_m`` along it and that the map has never observed, while the robot (heading ``yaw``) faces that stretch
    within ``facing_rad``; empty otherwise. On ground the front camera sees from ~0.25 m ahead, so a cell there
    still unseen while the robot faces it is hidden below an edge: the shadow beyond a drop."""
    i, _, _ = closest_on_path(path_xy, np.asarray(xy, float))
    pts = np.asarray([np.asarray(xy, float), *path_xy[i + 1:]])
    samples, run = [], 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(int(np.linalg.norm(b - a) / 0.05), 1)
        for f in np.arange(n) / n:
            if near_m[0] <= run <= near_m[1]:
                samples.append(a + f * (b - a))
            run += np.linalg.norm(b - a) / n
    if not samples:
        return np.zeros((0, 2), int)
    far = samples[-1] - xy
    if abs(float(np.angle(np.exp(1j * (np.arctan2(far[1], far[0]) - yaw))))) > facing_rad:
        return np.zeros((0, 2), int)
    rc = grid.world_to_cell(np.asarray(samples))
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < grid.shape[0]) & (rc[:, 1] >= 0) & (rc[:, 1] < grid.shape[1])
    rc = rc[ok]
    return np.unique(rc[~np.asarray(known)[rc[:, 0], rc[:, 1]]], axis=0)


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


def landing_spot_fn(mapper, radius_m: float, search_m: float = 3.0, step_m: float = 0.15):
    """``fn(xy) -> (2,) xy or None``: the nearest cell centre within ``search_m`` of ``xy`` whose disc of
    ``radius_m`` lies on the map and holds no mapped terrain more than ``step_m`` above the lowest terrain at that
    cell (so the rotors clear the walls while landing) nor more than ``step_m`` below the highest (so the robot does
    not land at a cliff's edge, where the first turn on the spot slides it over). Where no cell within ``search_m``
    is clear, the one whose disc holds the least height difference (the flattest there is); None only where the
    search square holds no cell whose disc lies on the map."""
    from scipy import ndimage

    grid = mapper.grid
    k = int(np.ceil(radius_m / grid.resolution))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    disc = yy**2 + xx**2 <= k * k

    def fn(xy):
        h = mapper.height()
        hi, lo = ndimage.maximum_filter(h, footprint=disc, mode="nearest"), ndimage.minimum_filter(h, size=3)
        hi3, lo_disc = ndimage.maximum_filter(h, size=3), ndimage.minimum_filter(h, footprint=disc, mode="nearest")
        excess = np.maximum(hi - lo, hi3 - lo_disc)  # the worse of the two height differences
        excess[:k], excess[-k:], excess[:, :k], excess[:, -k:] = np.inf, np.inf, np.inf, np.inf  # the disc on the map
        r, c = grid.world_to_cell(np.asarray(xy, float))
        s = int(np.ceil(search_m / grid.resolution))
        r0, r1 = max(r - s, 0), min(r + s + 1, grid.shape[0])
        c0, c1 = max(c - s, 0), min(c + s + 1, grid.shape[1])
        win = excess[r0:r1, c0:c1]
        rr, cc = np.mgrid[r0:r1, c0:c1]
        dist = np.hypot(rr - r, cc - c)
        inside = (dist <= s) & np.isfinite(win)
        if not inside.any():
            return None
        clear = inside & (win <= step_m)
        if clear.any():
            i = np.unravel_index(np.argmin(np.where(clear, dist, np.inf)), win.shape)
        else:  # the flattest, nearest first among equals
            i = np.unravel_index(np.lexsort((np.where(inside, dist, np.inf).ravel(),
                                             np.where(inside, win, np.inf).ravel()))[0], win.shape)
        return np.asarray(grid.cell_to_world(np.array([rr[i], cc[i]])), float)

    return fn

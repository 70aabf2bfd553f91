"""Map a terrain with simulated cameras: drive (or fly) a trajectory, render depth, fuse, compare with truth."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import jax
import numpy as np

from m4jax.grid import GridSpec
from m4jax.mapping.state import MapParams, MapState, init_state, move_to
from m4jax.mapping.update import update
from m4jax.robot import LEG_LENGTH_M, WHEEL_RADIUS_M
from m4jax.sensors.camera import DepthCamera, body_pose, down_mount, forward_mount, height_at, simulate_cloud
from m4jax.terrain import Terrain


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """How the simulated robot moves and sees."""

    trajectory: str = "line"
    """``line``: start to goal; ``sweep``: a lawnmower over the whole terrain (rows ``sweep_spacing`` apart)."""
    step_m: float = 0.25
    """Distance between frames (m)."""
    speed: float = 1.0
    """m/s, for the cloud stamps."""
    sweep_spacing: float = 4.0
    body_height: float = WHEEL_RADIUS_M + LEG_LENGTH_M
    """Body origin above the terrain when driving (m): the M4's ride height with its legs down (0.23 m)."""
    fly_height: float = 0.0
    """> 0: fly this high above the terrain and use the down camera too."""
    camera: DepthCamera = DepthCamera()
    seed: int = 0


def scenario_params(terrain: Terrain | None = None, resolution: float = 0.04, window_m: float | None = None,
                    camera: DepthCamera = DepthCamera()) -> MapParams:
    """Map parameters matched to the simulated camera: point variance ``(c z²)² + floor`` (stereo noise plus the
    spread of heights inside one cell), a map of ``(H, W)`` cells that covers ``terrain`` (or a ``window_m``
    square window)."""
    if window_m is not None:
        n = int(round(window_m / resolution))
        shape = (n, n)
    else:
        if terrain is None:
            raise ValueError("scenario_params needs a terrain or a window size")
        sx, sy = terrain.grid.size
        shape = (int(math.ceil(sy / resolution)), int(math.ceil(sx / resolution)))
    return MapParams(resolution=resolution, shape=shape, noise_factor=max(camera.noise_coeff, 1e-6) ** 2,
                     noise_power=4.0, min_point_variance=1e-4, max_range=camera.max_depth,
                     max_ray_length=camera.max_depth, drift_variance_thresh=1e-3)


def trajectory(terrain: Terrain, cfg: SimConfig) -> np.ndarray:
    """``(T, 3)`` body ``(x, y, yaw)`` along the chosen path, one row per frame."""
    if cfg.step_m <= 0:
        raise ValueError("SimConfig.step_m must be positive")
    if cfg.trajectory == "line":
        corners = [np.asarray(terrain.start, float), np.asarray(terrain.goal, float)]
    elif cfg.trajectory == "sweep":
        x0, y0 = terrain.grid.origin
        sx, sy = terrain.grid.size
        margin = 0.5
        ys = np.arange(y0 + margin, y0 + sy - margin + 1e-9, cfg.sweep_spacing)
        corners = []
        for i, y in enumerate(ys):
            row = [(x0 + margin, y), (x0 + sx - margin, y)]
            corners += row if i % 2 == 0 else row[::-1]
        corners = [np.asarray(c, float) for c in corners]
    else:
        raise ValueError(f"SimConfig.trajectory must be 'line' or 'sweep', got {cfg.trajectory!r}")
    out = []
    for a, b in zip(corners[:-1], corners[1:]):
        d = b - a
        length = float(np.hypot(*d))
        n = max(1, int(math.ceil(length / cfg.step_m)))
        yaw = math.atan2(d[1], d[0])
        for k in range(n):
            p = a + d * (k / n)
            out.append((p[0], p[1], yaw))
    out.append((corners[-1][0], corners[-1][1], out[-1][2] if out else 0.0))
    return np.asarray(out, np.float64)


def truth_on(state: MapState, terrain: Terrain) -> np.ndarray:
    """``(H, W)`` float64 ground truth (m) at the window's cell centres (the renderer's bilinear surface), NaN off the terrain."""
    grid = state.grid()
    xs, ys = grid.cell_centers()
    return height_at(terrain.height, terrain.grid, xs, ys)


def map_metrics(state: MapState, terrain: Terrain | None) -> dict:
    """RMSE and max error (m) of the ``(H, W)`` world elevation on observed cells against truth; coverage of the
    window (and of the terrain), as a dict of floats."""
    elev = np.asarray(state.world_elevation())
    valid = np.isfinite(elev)
    out = {"observed_cells": int(valid.sum()), "coverage": float(valid.mean())}
    if terrain is not None:
        truth = truth_on(state, terrain)
        both = valid & np.isfinite(truth)
        err = elev[both] - truth[both]
        out.update(
            rmse_m=float(np.sqrt(np.mean(err**2))) if err.size else None,
            max_abs_err_m=float(np.abs(err).max()) if err.size else None,
            p99_abs_err_m=float(np.quantile(np.abs(err), 0.99)) if err.size else None,
            coverage_of_terrain=float(both.sum() / max(np.isfinite(truth).sum(), 1)),
        )
    return out


def map_terrain(terrain: Terrain, cfg: SimConfig = SimConfig(), params: MapParams | None = None,
                window: bool = False, progress: Callable[[int, int], None] | None = None,
                max_frames: int | None = None) -> tuple[MapState, dict]:
    """Build a map of ``terrain`` from simulated cameras along :func:`trajectory`.

    With ``window`` the map is robot-centric and follows the robot with :func:`move_to`; otherwise it is one
    fixed window centred on the terrain (``params.shape`` should cover it, see :func:`scenario_params`).
    Returns the final state (layers ``(6, H, W)``, ``params.shape``) and stats (frames, points, seconds spent in ``update``, points per second).
    """
    params = params or scenario_params(terrain, camera=cfg.camera)
    traj = trajectory(terrain, cfg)
    if max_frames is not None:
        traj = traj[:max_frames]
    center = (*terrain.grid.center, 0.0)
    if window:
        x, y = traj[0, :2]
        center = (x, y, float(height_at(terrain.height, terrain.grid, x, y)))
    state = init_state(params, center=center)
    mounts = [forward_mount()] + ([down_mount()] if cfg.fly_height > 0 else [])
    key = jax.random.PRNGKey(cfg.seed)
    n_points = 0
    t_update = t_compile = 0.0
    height = np.asarray(terrain.height)
    for i, (x, y, yaw) in enumerate(traj):
        ground = float(height_at(height, terrain.grid, x, y))
        z = ground + (cfg.fly_height if cfg.fly_height > 0 else cfg.body_height)
        body = body_pose(x, y, z, yaw)
        if window:
            state = move_to(state, (x, y, ground), params)
        for m in mounts:
            key, sub = jax.random.split(key)
            pose = body @ m
            pts = simulate_cloud(cfg.camera, height, terrain.grid, pose, sub)
            pts.block_until_ready()
            t0 = time.perf_counter()
            state = update(state, pts, pose, params, stamp=i * cfg.step_m / cfg.speed)
            jax.block_until_ready(state.elevation)
            if i == 0:  # the first update of each camera compiles: keep it out of the rate
                t_compile += time.perf_counter() - t0
            else:
                t_update += time.perf_counter() - t0
                n_points += int(pts.shape[0])
        if progress is not None:
            progress(i + 1, len(traj))
    stats = {"frames": int(len(traj)), "clouds": int(len(traj) * len(mounts)), "points_timed": n_points,
             "update_s": t_update, "first_update_s": t_compile, "points_per_s": n_points / max(t_update, 1e-9)}
    return state, stats


def planning_grid_like(state: MapState, grid: GridSpec) -> bool:
    """Whether the ``(H, W)`` map window coincides with ``grid`` cell for cell."""
    g = state.grid()
    return g.shape == grid.shape and abs(g.resolution - grid.resolution) < 1e-9 and np.allclose(g.origin, grid.origin)

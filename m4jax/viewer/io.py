"""Files the viewer opens: height maps, saved plans and closed-loop run logs (all ``.npz``, no pickle).

Plan file: :mod:`m4jax.interop.planfile` (what ``m4jax plan --save`` and :func:`save_plan` write): height,
resolution, origin, frame, start, goal, waypoints, modes, segment and times per waypoint.

Run log (the closed loop writes it; only ``times``, ``poses``, ``modes`` are required)::

    times        float  (T,)     seconds, non-decreasing
    poses        float  (T, 7)   x, y, z, qw, qx, qy, qz (world frame, quaternion w first as in jaxlie/viser)
    modes        str    (T,)     mode name per frame (or int (T,) indices into ``mode_names`` str (M,))
    cloud_points float  (N, 3)   world-frame points seen during the run, all frames concatenated
    cloud_frame  int    (N,)     frame index in [0, T) of each point
    height, resolution, origin, variance (H, W), start, goal   the map to draw under the run
    plan_waypoints (K, 3), plan_modes (K,)                     the plan being followed
    tasks (T,) str, energy_model_J (T,), energy_actuator_J (T,), status str ()   shown on the timeline
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path
from m4jax.grid import GridSpec


@dataclasses.dataclass(frozen=True)
class MapData:
    """A height map to show, with the optional layers and task that a file may carry."""

    height: np.ndarray
    """``(H, W)`` float32 heights (m) on ``grid``."""
    grid: GridSpec
    start: tuple[float, float] | None = None
    """World ``(x, y)`` of the start (m)."""
    goal: tuple[float, float] | None = None
    """World ``(x, y)`` of the goal (m)."""
    variance: np.ndarray | None = None
    """``(H, W)`` elevation variance (m^2) from mapping; ``None`` for ground truth."""
    name: str = "map"
    valid: np.ndarray | None = None
    """``(H, W)`` bool: cells the elevation map has observed (``None`` = all). The viewer gives unobserved cells
    the height and score of its unknown-cell policy (:mod:`m4jax.planning.unknown`) before drawing and planning."""
    upper_bound: np.ndarray | None = None
    """``(H, W)`` world heights (m) the terrain is known to lie below (NaN where none), or ``None``."""


@dataclasses.dataclass(frozen=True)
class PlanData:
    """A plan as drawn: its segments and summary numbers (what :func:`load_plan` returns)."""

    segments: list
    """``[(mode, waypoints (k, 3)), ...]`` in order."""
    energy_J: float = float("nan")
    time_s: float = float("nan")
    length_m: float = float("nan")
    reachable: bool = True

    @property
    def waypoints(self) -> np.ndarray:
        """``(K, 3)`` float world waypoints (m) of all segments in order."""
        return np.concatenate([w for _, w in self.segments]) if self.segments else np.zeros((0, 3))

    @property
    def modes(self) -> tuple[str, ...]:
        """Mode name per waypoint (``K`` of them)."""
        return tuple(m for m, w in self.segments for _ in range(len(w)))


@dataclasses.dataclass(frozen=True)
class RunLog:
    """A closed-loop run to play back (see the module docstring for the file layout)."""

    times: np.ndarray
    """``(T,)`` seconds."""
    poses: np.ndarray
    """``(T, 7)`` x, y, z, qw, qx, qy, qz."""
    modes: tuple[str, ...]
    """Mode name per frame."""
    cloud_points: np.ndarray | None = None
    """``(N, 3)`` world points, or ``None``."""
    cloud_frame: np.ndarray | None = None
    """``(N,)`` frame index of each point."""
    map: MapData | None = None
    plan: PlanData | None = None
    per_frame: dict = dataclasses.field(default_factory=dict)
    """Optional ``(T,)`` extras shown on the timeline (the loop's ``tasks``, ``energy_model_J``, ...)."""
    status: str = ""
    """The loop's ``status`` ("done", "crashed: ...")."""

    def __post_init__(self) -> None:
        t = len(self.times)
        if self.poses.shape != (t, 7):
            raise ValueError(f"run log: poses has shape {self.poses.shape}, expected ({t}, 7) = (len(times), xyz + wxyz)")
        if len(self.modes) != t:
            raise ValueError(f"run log: {len(self.modes)} modes for {t} frames; need one mode per frame")
        if t == 0:
            raise ValueError("run log has no frames (times is empty)")
        if not (np.isfinite(self.times).all() and np.isfinite(self.poses).all()):
            raise ValueError("run log: times and poses must be finite")
        if (np.diff(self.times) < 0).any():
            raise ValueError("run log: times must be non-decreasing")
        if (self.cloud_points is None) != (self.cloud_frame is None):
            raise ValueError("run log: cloud_points and cloud_frame come together (both or neither)")
        if self.cloud_points is not None:
            n = len(self.cloud_points)
            if self.cloud_points.shape != (n, 3) or self.cloud_frame.shape != (n,):
                raise ValueError(f"run log: cloud_points must be (N, 3) and cloud_frame (N,), got {self.cloud_points.shape}, {self.cloud_frame.shape}")
            if n and (self.cloud_frame.min() < 0 or self.cloud_frame.max() >= t):
                raise ValueError(f"run log: cloud_frame values must lie in [0, {t})")

    def frame_at(self, t_s: float) -> int:
        """Index of the last frame at or before time ``t_s`` (clamped)."""
        return int(np.clip(np.searchsorted(self.times, t_s, side="right") - 1, 0, len(self.times) - 1))


PER_FRAME_KEYS = ("tasks", "energy_model_J", "energy_actuator_J")
"""Optional per-frame arrays of a run log that the timeline shows."""


def _open_npz(path: Path, what: str):
    from m4jax.interop.planfile import read_npz

    return read_npz(path, what)


def _xy(value, path, name, grid: GridSpec) -> tuple[float, float]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (2,) or not np.isfinite(arr).all():
        raise ValueError(f"{path}: {name} must be a finite (x, y) pair in metres, got shape {np.shape(value)}")
    if not bool(grid.contains(arr)):
        raise ValueError(f"{path}: {name} {tuple(arr)} lies outside the map ({grid.origin} + {grid.size} m)")
    return float(arr[0]), float(arr[1])


def _map_from_arrays(d: dict, path: Path, name: str) -> MapData:
    """The map stored beside a plan or run (same keys as a height-map ``.npz``)."""
    from m4jax.terrain.io import load_heightmap

    if "height" not in d:
        raise ValueError(f"{path}: no 'height' array; the file holds {sorted(d)}")
    height, grid = load_heightmap(path, key="height")
    return _with_extras(height, grid, d, path, name)


def _with_extras(height: np.ndarray, grid: GridSpec, d: dict, path, name: str) -> MapData:
    variance = None
    if "variance" in d:
        variance = np.asarray(d["variance"])
        if variance.shape != height.shape:
            raise ValueError(f"{path}: 'variance' has shape {variance.shape} but 'height' has {height.shape}; they must match")
        variance = variance.astype(np.float32)
    start = _xy(d["start"], path, "start", grid) if "start" in d else None
    goal = _xy(d["goal"], path, "goal", grid) if "goal" in d else None
    return MapData(height, grid, start, goal, variance, name)


def load_map(path: str | os.PathLike, resolution: float | None = None) -> MapData:
    """A height map file (``.npz`` / ``.npy`` / ``.png`` via :func:`m4jax.terrain.io.load_heightmap`) as ``(H, W)``
    float32 metres, plus the optional ``(H, W)`` ``variance`` and ``(2,)`` ``start`` and ``goal`` arrays of an
    ``.npz``; or a GridMap bag / raster DEM (:func:`m4jax.interop.sources.load_terrain`) with its known cells.

    Raises ``ValueError`` / ``FileNotFoundError`` with a message that names the problem (wrong shape, NaN,
    missing resolution, start off the map, ...).
    """
    from m4jax.interop.sources import load_terrain
    from m4jax.terrain.io import load_heightmap

    path = Path(path)
    if path.suffix.lower() == ".npz" and path.is_file() and zipfile.is_zipfile(path):
        d = _open_npz(path, "map")
        if "elevation_world" in d:
            return _mapping_output(d, path, resolution)
    if path.exists():
        src = load_terrain(path)
        if src is not None:
            return MapData(src.height, src.grid, None, None, None, path.stem, src.valid)
    height, grid = load_heightmap(path, resolution=resolution)
    min_cells = 2
    if min(grid.shape) < min_cells:
        raise ValueError(f"{path}: height map of shape {grid.shape} is too small to draw; need at least {min_cells}x{min_cells} cells")
    extras = _open_npz(path, "map") if path.suffix.lower() == ".npz" else {}
    return _with_extras(height, grid, extras, path, path.stem)


def _mapping_output(d: dict, path: Path, resolution: float | None) -> MapData:
    """An elevation map written by ``m4jax.mapping.io.save_map`` (world heights, NaN where unobserved), read by
    :func:`m4jax.terrain.io.load_observed`; unobserved cells hold the lowest observed height until a policy fills them."""
    from m4jax.terrain.io import load_observed

    raw = np.asarray(d["elevation_world"])
    if raw.ndim != 2 or min(raw.shape) < 2:
        raise ValueError(f"{path}: 'elevation_world' has shape {raw.shape}; need a 2-D (H, W) map of at least 2x2")
    try:
        obs, grid, valid, upper = load_observed(path, resolution=resolution)
    except ValueError as err:
        if "no observed cell" in str(err):
            raise ValueError(f"{path}: the elevation map has no observed (valid) cell to show") from None
        raise
    height = np.where(valid, obs, obs[valid].min()).astype(np.float32)
    variance = None
    if "variance" in d:
        variance = np.where(valid, np.asarray(d["variance"], np.float64), np.nan).astype(np.float32)
        if variance.shape != raw.shape:
            raise ValueError(f"{path}: 'variance' has shape {variance.shape} but the elevation map has {raw.shape}")
    return MapData(height, grid, None, None, variance, path.stem, valid, upper)


def save_plan(path: str | os.PathLike, plan, height: np.ndarray, grid: GridSpec, start, goal, frame_id: str = "map") -> None:
    """Write a plan (anything with ``segments``; a :class:`PlanData` or the planner's ``Plan``) and its ``(H, W)``
    height map (m) to ``path`` as a plan file (:mod:`m4jax.interop.planfile`), atomically."""
    from m4jax.interop import planfile
    from m4jax.viewer.scene import _items

    wps, modes, seg = [], [], []
    for i, (mode, w) in enumerate(_items(plan.segments)):
        w = np.asarray(w, dtype=np.float64).reshape(-1, 3)
        wps.append(w)
        modes += [str(mode)] * len(w)
        seg += [i] * len(w)
    planfile.write(path, height=height, grid=grid, start=start, goal=goal,
                   waypoints=np.concatenate(wps) if wps else np.zeros((0, 3)), modes=modes, segment=seg,
                   frame_id=frame_id, energy_J=plan.energy_J, time_s=plan.time_s, length_m=plan.length_m,
                   reachable=plan.reachable, compress=False)


def _segments(wps: np.ndarray, modes: np.ndarray, seg: np.ndarray | None, path) -> list:
    from m4jax.viewer.scene import segments_from_waypoints

    wps = np.asarray(wps, dtype=np.float64)
    if wps.ndim != 2 or wps.shape[1] != 3 or not np.isfinite(wps).all():
        raise ValueError(f"{path}: waypoints must be a finite (N, 3) array, got shape {wps.shape}")
    modes = np.asarray(modes).reshape(-1)
    if modes.dtype.kind != "U" or len(modes) != len(wps):
        raise ValueError(f"{path}: modes must be {len(wps)} mode names (str), got {modes.dtype} {modes.shape}")
    if seg is None:
        return segments_from_waypoints(wps, modes)
    seg = np.asarray(seg).reshape(-1)
    if len(seg) != len(wps) or (len(seg) and (np.diff(seg) < 0).any()):
        raise ValueError(f"{path}: segment must hold one non-decreasing index per waypoint")
    out = []
    for s in np.unique(seg):
        idx = np.nonzero(seg == s)[0]
        if len(set(modes[idx])) != 1:
            raise ValueError(f"{path}: segment {s} mixes modes {sorted(set(modes[idx]))}")
        out.append((str(modes[idx[0]]), wps[idx]))
    return out


def load_plan(path: str | os.PathLike) -> tuple[MapData, PlanData]:
    """Read a plan file (:mod:`m4jax.interop.planfile`; ``m4jax plan --save`` and :func:`save_plan` write it):
    its map (``(H, W)`` heights) and the plan."""
    from m4jax.interop import planfile

    path = Path(path)
    f = planfile.read(path)
    if min(f.grid.shape) < 2:
        raise ValueError(f"{path}: height map of shape {f.grid.shape} is too small to draw; need at least 2x2 cells")
    for key, xy in (("start", f.start), ("goal", f.goal)):
        if not bool(f.grid.contains(np.asarray(xy))):
            raise ValueError(f"{path}: {key} {tuple(xy)} lies outside the map ({f.grid.origin} + {f.grid.size} m)")
    m = MapData(f.height, f.grid, f.start, f.goal, None, path.stem, f.valid)
    plan = PlanData(_segments(f.waypoints, np.asarray(f.modes, dtype=str), f.segment, path),
                    f.energy_J, f.time_s, f.length_m, reachable=f.reachable)
    return m, plan


def load_run(path: str | os.PathLike) -> RunLog:
    """Read a closed-loop run log (layout in the module docstring): ``(T,)`` times, ``(T, 7)`` poses, ..."""
    path = Path(path)
    d = _open_npz(path, "run log")
    for key in ("times", "poses", "modes"):
        if key not in d:
            raise ValueError(f"{path}: not a run log (no {key!r}); it holds {sorted(d)}")
    modes = np.asarray(d["modes"]).reshape(-1)
    if modes.dtype.kind in "iu":
        if "mode_names" not in d:
            raise ValueError(f"{path}: integer modes need a 'mode_names' array of names")
        names = np.asarray(d["mode_names"]).reshape(-1)
        if len(modes) and (modes.min() < 0 or modes.max() >= len(names)):
            raise ValueError(f"{path}: mode indices must lie in [0, {len(names)})")
        modes = names[modes]
    elif modes.dtype.kind != "U":
        raise ValueError(f"{path}: modes must be str names or int indices, got dtype {modes.dtype}")
    cloud_p = np.asarray(d["cloud_points"], np.float32) if "cloud_points" in d else None
    cloud_f = np.asarray(d["cloud_frame"]).astype(np.int64) if "cloud_frame" in d else None
    m = _map_from_arrays(d, path, path.stem) if "height" in d else None
    plan = None
    if "plan_waypoints" in d:
        plan = PlanData(_segments(d["plan_waypoints"], d["plan_modes"], None, path))
    t = len(np.asarray(d["times"]).reshape(-1))
    per_frame = {k: np.asarray(d[k]).reshape(-1) for k in PER_FRAME_KEYS if k in d and np.asarray(d[k]).size == t}
    status = str(d["status"]) if "status" in d and np.asarray(d["status"]).dtype.kind == "U" else ""
    return RunLog(
        np.asarray(d["times"], np.float64).reshape(-1), np.asarray(d["poses"], np.float64),
        tuple(str(x) for x in modes), cloud_p, cloud_f, m, plan, per_frame, status,
    )


def save_run(path: str | os.PathLike, run: RunLog) -> None:
    """Write a :class:`RunLog` (``(T,)`` times, ``(T, 7)`` poses, ...) in the layout :func:`load_run` reads to ``path`` (an ``.npz`` at exactly that name),
    atomically (:func:`m4jax._atomic.atomic_path`)."""
    arrays = dict(times=run.times, poses=run.poses, modes=np.asarray(run.modes, dtype=str), **run.per_frame)
    if run.status:
        arrays["status"] = np.asarray(run.status)
    if run.cloud_points is not None:
        arrays.update(cloud_points=run.cloud_points, cloud_frame=run.cloud_frame)
    if run.map is not None:
        arrays.update(height=run.map.height, resolution=np.float64(run.map.grid.resolution), origin=np.asarray(run.map.grid.origin))
        if run.map.variance is not None:
            arrays["variance"] = run.map.variance
        for k in ("start", "goal"):
            if getattr(run.map, k) is not None:
                arrays[k] = np.asarray(getattr(run.map, k))
    if run.plan is not None:
        arrays.update(plan_waypoints=run.plan.waypoints, plan_modes=np.asarray(run.plan.modes, dtype=str))
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)

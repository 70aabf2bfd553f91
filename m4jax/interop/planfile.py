"""The plan file: one ``.npz`` (no pickle) that ``m4jax plan --save`` writes and ``m4jax view --plan`` reads.

Layout (``format_version`` 1)::

    format          str  ()        "m4jax-plan"
    format_version  int  ()        1
    frame_id        str  ()        frame of every coordinate (default "map")
    resolution      float ()       metres per cell;  origin float (2,): world (x, y) of the corner of cell (0, 0)
    height          float32 (H, W) terrain heights, rows = y, cols = x (m4jax.grid); valid bool (H, W) optional
    start, goal     float (2,)     world (x, y)
    waypoints       float (N, 3)   world x, y, z of every waypoint
    modes           str  (N,)      mode name per waypoint (fixed-width unicode)
    segment         int32 (N,)     index of the segment each waypoint belongs to (0, 0, 1, 1, 1, ...)
    times_s         float (N,)     time from the start at which the plan reaches each waypoint
    wp_<name>       (N, ...)       further per-waypoint arrays (e.g. wp_headings_rad), kept by readers as they are
    energy_J, time_s, length_m  float ();  reachable  bool ();  mode_names str (M,)
    extra layers    any other array (the planner's traversability, move, switch, value, ...), ignored by the viewer

Older files still read: the viewer's (``waypoints`` and ``modes`` without a ``format`` key) and ``plan --save``'s
(``elevation``, ``path``, ``path_modes`` indexing ``mode_names``), with frame "map" and NaN times.
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path
from m4jax.grid import GridSpec

FORMAT, VERSION = "m4jax-plan", 1
WAYPOINT_PREFIX = "wp_"
"""Keys of further per-waypoint arrays."""


@dataclasses.dataclass(frozen=True)
class PlanFile:
    """A plan file's contents."""

    height: np.ndarray
    """``(H, W)`` float32 terrain, m."""
    grid: GridSpec
    frame_id: str
    start: tuple[float, float]
    goal: tuple[float, float]
    waypoints: np.ndarray
    """``(N, 3)`` float64 world x, y, z, m."""
    modes: tuple[str, ...]
    segment: np.ndarray
    """``(N,)`` int32 segment index per waypoint."""
    times_s: np.ndarray
    """``(N,)`` seconds from the start (NaN where the file has no timing)."""
    energy_J: float = float("nan")
    time_s: float = float("nan")
    length_m: float = float("nan")
    reachable: bool = True
    per_waypoint: dict = dataclasses.field(default_factory=dict)
    """``{"wp_<name>": (N, ...)}`` further per-waypoint arrays."""
    valid: np.ndarray | None = None
    """``(H, W)`` bool known cells, where the file says."""
    extras: dict = dataclasses.field(default_factory=dict)
    """Every other array of the file."""


def _segments_index(modes) -> np.ndarray:
    seg = np.zeros(len(modes), np.int32)
    for i in range(1, len(modes)):
        seg[i] = seg[i - 1] + (modes[i] != modes[i - 1])
    return seg


def write(path: str | os.PathLike, *, height, grid: GridSpec, start, goal, waypoints, modes, frame_id: str = "map",
          segment=None, times_s=None, energy_J: float = float("nan"), time_s: float = float("nan"),
          length_m: float = float("nan"), reachable: bool = True, per_waypoint: dict | None = None, valid=None,
          extras: dict | None = None, compress: bool = True) -> Path:
    """Write a plan file (layout above) to ``path``, an ``.npz`` at exactly that name, atomically."""
    w = np.asarray(waypoints, np.float64).reshape(-1, 3)
    n = len(w)
    modes = np.asarray([str(m) for m in modes], dtype=str).reshape(-1)
    if len(modes) != n:
        raise ValueError(f"{n} waypoints but {len(modes)} modes; need one mode per waypoint")
    seg = _segments_index(list(modes)) if segment is None else np.asarray(segment, np.int32).reshape(-1)
    times = np.full(n, np.nan) if times_s is None else np.asarray(times_s, np.float64).reshape(-1)
    if len(seg) != n or len(times) != n:
        raise ValueError(f"segment ({len(seg)}) and times_s ({len(times)}) need one value per waypoint ({n})")
    arrays = dict(format=np.asarray(FORMAT), format_version=np.int64(VERSION), frame_id=np.asarray(frame_id),
                  resolution=np.float64(grid.resolution), origin=np.asarray(grid.origin, np.float64),
                  height=np.asarray(height, np.float32), start=np.asarray(start, np.float64),
                  goal=np.asarray(goal, np.float64), waypoints=w, modes=modes, segment=seg, times_s=times,
                  energy_J=np.float64(energy_J), time_s=np.float64(time_s), length_m=np.float64(length_m),
                  reachable=np.bool_(reachable), mode_names=np.asarray(sorted(set(modes.tolist())), dtype=str))
    if valid is not None:
        arrays["valid"] = np.asarray(valid, bool)
    for k, v in (per_waypoint or {}).items():
        key = k if k.startswith(WAYPOINT_PREFIX) else WAYPOINT_PREFIX + k
        v = np.asarray(v)
        if len(v) != n:
            raise ValueError(f"per-waypoint array {key!r} has {len(v)} rows for {n} waypoints")
        arrays[key] = v
    for k, v in (extras or {}).items():
        if k in arrays:
            raise ValueError(f"extra array {k!r} would replace a plan-file key")
        arrays[k] = np.asarray(v)
    if arrays["height"].shape != grid.shape:
        raise ValueError(f"height has shape {arrays['height'].shape}, the grid {grid.shape}")
    with atomic_path(path, suffix=".npz") as tmp:
        (np.savez_compressed if compress else np.savez)(tmp, **arrays)
    return Path(path)


def read_npz(path: Path, what: str = "plan file") -> dict:
    """Every array of the ``.npz`` at ``path`` (no pickle), or ``FileNotFoundError`` / ``ValueError`` naming the
    file and ``what`` it should have been."""
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} does not exist (or is not a file)")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not a {what} (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as err:
        if "pickle" in str(err):
            raise ValueError(f"{path}: holds Python objects (pickle); only plain arrays are loaded") from None
        raise ValueError(f"{path}: not a readable .npz file ({err})") from None
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise ValueError(f"{path}: not a readable .npz file ({err})") from None


def _str(d: dict, key: str, default: str) -> str:
    v = d.get(key)
    if v is None:
        return default
    v = np.asarray(v)
    if v.dtype.kind != "U" or v.shape != ():
        raise ValueError(f"{key} must be one string, got {v.dtype} {v.shape}")
    return str(v)


def read(path: str | os.PathLike) -> PlanFile:
    """Read a plan file; a ValueError names the file and what is wrong (missing key, shapes that disagree, NaN)."""
    path = Path(path)
    d = read_npz(path)
    try:
        return _parse(d, path)
    except (TypeError, OverflowError) as err:
        raise ValueError(f"{path}: an array has the wrong type ({err})") from None


def _parse(d: dict, path: Path) -> PlanFile:
    if "waypoints" not in d and {"path", "path_modes", "mode_names"} <= set(d):  # m4jax plan --save before version 1
        names = np.asarray(d["mode_names"]).reshape(-1)
        idx = np.asarray(d["path_modes"]).reshape(-1)
        if idx.dtype.kind not in "iu" or (len(idx) and (idx.min() < 0 or idx.max() >= len(names))):
            raise ValueError(f"{path}: path_modes must index mode_names")
        d = {**d, "waypoints": d["path"], "modes": names[idx]}
        if "resolution" not in d:
            raise ValueError(f"{path}: an older `m4jax plan --save` file, which stores no resolution or origin; "
                             "run `m4jax plan ... --save` again to write the current plan file")
    for key in ("waypoints", "modes", "resolution"):
        if key not in d:
            raise ValueError(f"{path}: not a plan file (no {key!r}); it holds {sorted(d)}")
    fmt = _str(d, "format", FORMAT)
    if fmt != FORMAT:
        raise ValueError(f"{path}: format is {fmt!r}, not {FORMAT!r}")
    version = int(d.get("format_version", VERSION))
    if version > VERSION:
        raise ValueError(f"{path}: plan-file version {version} is newer than this m4jax reads ({VERSION}); upgrade m4jax")
    hkey = "height" if "height" in d else "elevation" if "elevation" in d else None
    if hkey is None:
        raise ValueError(f"{path}: no 'height' array (the terrain under the plan)")
    height = np.asarray(d[hkey])
    if height.ndim != 2 or height.dtype.kind not in "biuf":
        raise ValueError(f"{path}: {hkey} must be a numeric (H, W) array, got {height.dtype} {height.shape}")
    origin = np.asarray(d.get("origin", (0.0, 0.0)), np.float64).reshape(-1)
    res = np.asarray(d["resolution"], np.float64)
    if res.shape != () or origin.shape != (2,) or not np.isfinite(origin).all():
        raise ValueError(f"{path}: resolution must be a scalar and origin a finite (x, y) pair")
    grid = GridSpec(float(res), height.shape, (float(origin[0]), float(origin[1])))
    height = grid.check_layer(height, f"{path}: {hkey}")
    w = np.asarray(d["waypoints"], np.float64)
    if w.ndim != 2 or w.shape[1] != 3 or not np.isfinite(w).all():
        raise ValueError(f"{path}: waypoints must be a finite (N, 3) array, got shape {w.shape}")
    n = len(w)
    modes = np.asarray(d["modes"]).reshape(-1)
    if modes.dtype.kind != "U" or len(modes) != n:
        raise ValueError(f"{path}: modes must be {n} mode names (str), got {modes.dtype} {modes.shape}")
    seg = np.asarray(d["segment"]).reshape(-1) if "segment" in d else _segments_index(list(modes))
    if len(seg) != n or seg.dtype.kind not in "iu" or (n and (np.diff(seg) < 0).any()):
        raise ValueError(f"{path}: segment must hold one non-decreasing integer per waypoint")
    times = np.asarray(d.get("times_s", np.full(n, np.nan)), np.float64).reshape(-1)
    if len(times) != n:
        raise ValueError(f"{path}: times_s has {len(times)} values for {n} waypoints")
    fin = np.isfinite(times)
    if fin.any() and (np.diff(times[fin]) < 0).any():
        raise ValueError(f"{path}: times_s must be non-decreasing along the path")
    per_wp = {k: v for k, v in d.items() if k.startswith(WAYPOINT_PREFIX)}
    for k, v in per_wp.items():
        if len(v) != n:
            raise ValueError(f"{path}: per-waypoint array {k!r} has {len(v)} rows for {n} waypoints")

    def xy(key):
        if key not in d:
            return tuple(w[0 if key == "start" else -1, :2]) if n else grid.center
        a = np.asarray(d[key], np.float64).reshape(-1)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"{path}: {key} must be a finite (x, y) pair")
        return float(a[0]), float(a[1])

    valid = None
    if "valid" in d:
        valid = np.asarray(d["valid"], bool)
        if valid.shape != grid.shape:
            raise ValueError(f"{path}: valid has shape {valid.shape}, the map {grid.shape}")
    known = {"format", "format_version", "frame_id", "resolution", "origin", "height", "start", "goal", "waypoints",
             "modes", "segment", "times_s", "energy_J", "time_s", "length_m", "reachable", "mode_names", "valid"}
    extras = {k: v for k, v in d.items() if k not in known and k not in per_wp}
    num = {k: float(d[k]) if k in d else float("nan") for k in ("energy_J", "time_s", "length_m")}
    return PlanFile(height, grid, _str(d, "frame_id", "map"), xy("start"), xy("goal"), w,
                    tuple(str(m) for m in modes), seg.astype(np.int32), times, **num,
                    reachable=bool(d.get("reachable", True)), per_waypoint=per_wp, valid=valid, extras=extras)

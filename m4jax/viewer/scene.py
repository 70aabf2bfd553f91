"""What the viewer draws, as pure functions over numpy arrays (no server, no browser needed to test them).

* :func:`terrain_mesh` — one vertex per cell centre at the terrain height, two triangles per quad of
  neighbouring centres. Rows are y, columns are x (see :mod:`m4jax.grid`).
* :func:`layer_colors` — a layer (H, W) -> uint8 RGB per cell with a colormap; non-finite cells
  (``inf`` = forbidden / unreachable) get :data:`FORBIDDEN_RGB`.
* :func:`path_segments` / :func:`switch_markers` — a plan's ``segments`` as line segments grouped by
  mode, and the points where the robot morphs.
* :func:`ray_heightmap` — where a click ray (from ``scene.on_click``) first hits the drawn mesh.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from m4jax.grid import GridSpec

FORBIDDEN_RGB = (70, 70, 70)
"""Colour of cells whose layer value is not finite (forbidden in that mode, or unreachable)."""

MODE_RGB: dict[str, tuple[int, int, int]] = {
    "drive": (40, 200, 60),
    "fly": (30, 120, 255),
    "crouch": (240, 140, 20),
    "roll": (40, 200, 60),
    "crawl": (160, 220, 40),
    "balance": (220, 160, 30),
}
"""Path colour per mode; modes not listed get a colour from :func:`mode_color`'s fallback palette."""

SWITCH_RGB = (255, 200, 0)
"""Colour of switch markers and of the in-place connector drawn between two segments."""

_FALLBACK = ((230, 60, 200), (0, 200, 200), (200, 90, 40), (150, 150, 255))

# Colormap per layer family: the part of a layer name before "/" ("cost/drive" -> "cost").
LAYER_CMAPS = {"elevation": "viridis", "variance": "magma", "observed": "gray", "traversability": "RdYlGn", "cost": "inferno", "value": "plasma"}


def mode_color(mode: str) -> tuple[int, int, int]:
    """``(3,)`` RGB tuple (0-255) for a mode name (stable across calls)."""
    if mode in MODE_RGB:
        return MODE_RGB[mode]
    return _FALLBACK[sum(map(ord, mode)) % len(_FALLBACK)]


def terrain_mesh(height: np.ndarray, grid: GridSpec, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of a height map: vertices at cell centres, heights as z.

    Args:
        height: ``(H, W)`` heights in metres.
        grid: where the array sits in the world.
        stride: keep every ``stride``-th row and column (for very large maps).

    Returns:
        ``vertices (h*w, 3)`` float32 in world metres, vertex ``k = i*w + j`` for sample row ``i``, column
        ``j`` (cell ``(i*stride, j*stride)``); ``faces (2*(h-1)*(w-1), 3)`` uint32, counter-clockwise seen
        from +z, split along the (i, j)-(i+1, j+1) diagonal.
    """
    height = grid.check_layer(height, "height")
    rows = np.arange(0, grid.shape[0], stride)
    cols = np.arange(0, grid.shape[1], stride)
    if len(rows) < 2 or len(cols) < 2:
        raise ValueError(f"terrain mesh needs at least 2x2 samples, got {len(rows)}x{len(cols)} (shape {grid.shape}, stride {stride})")
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    xy = grid.cell_to_world(np.stack([rr, cc], -1))
    vertices = np.concatenate([xy, height[rr, cc][..., None]], -1).reshape(-1, 3).astype(np.float32)
    h, w = rr.shape
    k = np.arange(h * w).reshape(h, w)
    a, b, c, d = k[:-1, :-1], k[:-1, 1:], k[1:, :-1], k[1:, 1:]  # a=(i,j) b=(i,j+1) c=(i+1,j) d=(i+1,j+1)
    # +x is along j, +y along i, so (a, b, d) and (a, d, c) wind counter-clockwise seen from above.
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return vertices, faces.astype(np.uint32)


def mesh_stride(shape: tuple[int, int], max_vertices: int = 400_000) -> int:
    """Smallest stride that keeps the mesh of an ``(H, W)`` ``shape`` under ``max_vertices`` (the browser copes; GLB stays small)."""
    stride = 1
    while ((shape[0] + stride - 1) // stride) * ((shape[1] + stride - 1) // stride) > max_vertices:
        stride += 1
    return stride


@dataclasses.dataclass(frozen=True)
class LayerColors:
    """A coloured layer and the value range its colormap spans."""

    rgb: np.ndarray
    """``(H, W, 3)`` uint8."""
    vmin: float
    vmax: float
    forbidden: int
    """Number of non-finite cells (drawn in :data:`FORBIDDEN_RGB`)."""
    cmap: str


def layer_colors(values: np.ndarray, name: str = "elevation", vmin: float | None = None, vmax: float | None = None) -> LayerColors:
    """Colour an ``(H, W)`` layer (RGB per cell). The range defaults to the 1st-99th percentile of the finite values (so one tall
    wall or a huge value-to-go does not wash out the rest); values are clipped to it."""
    import matplotlib

    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"layer {name!r} must be 2-D (H, W), got shape {values.shape}")
    finite = np.isfinite(values)
    good = values[finite]
    if vmin is None:
        vmin = float(np.percentile(good, 1)) if good.size else 0.0
    if vmax is None:
        vmax = float(np.percentile(good, 99)) if good.size else 1.0
    if name.split("/")[0] in ("traversability", "observed"):
        vmin, vmax = 0.0, 1.0
    span = vmax - vmin if vmax > vmin else 1.0
    t = np.clip((np.where(finite, values, vmin) - vmin) / span, 0.0, 1.0)
    cmap_name = LAYER_CMAPS.get(name.split("/")[0], "viridis")
    rgb = (matplotlib.colormaps[cmap_name](t)[..., :3] * 255.0 + 0.5).astype(np.uint8)
    rgb[~finite] = FORBIDDEN_RGB
    return LayerColors(rgb, float(vmin), float(vmax), int((~finite).sum()), cmap_name)


def _items(segments):
    """``(mode, waypoints)`` pairs from a plan's segments: 2-tuples or objects with ``.mode``/``.waypoints``."""
    for seg in segments:
        if hasattr(seg, "mode") and hasattr(seg, "waypoints"):
            yield str(seg.mode), seg.waypoints
        else:
            mode, wps = seg
            yield str(mode), wps


def path_segments(segments, lift_m: float = 0.05) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """A plan's ``segments`` (``(mode, waypoints (k, 3))`` pairs or objects with those attributes) as line
    segments per mode.

    Returns:
        ``per_mode``: mode -> ``(n, 2, 3)`` float32 start/end points, lifted ``lift_m`` so the line sits
        above the mesh; ``connectors``: ``(c, 2, 3)`` joins from the last waypoint of one segment to the
        first of the next where they differ (an in-place morph that changes altitude).
    """
    per_mode: dict[str, list[np.ndarray]] = {}
    connectors = []
    lift = np.array([0.0, 0.0, lift_m])
    prev_end = None
    for mode, wps in _items(segments):
        wps = np.asarray(wps, dtype=np.float64).reshape(-1, 3) + lift
        if len(wps) >= 2:
            per_mode.setdefault(mode, []).append(np.stack([wps[:-1], wps[1:]], 1))
        if prev_end is not None and len(wps) and not np.allclose(prev_end, wps[0]):
            connectors.append(np.stack([prev_end, wps[0]]))
        if len(wps):
            prev_end = wps[-1]
    out = {m: np.concatenate(v).astype(np.float32) for m, v in per_mode.items()}
    conn = np.asarray(connectors, dtype=np.float32).reshape(-1, 2, 3)
    return out, conn


def switch_markers(segments, lift_m: float = 0.05) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """Where the robot morphs: the first waypoint of every segment whose mode differs from the one before.

    Returns ``points (s, 3)`` float32 and the ``(from_mode, to_mode)`` of each.
    """
    points, kinds = [], []
    prev = None
    for mode, wps in _items(segments):
        wps = np.asarray(wps, dtype=np.float64).reshape(-1, 3)
        if prev is not None and mode != prev and len(wps):
            points.append(wps[0] + [0.0, 0.0, lift_m])
            kinds.append((prev, mode))
        prev = mode
    return np.asarray(points, dtype=np.float32).reshape(-1, 3), kinds


def segments_from_waypoints(waypoints: np.ndarray, modes) -> list[tuple[str, np.ndarray]]:
    """Split ``(K, 3)`` waypoints with a mode per waypoint into maximal same-mode runs ``[(mode, (k, 3)), ...]`` (the plan's ``segments``
    layout). Consecutive runs do not share a waypoint; :func:`path_segments` draws the join."""
    waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
    modes = [str(m) for m in modes]
    if len(modes) != len(waypoints):
        raise ValueError(f"{len(waypoints)} waypoints but {len(modes)} modes; need one mode per waypoint")
    out, start = [], 0
    for i in range(1, len(modes) + 1):
        if i == len(modes) or modes[i] != modes[start]:
            out.append((modes[start], waypoints[start:i]))
            start = i
    return out


def _surface_z(height: np.ndarray, grid: GridSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height of the triangulated surface of :func:`terrain_mesh` (stride 1) at world x, y (clamped to
    the span of cell centres)."""
    h, w = height.shape
    fc = np.clip((x - grid.origin[0]) / grid.resolution - 0.5, 0.0, w - 1.0)
    fr = np.clip((y - grid.origin[1]) / grid.resolution - 0.5, 0.0, h - 1.0)
    c0 = np.minimum(np.floor(fc).astype(np.int64), w - 2)
    r0 = np.minimum(np.floor(fr).astype(np.int64), h - 2)
    u, v = fc - c0, fr - r0  # u along x (cols), v along y (rows), both in [0, 1]
    za, zb = height[r0, c0], height[r0, c0 + 1]
    zc, zd = height[r0 + 1, c0], height[r0 + 1, c0 + 1]
    # Triangle (a, b, d) where u >= v, else (a, d, c): linear interpolation on each.
    lower = za + u * (zb - za) + v * (zd - zb)
    upper = za + v * (zc - za) + u * (zd - zc)
    return np.where(u >= v, lower, upper)


def ray_heightmap(origin, direction, height: np.ndarray, grid: GridSpec, step_frac: float = 0.25) -> np.ndarray | None:
    """First point ``(3,)`` where a ray (``origin``, ``direction``: ``(3,)``) hits the surface of ``height (H, W)``
    drawn by :func:`terrain_mesh`, or ``None``.

    viser's ``scene.on_click`` gives a ray, not a hit point, so this marches along the ray through the box spanned
    by the cell centres and the height range, in steps of ``step_frac`` cells, and bisect the first sign
    change of ``ray_z - surface_z``. Features thinner than a step along the ray can be missed.

    Returns world ``(x, y, z)`` as a float64 array, or ``None`` if the ray misses the map.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    if not (np.isfinite(o).all() and np.isfinite(d).all()) or np.linalg.norm(d) == 0:
        return None
    d = d / np.linalg.norm(d)
    height = np.asarray(height, dtype=np.float64)
    res = grid.resolution
    lo = np.array([grid.origin[0] + 0.5 * res, grid.origin[1] + 0.5 * res, np.min(height) - 1e-6])
    hi = np.array([grid.origin[0] + (grid.shape[1] - 0.5) * res, grid.origin[1] + (grid.shape[0] - 0.5) * res, np.max(height) + 1e-6])
    # Slab test: the ray's parameter interval inside the box.
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    if ((d == 0) & ((o < lo) | (o > hi))).any():  # parallel to a slab and outside it
        return None
    t1, t2 = np.where(d == 0, -np.inf, t1), np.where(d == 0, np.inf, t2)
    t_in = max(float(np.max(np.minimum(t1, t2))), 0.0)
    t_out = float(np.min(np.maximum(t1, t2)))
    if not t_in <= t_out:
        return None
    n = int(np.ceil((t_out - t_in) / (step_frac * res))) + 2
    t = np.linspace(t_in, t_out, n)
    p = o + t[:, None] * d
    f = p[:, 2] - _surface_z(height, grid, p[:, 0], p[:, 1])
    below = np.nonzero(f <= 0.0)[0]
    if below.size == 0:
        return None
    k = int(below[0])
    if k == 0:
        return p[0]
    a, b = t[k - 1], t[k]
    for _ in range(40):
        m = 0.5 * (a + b)
        q = o + m * d
        if q[2] - _surface_z(height, grid, q[0:1], q[1:2])[0] <= 0.0:
            b = m
        else:
            a = m
    return o + b * d

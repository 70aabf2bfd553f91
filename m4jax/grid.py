"""Grid specification: the one place that maps world metres to array cells.

Axis convention (used everywhere in m4jax):

* World frame: x forward/east, y left/north, z up; metres.
* A 2-D layer is an array ``layer[row, col]`` of shape ``(H, W)``: **axis 0 is y (row), axis 1 is x (col)**.
  Row 0 is the smallest y. ``origin`` is the world (x, y) of the *corner* of cell (0, 0), so the centre of
  cell (row, col) is ``(origin_x + (col + 0.5) * res, origin_y + (row + 0.5) * res)``.

A layer's value between cells is :func:`bilinear`'s: bilinear between cell centres, clamped to the edge cells.
"""

from __future__ import annotations

import dataclasses

import numpy as np

MIN_RESOLUTION_M = 1e-4
MAX_RESOLUTION_M = 1e4
"""Cell sizes accepted, metres: 0.1 mm up to 10 km (a coarse DEM); outside that, float32 metres lose meaning."""
MAX_ABS_HEIGHT_M = 1e4
"""Heights accepted, metres: ``|h| <= 1e4`` (10 km: Everest and the Mariana trench fit). float32 keeps ~1 mm
there; beyond it a single cell's height (1e10) swamps every sum and difference it enters. Only differences of
height matter to the planner and the nets: offsetting a whole map leaves every answer unchanged."""


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """A regular 2-D grid in the world's x-y plane. Hashable, so it can be a static jit argument."""

    resolution: float
    """Cell edge length in metres."""
    shape: tuple[int, int]
    """``(H, W)``: number of rows (along y) and columns (along x)."""
    origin: tuple[float, float] = (0.0, 0.0)
    """World ``(x, y)`` of the outer corner of cell (0, 0), metres."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.resolution) and MIN_RESOLUTION_M <= self.resolution <= MAX_RESOLUTION_M):
            raise ValueError(f"GridSpec.resolution must be a finite number of metres in [{MIN_RESOLUTION_M:g}, "
                             f"{MAX_RESOLUTION_M:g}], got {self.resolution!r}")
        if len(self.shape) != 2 or min(self.shape) < 1:
            raise ValueError(f"GridSpec.shape must be (H, W) with H, W >= 1, got {self.shape!r}")
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "resolution", float(self.resolution))

    @classmethod
    def centered(cls, resolution: float, shape: tuple[int, int], center: tuple[float, float] = (0.0, 0.0)) -> GridSpec:
        """A grid whose centre sits at world ``center``."""
        h, w = shape
        return cls(resolution, (h, w), (center[0] - w * resolution / 2, center[1] - h * resolution / 2))

    @property
    def size(self) -> tuple[float, float]:
        """World extent ``(size_x, size_y)`` in metres."""
        return (self.shape[1] * self.resolution, self.shape[0] * self.resolution)

    @property
    def center(self) -> tuple[float, float]:
        """World ``(x, y)`` of the grid's centre, metres."""
        return (self.origin[0] + self.size[0] / 2, self.origin[1] + self.size[1] / 2)

    def world_to_cell(self, xy):
        """World ``(..., 2)`` x-y -> integer ``(..., 2)`` (row, col). No bounds check; see :meth:`contains`."""
        xy = np.asarray(xy, dtype=np.float64)
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def cell_to_world(self, rc):
        """Integer or fractional ``(..., 2)`` (row, col) -> world ``(..., 2)`` x-y of the cell centre."""
        rc = np.asarray(rc, dtype=np.float64)
        x = self.origin[0] + (rc[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (rc[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def contains(self, xy) -> np.ndarray:
        """Whether world x-y points fall inside the grid."""
        rc = self.world_to_cell(xy)
        return (rc[..., 0] >= 0) & (rc[..., 0] < self.shape[0]) & (rc[..., 1] >= 0) & (rc[..., 1] < self.shape[1])

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)`` arrays of shape ``(H, W)`` with the world coordinates of every cell centre."""
        xs = self.origin[0] + (np.arange(self.shape[1]) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(self.shape[0]) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)

    def check_layer(self, layer, name: str = "layer", limit: float = MAX_ABS_HEIGHT_M) -> np.ndarray:
        """Validate a user-supplied ``(H, W)`` layer: right shape, finite, ``|value| <= limit`` (default
        :data:`MAX_ABS_HEIGHT_M`). Returns it as float32."""
        arr = np.asarray(layer)
        if arr.shape != self.shape:
            raise ValueError(f"{name} has shape {arr.shape}, expected {self.shape} (rows=y, cols=x) for this grid")
        out = finite_float32(arr, name, "fill holes first, e.g. m4jax.mapping post-processing or np.nan_to_num")
        big = np.abs(out) > limit
        if big.any():
            first = ", ".join(f"{k} {i}" for k, i in zip(("row", "col"), np.argwhere(big)[0]))
            raise ValueError(f"{name} has {int(big.sum())} value(s) beyond +-{limit:g} m (first at {first}: "
                             f"{float(out[big][0]):g}); heights accepted are finite with |h| <= {limit:g} m")
        return out


def finite_float32(arr, what: str, hint: str) -> np.ndarray:
    """``arr`` as float32, or a ValueError naming ``what``, how many values are NaN/inf (or overflow float32),
    where the first one is, and ``hint``."""
    out = np.asarray(arr).astype(np.float32)
    bad = ~np.isfinite(out)
    if bad.any():
        first = ", ".join(f"{k} {i}" for k, i in zip(("row", "col"), np.argwhere(bad)[0]))
        raise ValueError(f"{what} has {int(bad.sum())} non-finite value(s) (NaN/inf or too large for float32; "
                         f"first at {first}); {hint}")
    return out


def bilinear(layer, origin, resolution: float, x, y, *, outside=None, xp=np):
    """Sample a cell-centred ``(H, W)`` layer at world points: bilinear between cell centres.

    Edge rule: coordinates are clamped to the centres of the edge cells, so the half cell between the last centre
    and the map's edge, and anything beyond it, reads the edge value. With ``outside`` given, points beyond the
    map's outer edge (more than half a cell past the edge cells' centres) read ``outside`` instead.

    Along a grid edge between two cell centres the result is the straight line between their values.

    Args:
        layer: ``(H, W)`` values, rows along y. The arithmetic runs in its dtype (pass float64 for float64 results);
            the fractional weights are computed from the coordinates and rounded to that dtype.
        origin: world ``(x, y)`` of the outer corner of cell (0, 0) (:attr:`GridSpec.origin`).
        resolution: cell edge length, m.
        x, y: world coordinates, any matching shape ``S``.
        outside: value beyond the map's edge; None clamps there too.
        xp: the array namespace (``numpy`` or ``jax.numpy``; with ``jax.numpy`` this traces under jit).

    Returns:
        values of shape ``S``, dtype of ``layer``.
    """
    h, w = layer.shape
    fx = (x - origin[0]) / resolution - 0.5  # fractional column
    fy = (y - origin[1]) / resolution - 0.5  # fractional row
    cx = xp.clip(fx, 0, w - 1)
    cy = xp.clip(fy, 0, h - 1)
    x0 = xp.minimum(xp.floor(cx).astype(xp.int32), max(w - 2, 0))
    y0 = xp.minimum(xp.floor(cy).astype(xp.int32), max(h - 2, 0))
    x1, y1 = xp.minimum(x0 + 1, w - 1), xp.minimum(y0 + 1, h - 1)
    dt = layer.dtype
    tx, ty = cx - x0, cy - y0
    ux, uy = xp.asarray(1 - tx, dtype=dt), xp.asarray(1 - ty, dtype=dt)
    tx, ty = xp.asarray(tx, dtype=dt), xp.asarray(ty, dtype=dt)
    top = layer[y0, x0] * ux + layer[y0, x1] * tx
    bot = layer[y1, x0] * ux + layer[y1, x1] * tx
    z = top * uy + bot * ty
    if outside is not None:
        inside = (fx >= -0.5) & (fx <= w - 0.5) & (fy >= -0.5) & (fy <= h - 0.5)
        z = xp.where(inside, z, xp.asarray(outside, dtype=dt))
    return z

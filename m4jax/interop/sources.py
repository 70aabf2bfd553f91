"""Height maps from the robotics world's files: a GridMap in a bag, or a georeferenced raster DEM.

:func:`load_terrain` picks the reader by the path: a rosbag2 folder (``metadata.yaml``), a ``.mcap`` / ``.db3`` in
one, or a ROS 1 ``.bag`` -> :func:`m4jax.interop.gridmap.read_bag`; ``.tif`` / ``.tiff`` / ``.vrt`` / ``.asc`` /
``.img`` -> :func:`m4jax.interop.raster.read_dem`. Any other path is not one of these (``None``).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from m4jax.grid import GridSpec

RASTER_SUFFIXES = (".tif", ".tiff", ".vrt", ".asc", ".img")
BAG_SUFFIXES = (".mcap", ".db3", ".bag")


@dataclasses.dataclass(frozen=True)
class Terrain:
    """Heights with the cells that are known and the frame they are in."""

    height: np.ndarray
    """``(H, W)`` float32, m; unknown cells read the lowest known height."""
    valid: np.ndarray
    """``(H, W)`` bool known cells."""
    grid: GridSpec
    frame_id: str


def is_bag(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a bag (folder with ``metadata.yaml``, or a bag file by its suffix)."""
    p = Path(path)
    return (p.is_dir() and (p / "metadata.yaml").exists()) or p.suffix.lower() in BAG_SUFFIXES


def load_terrain(path: str | os.PathLike, layer: str = "elevation", topic: str | None = None,
                 at_s: float | None = None) -> Terrain | None:
    """The terrain of a GridMap bag or a raster DEM (``None`` for any other kind of file)."""
    from m4jax.interop import gridmap, raster

    p = Path(path)
    if is_bag(p):
        data = gridmap.read_bag(p, topic, at_s)
        height, valid = gridmap.elevation_layer(data, layer)
        return Terrain(height, valid, data.grid, data.frame_id or "map")
    if p.suffix.lower() in RASTER_SUFFIXES:
        dem = raster.read_dem(p)
        return Terrain(dem.height, dem.valid, dem.grid, "map")
    return None

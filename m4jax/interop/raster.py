"""Raster DEMs (GeoTIFF and any format GDAL reads) with their georeference, through ``rasterio``.

A DEM becomes an m4jax layer ``height[row = y, col = x]`` with row 0 the *southern* (smallest y) row, so a
north-up raster (row 0 at the top) is flipped on read and on write. The grid's origin is the raster's
south-west corner in the raster's CRS, which must be projected in metres (e.g. a UTM zone): a raster with no CRS,
a geographic CRS (degrees), rotated or sheared pixels, or non-square pixels is an error that says what to do.
Nodata cells (and NaN) are unknown: :attr:`Dem.valid` is False there and the height reads the lowest known one.
Needs the optional ``geo`` extra (``pip install 'm4jax[geo]'``).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from m4jax.grid import GridSpec


@dataclasses.dataclass(frozen=True)
class Dem:
    """A georeferenced elevation raster on an m4jax grid."""

    height: np.ndarray
    """``(H, W)`` float32 metres, rows along +y (north); unknown cells read the lowest known height."""
    valid: np.ndarray
    """``(H, W)`` bool: cells with data."""
    grid: GridSpec
    """Cells in the raster's CRS: origin = south-west corner, metres."""
    crs: str
    """The CRS as WKT."""


def _rasterio():
    try:
        import rasterio
    except ModuleNotFoundError:
        raise ValueError("reading rasters needs the optional 'geo' extra: pip install 'm4jax[geo]'") from None
    return rasterio


def read_dem(path: str | os.PathLike, band: int = 1) -> Dem:
    """Band ``band`` of a raster file as a :class:`Dem`; errors name the file and the problem."""
    rasterio = _rasterio()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such raster: {path}")
    try:
        ds = rasterio.open(path)
    except rasterio.errors.RasterioIOError as err:
        raise ValueError(f"{path}: not a readable raster ({err})") from None
    with ds:
        if ds.crs is None:
            raise ValueError(f"{path}: the raster has no CRS (no georeference); assign one, e.g. gdal_edit.py -a_srs "
                             "EPSG:32632 FILE, or load it as a plain height map with a resolution")
        if ds.crs.is_geographic:
            raise ValueError(f"{path}: the raster's CRS ({ds.crs.to_string()}) is geographic (degrees); reproject it to "
                             "a metric CRS first, e.g. gdalwarp -t_srs EPSG:32632 IN OUT")
        unit = (ds.crs.linear_units or "").lower()
        if unit not in ("metre", "meter", "m", "metres", "meters"):
            raise ValueError(f"{path}: the CRS's linear unit is {ds.crs.linear_units!r}; m4jax needs metres")
        if not 1 <= band <= ds.count:
            raise ValueError(f"{path}: no band {band}; the raster has {ds.count}")
        t = ds.transform
        if t.b != 0 or t.d != 0:
            raise ValueError(f"{path}: the raster is rotated or sheared (transform {tuple(t)[:6]}); warp it north-up")
        if not np.isclose(abs(t.a), abs(t.e), rtol=1e-9):
            raise ValueError(f"{path}: pixels are {abs(t.a):g} x {abs(t.e):g} m; m4jax needs square cells, e.g. "
                             f"gdalwarp -tr {abs(t.a):g} {abs(t.a):g} IN OUT")
        z = ds.read(band, masked=True).astype(np.float64)
        crs = ds.crs.to_wkt()
    data = np.ma.filled(z, np.nan)
    valid = np.isfinite(data)
    if not valid.any():
        raise ValueError(f"{path}: band {band} holds no data (every cell is nodata or NaN)")
    h, w = data.shape
    res = abs(t.a)
    left = t.c if t.a > 0 else t.c - w * res
    bottom = t.f + h * t.e if t.e < 0 else t.f
    if t.e < 0:  # north-up: row 0 is the top
        data, valid = data[::-1], valid[::-1]
    if t.a < 0:
        data, valid = data[:, ::-1], valid[:, ::-1]
    height = np.where(valid, data, data[valid].min()).astype(np.float32)
    return Dem(np.ascontiguousarray(height), np.ascontiguousarray(valid), GridSpec(res, (h, w), (left, bottom)), crs)


def write_dem(path: str | os.PathLike, height, grid: GridSpec, crs: str, valid=None, nodata: float = -9999.0) -> Path:
    """Write an ``(H, W)`` height layer as a north-up float32 GeoTIFF in ``crs`` (WKT or ``"EPSG:n"``), atomically;
    cells where ``valid`` is False get ``nodata``."""
    rasterio = _rasterio()
    from affine import Affine

    from m4jax._atomic import atomic_path

    z = np.asarray(height, np.float32)
    if z.shape != grid.shape:
        raise ValueError(f"height has shape {z.shape}, the grid {grid.shape}")
    if valid is not None:
        z = np.where(np.asarray(valid, bool), z, np.float32(nodata))
    top = grid.origin[1] + grid.size[1]
    transform = Affine(grid.resolution, 0.0, grid.origin[0], 0.0, -grid.resolution, top)  # north-up
    path = Path(path)
    with atomic_path(path, suffix=".tif") as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1, dtype="float32",
                           crs=crs, transform=transform, nodata=nodata) as ds:
            ds.write(z[::-1], 1)
    return path

"""Point-cloud files: PLY (``plyfile``) and PCD (``pypcd4``), read into ``(N, 3)`` float32 x, y, z.

* PLY: the ``vertex`` element's ``x``, ``y``, ``z`` properties (any numeric type; ASCII or binary, either endian).
  PLY carries no sensor pose: :attr:`Cloud.pose` is the identity.
* PCD (PCL's format, ASCII / binary / binary_compressed): fields ``x``, ``y``, ``z``. ``VIEWPOINT tx ty tz qw qx qy
  qz`` is the sensor's pose and becomes :attr:`Cloud.pose`, in m4jax's ``(qw, qx, qy, qz, x, y, z)`` order.

A point with a NaN or inf coordinate is an error naming how many there are and the first index, unless the caller
asks to drop them (``drop_nonfinite=True``; organised clouds mark missing returns with NaN). PCD needs the
optional ``pcd`` extra (``pip install 'm4jax[pcd]'``).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

IDENTITY_POSE = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Cloud:
    """Points of one cloud file and the sensor pose it records."""

    points: np.ndarray
    """``(N, 3)`` float32 x, y, z in the cloud's frame, m."""
    pose: tuple
    """Sensor pose in the world, ``(qw, qx, qy, qz, x, y, z)`` (identity where the file stores none)."""
    dropped: int = 0
    """Points dropped for a non-finite coordinate (with ``drop_nonfinite``)."""


def _finish(xyz: np.ndarray, path: Path, pose, drop_nonfinite: bool) -> Cloud:
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any() and not drop_nonfinite:
        raise ValueError(f"{path}: {int(bad.sum())} of {len(xyz)} point(s) have a NaN or inf coordinate (first: "
                         f"point {int(np.argmax(bad))}); drop them with --drop-nonfinite (drop_nonfinite=True)")
    xyz = xyz[~bad]
    if not len(xyz):
        raise ValueError(f"{path}: the cloud has no finite point")
    if np.abs(xyz).max() > 1e6:
        raise ValueError(f"{path}: coordinates reach {np.abs(xyz).max():g} m; m4jax reads metres up to 1e6")
    return Cloud(xyz.astype(np.float32), tuple(float(v) for v in pose), int(bad.sum()))


def read_ply(path: str | os.PathLike, drop_nonfinite: bool = False) -> Cloud:
    """The vertices of a PLY file (``vertex`` element, properties ``x``, ``y``, ``z``)."""
    from plyfile import PlyData, PlyParseError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such cloud file: {path}")
    try:
        ply = PlyData.read(str(path))
    except (PlyParseError, ValueError, EOFError, UnicodeDecodeError, IndexError) as err:
        raise ValueError(f"{path}: not a readable PLY file ({type(err).__name__}: {err})") from None
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise ValueError(f"{path}: PLY has no 'vertex' element; its elements are {names}")
    v = ply["vertex"].data
    missing = [k for k in "xyz" if k not in (v.dtype.names or ())]
    if missing:
        raise ValueError(f"{path}: PLY vertices lack propert(ies) {missing}; they have {list(v.dtype.names or ())}")
    return _finish(np.stack([v["x"], v["y"], v["z"]], axis=1), path, IDENTITY_POSE, drop_nonfinite)


def read_pcd(path: str | os.PathLike, drop_nonfinite: bool = False) -> Cloud:
    """The x, y, z of a PCD file and its ``VIEWPOINT`` as the sensor pose."""
    try:
        from pypcd4 import PointCloud
    except ModuleNotFoundError:
        raise ValueError("reading PCD needs the optional 'pcd' extra: pip install 'm4jax[pcd]'") from None
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such cloud file: {path}")
    try:
        pc = PointCloud.from_path(path)
    except Exception as err:  # pypcd4 raises pydantic, struct and value errors on a malformed header or body
        raise ValueError(f"{path}: not a readable PCD file ({type(err).__name__}: {str(err).splitlines()[0]})") from None
    missing = [k for k in "xyz" if k not in pc.fields]
    if missing:
        raise ValueError(f"{path}: PCD lacks field(s) {missing}; its fields are {list(pc.fields)}")
    vp = np.asarray(pc.metadata.viewpoint, np.float64)  # tx ty tz qw qx qy qz
    pose = (*vp[3:7], *vp[0:3])
    return _finish(pc.numpy(("x", "y", "z")), path, pose, drop_nonfinite)


def read_cloud(path: str | os.PathLike, drop_nonfinite: bool = False) -> Cloud:
    """A ``.ply`` or ``.pcd`` cloud by its extension."""
    suffix = Path(path).suffix.lower()
    if suffix == ".ply":
        return read_ply(path, drop_nonfinite)
    if suffix == ".pcd":
        return read_pcd(path, drop_nonfinite)
    raise ValueError(f"{path}: unknown cloud format {suffix!r}; m4jax reads .ply and .pcd")

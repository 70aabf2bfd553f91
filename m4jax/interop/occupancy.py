"""Costmaps as ``nav_msgs/OccupancyGrid``: one grid per mode, on a documented 0-100 scale.

Cell values (``int8``, row-major from the cell of smallest x and y, rows along +y: the m4jax layer order, so
``data`` is ``layer.ravel()``):

* ``-1``: unknown (never observed by the map);
* ``100``: forbidden for the mode (the planner never enters it);
* ``0 .. 99``: allowed, ``round(99 * (c - c_lo) / (c_hi - c_lo))`` of the cell's cost ``c`` (J/m, the cheapest
  move out of the cell per metre of grid distance), with ``c_lo`` / ``c_hi`` the smallest and largest allowed
  cost of that grid (all 0 when they are equal).

The scale is per grid and lossy; the exact J/m travel in the GridMap layers (:mod:`m4jax.interop.gridmap`).
``info.origin`` is the corner of cell (0, 0) with identity orientation.
"""

from __future__ import annotations

import numpy as np

from m4jax.grid import GridSpec
from m4jax.interop.ros_messages import OCCUPANCY_GRID, header, msg, pose_msg, time_msg

UNKNOWN, FORBIDDEN, MAX_ALLOWED = -1, 100, 99


def cost_per_m(move, resolution: float, dirs) -> np.ndarray:
    """``(M, H, W)`` J/m: the cheapest move out of each cell per metre of grid distance (inf = none allowed).

    Args:
        move: ``(M, D, H, W)`` move energies, J (inf = forbidden), direction ``d`` stepping ``dirs[d]`` = (d_row, d_col).
        resolution: cell size, m.
    """
    move = np.asarray(move, np.float64)
    step = np.array([np.hypot(dr, dc) * resolution for dr, dc in dirs])
    return (move / step[None, :, None, None]).min(axis=1)


def occupancy_values(cost, known=None) -> tuple[np.ndarray, float, float]:
    """``(int8 (H, W) values, c_lo, c_hi)`` of a ``(H, W)`` cost (inf = forbidden) on the scale above."""
    cost = np.asarray(cost, np.float64)
    ok = np.isfinite(cost)
    lo = float(cost[ok].min()) if ok.any() else 0.0
    hi = float(cost[ok].max()) if ok.any() else 0.0
    scaled = np.zeros(cost.shape) if hi <= lo else (np.where(ok, cost, lo) - lo) / (hi - lo) * MAX_ALLOWED
    out = np.where(ok, np.rint(scaled), FORBIDDEN).astype(np.int8)
    if known is not None:
        out[~np.asarray(known, bool)] = UNKNOWN
    return out, lo, hi


def to_message(cost, grid: GridSpec, frame_id: str, t_s: float, known=None):
    """A ``nav_msgs/OccupancyGrid`` of one mode's ``(H, W)`` cost (J/m, inf = forbidden) on ``grid``."""
    values, _, _ = occupancy_values(cost, known)
    h, w = grid.shape
    info = msg("nav_msgs/msg/MapMetaData", map_load_time=time_msg(t_s), resolution=float(grid.resolution), width=w,
               height=h, origin=pose_msg([1, 0, 0, 0, grid.origin[0], grid.origin[1], 0.0]))
    return msg(OCCUPANCY_GRID, header=header(t_s, frame_id), info=info, data=values.reshape(-1))


def from_message(m) -> tuple[np.ndarray, GridSpec]:
    """``(int8 (H, W) values, grid)`` of a ``nav_msgs/OccupancyGrid`` (rows along +y from ``info.origin``)."""
    if getattr(m, "__msgtype__", "") != OCCUPANCY_GRID:
        raise ValueError(f"expected a {OCCUPANCY_GRID} message, got {getattr(m, '__msgtype__', type(m).__name__)}")
    i = m.info
    o = i.origin.orientation
    if abs(abs(o.w) - 1) > 1e-6:
        raise ValueError("OccupancyGrid info.origin is rotated; only axis-aligned grids are read")
    data = np.asarray(m.data, np.int8)
    if data.size != i.width * i.height:
        raise ValueError(f"OccupancyGrid holds {data.size} cells, info says {i.height} x {i.width}")
    return data.reshape(i.height, i.width), GridSpec(float(i.resolution), (i.height, i.width),
                                                     (i.origin.position.x, i.origin.position.y))

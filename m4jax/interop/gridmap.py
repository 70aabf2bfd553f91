"""``grid_map_msgs/GridMap``: m4jax layers to and from grid_map's message layout.

grid_map stores each layer as an Eigen matrix ``M[i, j]`` (column-major by default) whose index ``i`` runs
along **-x** and ``j`` along **-y**: cell ``(0, 0)`` of the unwrapped map is the corner of largest x and y.
The matrix is a circular buffer: storage index ``(i, j)`` holds unwrapped cell
``((i - outer_start_index) mod rows, (j - inner_start_index) mod cols)``. The centre of unwrapped cell
``(i, j)`` lies at ``info.pose.position + (length_x / 2 - (i + 0.5) res, length_y / 2 - (j + 0.5) res)``.
``info.pose.orientation`` must be the identity (grid_map maps are axis-aligned in their frame).

A layer travels as ``std_msgs/Float32MultiArray`` with ``layout.dim[0].label`` ``"column_index"`` (column-major,
what grid_map and elevation_mapping_cupy write) or ``"row_index"`` (row-major); the dims' sizes give the shape.
m4jax layers are ``layer[row = y, col = x]`` with row 0 the smallest y (:mod:`m4jax.grid`), so an unwrapped
grid_map matrix is ``layer[::-1, ::-1].T``. NaN marks an invalid cell, as in grid_map.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from m4jax.grid import GridSpec
from m4jax.interop.ros_messages import GRID_MAP, header, msg, normalize_type, pose_msg, stamp_s


@dataclasses.dataclass(frozen=True)
class GridMapData:
    """A grid map's layers on an m4jax grid."""

    layers: dict
    """``{name: (H, W) float32}``, rows along y (row 0 = smallest y), NaN = invalid."""
    grid: GridSpec
    frame_id: str
    stamp_s: float
    basic_layers: tuple[str, ...] = ()


def to_message(layers: dict, grid: GridSpec, frame_id: str, t_s: float, basic_layers=(), start_index=(0, 0)):
    """A ``grid_map_msgs/GridMap`` of ``{name: (H, W)}`` layers on ``grid`` (column-major, like grid_map).

    ``start_index`` ``(outer, inner)`` writes the layers as a circular buffer rolled by that many cells (grid_map's
    ``outer_start_index`` / ``inner_start_index``); readers unroll it.
    """
    h, w = grid.shape
    si, sj = int(start_index[0]) % w, int(start_index[1]) % h
    data = []
    for name, layer in layers.items():
        arr = np.asarray(layer, np.float32)
        if arr.shape != (h, w):
            raise ValueError(f"layer {name!r} has shape {arr.shape}, expected {grid.shape} for this grid")
        m = np.roll(arr[::-1, ::-1].T, (si, sj), axis=(0, 1))  # (W, H): i along -x, j along -y
        flat = np.ascontiguousarray(m.T).reshape(-1)  # column-major of m
        layout = msg("std_msgs/msg/MultiArrayLayout", dim=[
            msg("std_msgs/msg/MultiArrayDimension", label="column_index", size=h, stride=h * w),
            msg("std_msgs/msg/MultiArrayDimension", label="row_index", size=w, stride=w)], data_offset=0)
        data.append(msg("std_msgs/msg/Float32MultiArray", layout=layout, data=flat))
    cx, cy = grid.center
    info = msg("grid_map_msgs/msg/GridMapInfo", resolution=grid.resolution, length_x=w * grid.resolution,
               length_y=h * grid.resolution, pose=pose_msg([1, 0, 0, 0, cx, cy, 0.0]))
    return msg(GRID_MAP, header=header(t_s, frame_id), info=info, layers=list(layers), basic_layers=list(basic_layers),
               data=data, outer_start_index=si, inner_start_index=sj)


def from_message(m) -> GridMapData:
    """The layers of a ``grid_map_msgs/GridMap`` on an m4jax grid (the inverse of :func:`to_message`).

    Raises a ValueError naming the problem: layers and data of different counts, an unknown layout label, sizes
    that disagree with ``info.length_x / resolution``, too little data, a rotated ``info.pose``.
    """
    info = m.info
    res = float(info.resolution)
    if not (np.isfinite(res) and res > 0):
        raise ValueError(f"GridMap info.resolution must be a positive number of metres, got {res!r}")
    if len(m.layers) != len(m.data):
        raise ValueError(f"GridMap has {len(m.layers)} layer names but {len(m.data)} data arrays; they must match")
    if not m.layers:
        raise ValueError("GridMap has no layers")
    o = info.pose.orientation
    if abs(abs(o.w) - 1.0) > 1e-6 or max(abs(o.x), abs(o.y), abs(o.z)) > 1e-6:
        raise ValueError(f"GridMap info.pose.orientation must be the identity (grid_map maps are axis-aligned), got "
                         f"w={o.w} x={o.x} y={o.y} z={o.z}")
    rows_x, cols_y = int(round(info.length_x / res)), int(round(info.length_y / res))
    layers = {}
    for name, arr in zip(m.layers, m.data):
        dims = list(arr.layout.dim)
        if len(dims) != 2:
            raise ValueError(f"GridMap layer {name!r} has {len(dims)} layout dims; grid_map writes 2")
        label = dims[0].label
        if label == "column_index":
            cols, rows = int(dims[0].size), int(dims[1].size)
        elif label == "row_index":
            rows, cols = int(dims[0].size), int(dims[1].size)
        else:
            raise ValueError(f"GridMap layer {name!r}: layout.dim[0].label is {label!r}; expected 'column_index' "
                             "(column-major) or 'row_index' (row-major)")
        if (rows, cols) != (rows_x, cols_y):
            raise ValueError(f"GridMap layer {name!r} is {rows} x {cols} cells but info says length_x / resolution = "
                             f"{info.length_x / res:g} and length_y / resolution = {info.length_y / res:g}")
        flat = np.asarray(arr.data, np.float32)[int(arr.layout.data_offset):]
        if flat.size < rows * cols:
            raise ValueError(f"GridMap layer {name!r} holds {flat.size} values, needs {rows} x {cols} = {rows * cols}")
        flat = flat[: rows * cols]
        stored = flat.reshape(cols, rows).T if label == "column_index" else flat.reshape(rows, cols)
        mat = np.roll(stored, (-int(m.outer_start_index), -int(m.inner_start_index)), axis=(0, 1))
        layers[name] = np.ascontiguousarray(mat.T[::-1, ::-1])
    origin = (info.pose.position.x - info.length_x / 2, info.pose.position.y - info.length_y / 2)
    grid = GridSpec(res, (cols_y, rows_x), origin)
    return GridMapData(layers, grid, m.header.frame_id, stamp_s(m.header), tuple(m.basic_layers))


def read_bag(path: str | os.PathLike, topic: str | None = None, at_s: float | None = None) -> GridMapData:
    """One GridMap from a bag: on ``topic`` (default: the bag's only GridMap topic), the last message at or before
    ``at_s`` (header stamp, seconds; default: the last message). The bag is streamed, one message at a time."""
    from m4jax.interop.bag import iter_messages, topics

    have = topics(path)
    if topic is None:
        grid_topics = [t for t, m in have.items() if m == GRID_MAP]
        if len(grid_topics) != 1:
            raise ValueError(f"{path}: {len(grid_topics)} GridMap topics ({', '.join(grid_topics) or 'none'}); "
                             "name one with --gridmap-topic" if grid_topics else
                             f"{path}: no grid_map_msgs/GridMap topic; the bag's topics are "
                             + ", ".join(f"{t} ({m})" for t, m in sorted(have.items())))
        topic = grid_topics[0]
    best = None
    for _, _, _, message in iter_messages(path, {topic: (GRID_MAP,)}):
        if at_s is None or stamp_s(message.header) <= at_s:
            best = message
    if best is None:
        raise ValueError(f"{path}: topic {topic!r} has no GridMap" + ("" if at_s is None else f" at or before {at_s} s"))
    return from_message(best)


def elevation_layer(data: GridMapData, layer: str = "elevation") -> tuple[np.ndarray, np.ndarray]:
    """``(height, valid)`` from a grid map: ``(H, W)`` float32 heights, m, and the bool cells that are known.

    A cell is known where ``layer`` is finite and, when the map has an ``is_valid`` layer (elevation_mapping_cupy),
    where that is >= 0.5. Unknown cells read the lowest known height (so a planner sees no wall there; give them
    traversability 0 to keep ground modes out). No known cell at all is a ValueError.
    """
    if layer not in data.layers:
        raise ValueError(f"grid map has no layer {layer!r}; its layers are {', '.join(data.layers)}")
    z = np.asarray(data.layers[layer], np.float32)
    valid = np.isfinite(z)
    if "is_valid" in data.layers:
        valid &= np.nan_to_num(np.asarray(data.layers["is_valid"]), nan=0.0) >= 0.5
    if not valid.any():
        raise ValueError(f"grid map layer {layer!r} has no valid cell")
    return np.where(valid, z, z[valid].min()).astype(np.float32), valid


def is_gridmap_type(name: str) -> bool:
    """Whether a bag's type name is ``grid_map_msgs/GridMap`` (ROS 1 or ROS 2 spelling)."""
    return normalize_type(name) == GRID_MAP

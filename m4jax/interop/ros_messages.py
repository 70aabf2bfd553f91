"""ROS 2 message types as ``rosbags`` builds them: the Humble type store plus ``grid_map_msgs``.

No ROS install is needed: ``rosbags`` (de)serialises CDR from message definitions. ``grid_map_msgs`` is not
part of ROS 2 itself, so its two definitions (ROS 2 layout: ``std_msgs/Header header`` in ``GridMap``, none in
``GridMapInfo``) are registered here. Stamps are float seconds inside m4jax and
``builtin_interfaces/Time`` (``sec``, ``nanosec``) in a message.
"""

from __future__ import annotations

import functools

import numpy as np

GRID_MAP_MSG = """\
std_msgs/Header header
grid_map_msgs/GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
"""
"""``grid_map_msgs/msg/GridMap`` (ROS 2)."""

GRID_MAP_INFO_MSG = """\
float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
"""
"""``grid_map_msgs/msg/GridMapInfo`` (ROS 2)."""

PATH = "nav_msgs/msg/Path"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
GRID_MAP = "grid_map_msgs/msg/GridMap"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


@functools.cache
def typestore():
    """The ``rosbags`` type store of ROS 2 Humble with ``grid_map_msgs/GridMap`` and ``GridMapInfo`` added."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(GRID_MAP_INFO_MSG, "grid_map_msgs/msg/GridMapInfo"))
    types.update(get_types_from_msg(GRID_MAP_MSG, GRID_MAP))
    ts.register(types)
    return ts


def msg(msgtype: str, /, **fields):
    """A message object of type ``msgtype`` (e.g. ``"nav_msgs/msg/Path"``) with ``fields``."""
    return typestore().types[msgtype](**fields)


def normalize_type(name: str) -> str:
    """``pkg/msg/Name`` for ``pkg/Name`` or ``pkg/msg/Name`` (ROS 1 bags name types without ``msg/``)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else name


def time_msg(t_s: float):
    """``builtin_interfaces/Time`` of ``t_s`` seconds (>= 0), rounded to the nanosecond."""
    ns = stamp_ns(t_s)
    return msg("builtin_interfaces/msg/Time", sec=ns // 10**9, nanosec=ns % 10**9)


def stamp_ns(t_s: float) -> int:
    """``t_s`` seconds as integer nanoseconds; a negative or non-finite time is a ValueError."""
    t = float(t_s)
    if not np.isfinite(t) or t < 0:
        raise ValueError(f"a ROS stamp must be finite seconds >= 0, got {t_s!r}")
    return int(round(t * 1e9))


def header(t_s: float, frame_id: str):
    """``std_msgs/Header`` at ``t_s`` seconds in ``frame_id``."""
    return msg("std_msgs/msg/Header", stamp=time_msg(t_s), frame_id=frame_id)


def stamp_s(hdr) -> float:
    """Seconds of a message header's stamp."""
    return hdr.stamp.sec + 1e-9 * hdr.stamp.nanosec


def pose_msg(wxyz_xyz):
    """``geometry_msgs/Pose`` of one m4jax pose row ``(qw, qx, qy, qz, x, y, z)``."""
    q, t = np.asarray(wxyz_xyz, np.float64)[:4], np.asarray(wxyz_xyz, np.float64)[4:]
    return msg("geometry_msgs/msg/Pose",
               position=msg("geometry_msgs/msg/Point", x=float(t[0]), y=float(t[1]), z=float(t[2])),
               orientation=msg("geometry_msgs/msg/Quaternion", w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3])))


def pose_row(position, orientation) -> np.ndarray:
    """``(7,)`` m4jax pose row ``(qw, qx, qy, qz, x, y, z)`` of a ROS position and orientation."""
    p, o = position, orientation
    return np.array([o.w, o.x, o.y, o.z, p.x, p.y, p.z], np.float64)


def transform_row(tr) -> np.ndarray:
    """``(7,)`` m4jax pose row of a ``geometry_msgs/Transform``."""
    return pose_row(tr.translation, tr.rotation)


def transform_msg(wxyz_xyz):
    """``geometry_msgs/Transform`` of one m4jax pose row."""
    q, t = np.asarray(wxyz_xyz, np.float64)[:4], np.asarray(wxyz_xyz, np.float64)[4:]
    return msg("geometry_msgs/msg/Transform",
               translation=msg("geometry_msgs/msg/Vector3", x=float(t[0]), y=float(t[1]), z=float(t[2])),
               rotation=msg("geometry_msgs/msg/Quaternion", w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3])))

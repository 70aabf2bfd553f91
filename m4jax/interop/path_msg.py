"""Plans as ``nav_msgs/Path``, with the mode of each pose in a parallel ``std_msgs/String``.

One ``PoseStamped`` per waypoint, in order, in the plan's frame. A pose's stamp is the plan's start time plus the
time the robot reaches that waypoint by the plan's own timing: each segment's ``time_s`` spread over its
waypoints in proportion to 3-D distance, and each switch's time between the segments it joins (a plan that
carries ``times_s`` per waypoint uses those). Orientation is the heading, a yaw about +z: the plan's
``headings`` per waypoint where it has them, else the direction to the next waypoint of a different x-y (the last
waypoint keeps the one before; a plan with no horizontal motion faces +x).

The modes sidecar (topic ``<path topic>/modes``, same log time) is a ``std_msgs/String`` whose ``data`` is JSON
``{"frame_id": ..., "stamp_s": ..., "modes": [mode name per pose]}``: RViz and Foxglove draw the Path, and a
reader pairs the sidecar with the Path of the same stamp.
"""

from __future__ import annotations

import json

import numpy as np

from m4jax.interop.poses import yaw_quaternion_wxyz
from m4jax.interop.ros_messages import PATH, STRING, header, msg, pose_msg, stamp_s


def waypoint_times_s(plan) -> np.ndarray:
    """``(N,)`` seconds from the plan's start at which it reaches each of its ``(N, 3)`` waypoints, non-decreasing.

    ``plan`` has ``segments`` (each ``waypoints (k, 3)`` and ``time_s``) and ``events`` (one per switch,
    ``(src, dst, energy_J, time_s, vertical_m)``), or ``times_s`` per waypoint.
    """
    own = getattr(plan, "times_s", None)
    if own is not None:
        return np.asarray(own, np.float64)
    events = list(getattr(plan, "events", ()))
    out, t = [], 0.0
    for k, seg in enumerate(plan.segments):
        w = np.asarray(seg.waypoints, np.float64).reshape(-1, 3)
        if k > 0:
            t += float(events[k - 1][3]) if k - 1 < len(events) else 0.0
        step = np.linalg.norm(np.diff(w, axis=0), axis=1)
        total = step.sum()
        frac = np.concatenate([[0.0], np.cumsum(step) / total]) if total > 0 else np.zeros(len(w))
        out.append(t + frac * float(seg.time_s))
        t += float(seg.time_s)
    return np.concatenate(out) if out else np.zeros(0)


def headings_rad(waypoints) -> np.ndarray:
    """``(N,)`` yaw (rad, about +z from +x) toward the next waypoint of a different x-y; waypoints after the
    last horizontal move keep the heading they arrive with (0 when the plan never moves horizontally)."""
    w = np.asarray(waypoints, np.float64).reshape(-1, 3)
    n = len(w)
    yaw = np.full(n, np.nan)
    for i in range(n):
        j = i + 1
        while j < n and np.hypot(*(w[j, :2] - w[i, :2])) < 1e-9:
            j += 1
        if j < n:
            yaw[i] = np.arctan2(w[j, 1] - w[i, 1], w[j, 0] - w[i, 0])
    last = 0.0
    for i in range(n):  # trailing waypoints: the heading they arrive with
        yaw[i] = last if np.isnan(yaw[i]) else yaw[i]
        last = yaw[i]
    return yaw


def to_messages(plan, frame_id: str, t0_s: float = 0.0):
    """``(nav_msgs/Path, std_msgs/String modes sidecar)`` of a plan (waypoints, modes, segments, events)."""
    w = np.asarray(plan.waypoints, np.float64).reshape(-1, 3)
    modes = [str(m) for m in plan.modes]
    if len(modes) != len(w):
        raise ValueError(f"plan has {len(w)} waypoints but {len(modes)} modes; need one mode per waypoint")
    times = waypoint_times_s(plan)
    if times.shape != (len(w),):
        raise ValueError(f"plan timing gives {times.shape[0]} stamps for {len(w)} waypoints")
    own = getattr(plan, "headings", None)
    yaw = np.asarray(own, np.float64).reshape(-1) if own is not None else headings_rad(w)
    q = yaw_quaternion_wxyz(yaw)
    poses = [msg("geometry_msgs/msg/PoseStamped", header=header(t0_s + t, frame_id),
                 pose=pose_msg(np.concatenate([qi, wi]))) for t, qi, wi in zip(times, q, w)]
    path = msg(PATH, header=header(t0_s, frame_id), poses=poses)
    side = msg(STRING, data=json.dumps({"frame_id": frame_id, "stamp_s": float(t0_s), "modes": modes}))
    return path, side


def from_messages(path, modes=None) -> dict:
    """``{"waypoints" (N, 3), "times_s" (N,) from the Path's stamp, "yaw_rad" (N,), "frame_id", "modes"}`` of a
    ``nav_msgs/Path`` (and its modes sidecar, if given).

    Raises a ValueError for a message of another type, poses in a frame other than the Path's, stamps that go
    back in time, or a sidecar whose mode count differs from the pose count.
    """
    if getattr(path, "__msgtype__", "") != PATH:
        raise ValueError(f"expected a {PATH} message, got {getattr(path, '__msgtype__', type(path).__name__)}")
    frame = path.header.frame_id
    t0 = stamp_s(path.header)
    w, t, yaw = [], [], []
    for i, ps in enumerate(path.poses):
        if ps.header.frame_id not in ("", frame):
            raise ValueError(f"Path pose {i} is in frame {ps.header.frame_id!r}, the Path in {frame!r}; one frame per Path")
        p, o = ps.pose.position, ps.pose.orientation
        w.append((p.x, p.y, p.z))
        t.append(stamp_s(ps.header) - t0)
        yaw.append(np.arctan2(2 * (o.w * o.z + o.x * o.y), 1 - 2 * (o.y * o.y + o.z * o.z)))
    times = np.asarray(t, np.float64)
    if len(times) > 1 and (np.diff(times) < 0).any():
        i = int(np.argmax(np.diff(times) < 0))
        raise ValueError(f"Path stamps are not monotonic: pose {i + 1} ({times[i + 1]:.9f} s) comes before pose {i} "
                         f"({times[i]:.9f} s)")
    out = {"waypoints": np.asarray(w, np.float64).reshape(-1, 3), "times_s": times, "yaw_rad": np.asarray(yaw),
           "frame_id": frame, "modes": None}
    if modes is not None:
        if getattr(modes, "__msgtype__", "") != STRING:
            raise ValueError(f"the modes sidecar must be {STRING}, got {getattr(modes, '__msgtype__', type(modes).__name__)}")
        names = json.loads(modes.data)["modes"]
        if len(names) != len(w):
            raise ValueError(f"modes sidecar names {len(names)} modes for a Path of {len(w)} poses")
        out["modes"] = tuple(str(n) for n in names)
    return out

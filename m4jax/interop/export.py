"""What m4jax writes as a bag: a plan with its costmaps and map, and a closed-loop run over time.

Plan bag (one message each, at log time ``t0_s``), all in ``frame_id``:

=========================  ==========================  ====================================================
topic                      type                        content
=========================  ==========================  ====================================================
``/m4jax/plan``            ``nav_msgs/Path``           the plan (:mod:`m4jax.interop.path_msg`)
``/m4jax/plan/modes``      ``std_msgs/String``         JSON mode name per pose
``/m4jax/costmap/<mode>``  ``nav_msgs/OccupancyGrid``  per mode, 0-100 (:mod:`m4jax.interop.occupancy`)
``/m4jax/map``             ``grid_map_msgs/GridMap``   ``elevation`` (NaN unknown), ``cost_<mode>`` (J/m,
                                                       NaN forbidden) and any extra layers
=========================  ==========================  ====================================================

Run bag: the run log (:mod:`m4jax.loop.log`'s layout) replayed on its clock: ``/tf`` (``map`` -> ``base_link``
per frame), ``/m4jax/run/points`` (``sensor_msgs/PointCloud2``, world points of each frame), ``/m4jax/run/mode``
(``std_msgs/String``), ``/m4jax/plan`` + ``/m4jax/plan/modes`` at each replan, and ``/m4jax/map`` (GridMap
``elevation`` of each map snapshot, NaN where not yet seen).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from m4jax.grid import GridSpec
from m4jax.interop import gridmap, occupancy, path_msg
from m4jax.interop.bag import BagWriter
from m4jax.interop.poses import to_wxyz_xyz
from m4jax.interop.ros_messages import STRING, TF_MESSAGE, header, msg, transform_msg

PLAN_TOPIC, MAP_TOPIC, COSTMAP_PREFIX = "/m4jax/plan", "/m4jax/map", "/m4jax/costmap/"


def write_plan_bag(path: str | os.PathLike, plan, height, grid: GridSpec, cost_per_m: dict, frame_id: str = "map",
                   valid=None, t0_s: float = 0.0, storage: str = "mcap", layers: dict | None = None) -> Path:
    """Write a plan, its per-mode ``(H, W)`` costs (J/m, inf = forbidden) and the ``(H, W)`` heights as a bag
    (topics above); ``valid`` marks known cells (unknown: -1 / NaN)."""
    known = None if valid is None else np.asarray(valid, bool)
    elev = np.asarray(height, np.float32) if known is None else np.where(known, height, np.nan).astype(np.float32)
    gm_layers = {"elevation": elev}
    with BagWriter(path, storage) as bag:
        if getattr(plan, "reachable", True) and len(plan.waypoints):
            p, side = path_msg.to_messages(plan, frame_id, t0_s)
            bag.write(PLAN_TOPIC, t0_s, p)
            bag.write(PLAN_TOPIC + "/modes", t0_s, side)
        for mode, cost in cost_per_m.items():
            bag.write(COSTMAP_PREFIX + mode, t0_s, occupancy.to_message(cost, grid, frame_id, t0_s, known))
            c = np.where(np.isfinite(cost), cost, np.nan).astype(np.float32)
            gm_layers[f"cost_{mode}"] = c if known is None else np.where(known, c, np.nan)
        gm_layers.update(layers or {})
        bag.write(MAP_TOPIC, t0_s, gridmap.to_message(gm_layers, grid, frame_id, t0_s, basic_layers=("elevation",)))
    return Path(path)


def _cloud_msg(points, t_s: float, frame_id: str):
    pts = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
    fields = [msg("sensor_msgs/msg/PointField", name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    return msg("sensor_msgs/msg/PointCloud2", header=header(t_s, frame_id), height=1, width=len(pts), fields=fields,
               is_bigendian=False, point_step=12, row_step=12 * len(pts), data=pts.view(np.uint8).reshape(-1),
               is_dense=True)


class _PlanView:
    """A plan read back from a run log: waypoints, modes and nothing else (timing from speeds is unknown)."""

    def __init__(self, waypoints, modes):
        self.waypoints = np.asarray(waypoints, np.float64).reshape(-1, 3)
        self.modes = tuple(str(m) for m in modes)
        self.times_s = np.zeros(len(self.waypoints))
        self.reachable = True


def write_run_bag(log_path: str | os.PathLike, path: str | os.PathLike, frame_id: str = "map",
                  child_frame_id: str = "base_link", storage: str = "mcap") -> Path:
    """Replay a closed-loop run log (``.npz``, :mod:`m4jax.loop.log`'s layout) into a bag (topics above)."""
    from m4jax.interop.planfile import read_npz

    d = read_npz(Path(log_path), "run log")
    for key in ("times", "poses", "modes"):
        if key not in d:
            raise ValueError(f"{log_path}: not a run log (no {key!r}); it holds {sorted(d)}")
    times = np.asarray(d["times"], np.float64).reshape(-1)
    if len(times) > 1 and (np.diff(times) < 0).any():
        i = int(np.argmax(np.diff(times) < 0))
        raise ValueError(f"{log_path}: times are not monotonic (frame {i + 1} at {times[i + 1]} s after {times[i]} s)")
    poses = to_wxyz_xyz(np.asarray(d["poses"], np.float64).reshape(-1, 7), "xyz_wxyz")
    modes = np.asarray(d["modes"]).reshape(-1)
    if len(poses) != len(times) or len(modes) != len(times):
        raise ValueError(f"{log_path}: times ({len(times)}), poses ({len(poses)}) and modes ({len(modes)}) differ in length")
    grid = None
    if "height" in d and "resolution" in d:
        grid = GridSpec(float(d["resolution"]), np.asarray(d["height"]).shape, tuple(np.asarray(d.get("origin", (0, 0)), float)))
    cp, cf = d.get("cloud_points"), d.get("cloud_frame")
    plan_t = np.asarray(d.get("plans_time", []), np.float64)
    plan_idx = np.asarray(d.get("plans_index", []))
    map_t = np.asarray(d.get("map_times", []), np.float64)
    events = [(float(t), 0, i) for i, t in enumerate(times)] + [(float(t), 1, i) for i, t in enumerate(plan_t)]
    events += [(float(t), 2, i) for i, t in enumerate(map_t)]
    with BagWriter(path, storage) as bag:
        for t, kind, i in sorted(events):
            if kind == 0:
                tr = msg("geometry_msgs/msg/TransformStamped", header=header(t, frame_id), child_frame_id=child_frame_id,
                         transform=transform_msg(poses[i]))
                bag.write("/tf", t, msg(TF_MESSAGE, transforms=[tr]))
                bag.write("/m4jax/run/mode", t, msg(STRING, data=str(modes[i])))
                if cp is not None and cf is not None:
                    pts = np.asarray(cp)[np.asarray(cf) == i]
                    if len(pts):
                        bag.write("/m4jax/run/points", t, _cloud_msg(pts, t, frame_id))
            elif kind == 1:
                sel = plan_idx == i
                view = _PlanView(np.asarray(d["plans_waypoints"])[sel], np.asarray(d["plans_modes"])[sel])
                p, side = path_msg.to_messages(view, frame_id, t)
                bag.write(PLAN_TOPIC, t, p)
                bag.write(PLAN_TOPIC + "/modes", t, side)
            elif grid is not None:
                h = np.asarray(d["map_height"][i], np.float32)
                known = np.asarray(d["map_known"][i], bool) if "map_known" in d else np.isfinite(h)
                bag.write(MAP_TOPIC, t, gridmap.to_message({"elevation": np.where(known, h, np.nan)}, grid, frame_id, t))
    return Path(path)

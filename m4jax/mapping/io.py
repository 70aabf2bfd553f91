"""Recorded data: point-cloud sequences from ``.npz`` files and from ROS 1 / ROS 2 bags (via ``rosbags``, no ROS
install needed), and the map's own ``.npz`` / PNG output.

Sequence ``.npz`` format (``np.savez``; loaded with ``allow_pickle=False``):

* ``points``  float32 ``(T, N, 3)``: sensor-frame points, rows padded with NaN; or ``points_flat``
  ``(sum N_t, 3)`` with ``counts`` int ``(T,)``;
* ``poses``   float ``(T, 7)``: sensor-to-world pose per cloud as ``(qw, qx, qy, qz, x, y, z)``;
* ``stamps``  float ``(T,)`` seconds (optional);
* ``truth_height`` ``(H, W)``, ``truth_origin`` ``(2,)``, ``truth_resolution`` ``()`` (optional ground truth).

Bags (streamed, :func:`iter_bag_frames`): clouds are ``sensor_msgs/PointCloud2`` (float32/64 x, y, z fields);
poses come from ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` or the TF tree (``/tf`` + ``/tf_static``),
interpolated to each cloud's stamp; an ``extrinsic`` (pose-frame to sensor) is composed on the right when the
pose is of the body, not the sensor. Pose rows are ``wxyz_xyz`` (:mod:`m4jax.interop.poses`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path
from m4jax.grid import GridSpec


@dataclasses.dataclass(frozen=True)
class Frame:
    points: np.ndarray
    """``(N, 3)`` float32 sensor-frame points."""
    pose: np.ndarray
    """``(7,)`` sensor-to-world wxyz_xyz."""
    stamp: float


def _check_pose_rows(poses: np.ndarray, where: str) -> np.ndarray:
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != 7:
        raise ValueError(f"{where}: poses must be (T, 7) rows of (qw, qx, qy, qz, x, y, z), got {poses.shape}")
    return poses


def _load_npz(path: Path) -> dict:
    """Every array of an ``.npz`` (no pickles), or a ValueError naming ``path`` and what is wrong with it."""
    import zipfile
    import zlib

    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise ValueError(f"{path}: not an .npz archive (a bare .npy array)")
            return {k: z[k] for k in z.files}
    except ValueError as err:
        if "pickle" in str(err):  # numpy's advice to load with allow_pickle: not for a sequence file
            raise ValueError(f"{path}: not a readable .npz sequence (it is not an npz archive, or it holds "
                             "Python objects, which are never loaded)") from None
        raise ValueError(f"{path}: not a readable .npz sequence ({err})") from None
    except (EOFError, zipfile.BadZipFile, zlib.error, OSError) as err:
        if isinstance(err, PermissionError | IsADirectoryError):
            raise
        raise ValueError(f"{path}: not a readable .npz sequence: empty, truncated or corrupt ({err})") from None


def read_npz_sequence(path) -> tuple[list[Frame], dict]:
    """Frames of a sequence ``.npz`` and its optional truth ``{"height", "grid"}`` (empty dict if none).

    Every array is checked against the format above: a ValueError names the file, the array and what is wrong
    (a torn or empty file, ``stamps`` or ``counts`` that do not match ``poses``, a truth height without its
    resolution). Frames whose pose is not finite are kept: :func:`usable_frames` drops them with a count.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such sequence file: {path}")
    z = _load_npz(path)
    keys = set(z)
    if "poses" not in keys or not ({"points"} <= keys or {"points_flat", "counts"} <= keys):
        raise ValueError(f"{path}: a sequence needs 'poses' and 'points' (or 'points_flat' + 'counts'); has {sorted(keys)}")
    try:
        poses = _check_pose_rows(z["poses"], str(path))
        if "points" in keys:
            pts = np.asarray(z["points"], np.float32)
            if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[0] != len(poses):
                raise ValueError(f"{path}: points must be (T, N, 3) with T = {len(poses)}, got {pts.shape}")
            clouds = list(pts)
        else:
            flat = np.asarray(z["points_flat"], np.float32)
            counts = np.asarray(z["counts"])
            if counts.ndim != 1 or len(counts) != len(poses) or not np.issubdtype(counts.dtype, np.integer):
                raise ValueError(f"{path}: counts must be T = {len(poses)} integers (one per pose), got "
                                 f"{counts.dtype} {counts.shape}")
            if (counts < 0).any():
                raise ValueError(f"{path}: counts must be >= 0, got {int(counts.min())} at cloud "
                                 f"{int(np.argmin(counts))}")
            if flat.ndim != 2 or flat.shape[1] != 3 or counts.sum() != len(flat):
                raise ValueError(f"{path}: points_flat {flat.shape} and counts (sum {counts.sum()}) disagree")
            clouds = np.split(flat, np.cumsum(counts)[:-1]) if len(counts) else []
        if "stamps" in keys:
            stamps = np.asarray(z["stamps"], np.float64)
            if stamps.shape != (len(poses),):
                raise ValueError(f"{path}: stamps must be (T,) = ({len(poses)},), one per pose, got {stamps.shape}")
            if not np.isfinite(stamps).all():
                raise ValueError(f"{path}: stamps hold {int((~np.isfinite(stamps)).sum())} non-finite value(s)")
        else:
            stamps = 0.1 * np.arange(len(poses))
        truth = {}
        if "truth_height" in keys:
            missing = [k for k in ("truth_resolution",) if k not in keys]
            if missing:
                raise ValueError(f"{path}: truth_height needs {missing[0]} (metres per cell, a scalar)")
            height = np.asarray(z["truth_height"], np.float32)
            res = np.asarray(z["truth_resolution"], np.float64)
            if res.shape != () or height.ndim != 2:
                raise ValueError(f"{path}: truth_resolution must be a scalar and truth_height (H, W), got "
                                 f"{res.shape} and {height.shape}")
            origin = np.asarray(z.get("truth_origin", (0.0, 0.0)), float)
            if origin.shape != (2,) or not np.isfinite(origin).all():
                raise ValueError(f"{path}: truth_origin must be a finite (x, y) pair, got {origin.tolist()}")
            grid = GridSpec(float(res), height.shape, tuple(origin))
            truth = {"height": grid.check_layer(height, "truth_height"), "grid": grid}
    except (TypeError, OverflowError) as err:  # e.g. strings where numbers belong
        raise ValueError(f"{path}: an array has the wrong type ({err})") from None
    return [Frame(c, p.astype(np.float32), float(s)) for c, p, s in zip(clouds, poses, stamps, strict=True)], truth


def usable_frames(frames: list[Frame]) -> tuple[list[Frame], int]:
    """The frames whose pose is finite with a non-zero quaternion, and how many others were dropped."""
    keep = [f for f in frames if np.isfinite(f.pose).all() and np.linalg.norm(f.pose[:4]) > 1e-6]
    return keep, len(frames) - len(keep)


def write_npz_sequence(path, frames: list[Frame], truth_height=None, truth_grid: GridSpec | None = None) -> Path:
    path = Path(path)
    counts = np.array([len(f.points) for f in frames], np.int64)
    arrays = dict(points_flat=np.concatenate([f.points for f in frames]).astype(np.float32), counts=counts,
                  poses=np.stack([f.pose for f in frames]).astype(np.float64), stamps=np.array([f.stamp for f in frames]))
    if truth_height is not None:
        arrays.update(truth_height=np.asarray(truth_height, np.float32), truth_origin=np.asarray(truth_grid.origin),
                      truth_resolution=np.float64(truth_grid.resolution))
    np.savez_compressed(path, **arrays)
    return path


# ---------------------------------------------------------------------------------------------------------------
# ROS bags
# ---------------------------------------------------------------------------------------------------------------
_PF_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def decode_pointcloud2(msg) -> np.ndarray:
    """``(N, 3)`` float32 x, y, z of a PointCloud2 (any point_step, float32 or float64 fields, either endian)."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in "xyz" if n not in fields]
    if missing:
        raise ValueError(f"PointCloud2 has no field(s) {missing}; fields are {sorted(fields)}")
    end = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for n in "xyz":
        f = fields[n]
        if f.datatype not in (7, 8):
            raise ValueError(f"PointCloud2 field {n!r} has datatype {f.datatype}; expected FLOAT32 (7) or FLOAT64 (8)")
        names.append(n)
        formats.append(end + _PF_DTYPES[f.datatype])
        offsets.append(f.offset)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.point_step})
    n = msg.width * msg.height
    data = np.asarray(msg.data, np.uint8)
    if msg.height > 1 and msg.row_step != msg.width * msg.point_step:
        data = data.reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step].reshape(-1)
    if data.size < n * msg.point_step:
        raise ValueError(f"PointCloud2 data has {data.size} bytes, expected {n * msg.point_step}")
    rec = np.frombuffer(data[: n * msg.point_step].tobytes(), dtype=dtype, count=n)
    return np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float32)


def _pose_samples(path, pose_topic: str, pose_type: str, max_dt: float):
    """Pass 1 over the bag: every pose sample, as a TF tree (TFMessage topics, with ``/tf_static``) or as sorted
    ``(times, rows, child)`` of an Odometry / PoseStamped topic."""
    from m4jax.interop.bag import iter_messages, topics
    from m4jax.interop.ros_messages import ODOMETRY, POSE_STAMPED, TF_MESSAGE, pose_row, stamp_s
    from m4jax.interop.tf import TFTree

    if pose_type == TF_MESSAGE:
        tree, n = TFTree(tolerance_s=max_dt), 0
        wanted = {pose_topic: (TF_MESSAGE,)}
        if pose_topic != "/tf_static" and "/tf_static" in topics(path):
            wanted["/tf_static"] = (TF_MESSAGE,)
        for topic, _, _, m in iter_messages(path, wanted):
            n += tree.add_message(m, static=topic == "/tf_static")
        return tree, n
    times, rows, child = [], [], ""
    for _, mtype, _, m in iter_messages(path, {pose_topic: (ODOMETRY, POSE_STAMPED)}):
        t = stamp_s(m.header)
        if times and t < times[-1]:
            raise ValueError(f"{path}: pose stamps on {pose_topic!r} are not monotonic ({t:.9f} s after "
                             f"{times[-1]:.9f} s); re-record or sort the bag by header stamp")
        pose = m.pose.pose if mtype == ODOMETRY else m.pose
        times.append(t)
        rows.append(pose_row(pose.position, pose.orientation))
        child = m.child_frame_id if mtype == ODOMETRY else child
    return (np.asarray(times), np.asarray(rows).reshape(-1, 7), child), len(times)


def iter_bag_frames(path, cloud_topic: str, pose_topic: str, extrinsic=None, tf_child: str | None = None,
                    max_dt: float = 0.1, world_frame: str | None = None, report: dict | None = None) -> Iterator[Frame]:
    """Stream the frames of a ROS 1 (``.bag``) or ROS 2 (folder or ``.db3``/``.mcap``) bag, one cloud at a time.

    Poses are read first (one pass over the pose topics; clouds stay on disk), then each cloud takes the pose of
    its frame at its header stamp, interpolated (translation linearly, rotation by slerp) between the samples
    around it:

    * ``nav_msgs/Odometry`` / ``geometry_msgs/PoseStamped``: the pose topic's samples; a cloud farther than
      ``max_dt`` from every sample is skipped.
    * ``tf2_msgs/TFMessage`` (``/tf``, plus ``/tf_static`` when the bag has it): the TF tree's transform from
      ``tf_child`` (default: the cloud's ``frame_id``) to ``world_frame`` (default: the root of that frame's
      tree); a cloud more than ``max_dt`` outside the samples of an edge is skipped. A frame TF does not know is a
      ValueError naming it and the frames it knows.

    ``extrinsic`` (pose-frame to sensor, ``wxyz_xyz``) is composed on the right when the pose is of the body.
    ``report`` (a dict, filled as the stream runs) counts clouds read, pose samples, matched and skipped.
    Non-monotonic pose stamps and wrong message types are ValueErrors naming the topic.
    """
    from m4jax.interop.bag import iter_messages, topics
    from m4jax.interop.ros_messages import POINT_CLOUD2, TF_MESSAGE, stamp_s
    from m4jax.interop.tf import compose, interpolate

    report = {} if report is None else report
    have = topics(path)
    for topic in (cloud_topic, pose_topic):
        if topic not in have:
            raise ValueError(f"{path}: no topic {topic!r}; topics are {sorted(have)}")
    samples, n_poses = _pose_samples(path, pose_topic, have[pose_topic], max_dt)
    ext = None if extrinsic is None else np.asarray(extrinsic, np.float64)
    report.update(clouds=0, poses=n_poses, matched=0, skipped=0)
    for _, _, _, m in iter_messages(path, {cloud_topic: (POINT_CLOUD2,)}):
        report["clouds"] += 1
        stamp = stamp_s(m.header)
        if have[pose_topic] == TF_MESSAGE:
            source = (tf_child or m.header.frame_id).lstrip("/")
            if source not in samples.frames:
                raise ValueError(f"{path}: TF has no frame {source!r} (the cloud's frame); its frames are "
                                 f"{', '.join(samples.frames) or 'none'}; pass --tf-child FRAME")
            try:
                pose = samples.lookup(world_frame or samples.root(source), source, stamp)
            except ValueError as err:
                if "no transform at" not in str(err):
                    raise
                pose = None
        else:
            times, rows, _ = samples
            if not len(times) or np.min(np.abs(times - stamp)) > max_dt:
                pose = None
            else:
                pose = interpolate(times, rows, stamp, max_dt, pose_topic)
        if pose is None:
            report["skipped"] += 1
            continue
        if ext is not None:
            pose = compose(pose, ext)
        report["matched"] += 1
        yield Frame(decode_pointcloud2(m), pose.astype(np.float32), stamp)


def read_bag(path, cloud_topic: str, pose_topic: str, extrinsic=None, tf_child: str | None = None,
             max_dt: float = 0.1, world_frame: str | None = None) -> tuple[list[Frame], dict]:
    """Every frame of a bag (:func:`iter_bag_frames`, collected) and the report counting clouds read, pose samples,
    matched and skipped (no pose within ``max_dt``). A file that is not a bag is a ValueError naming it."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such bag: {path}")
    report: dict = {}
    frames = list(iter_bag_frames(path, cloud_topic, pose_topic, extrinsic, tf_child, max_dt, world_frame, report))
    return frames, report


def write_bag(path, frames: list[Frame], cloud_topic: str = "/camera/depth/points", pose_topic: str = "/odom",
              frame_id: str = "camera_depth_optical_frame") -> Path:
    """Write frames as a ROS 2 bag (sqlite3): PointCloud2 (float32 x, y, z) + Odometry of the sensor frame."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    path = Path(path)
    with Writer(path, version=8) as writer:
        c_cloud = writer.add_connection(cloud_topic, "sensor_msgs/msg/PointCloud2", typestore=ts)
        c_pose = writer.add_connection(pose_topic, "nav_msgs/msg/Odometry", typestore=ts)
        fields = [T["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
        for f in frames:
            ns = int(round(f.stamp * 1e9))
            stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
            pts = np.ascontiguousarray(f.points, np.float32)
            cloud = T["sensor_msgs/msg/PointCloud2"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id), height=1, width=len(pts),
                fields=fields, is_bigendian=False, point_step=12, row_step=12 * len(pts),
                data=pts.view(np.uint8).reshape(-1), is_dense=False)
            q, t = f.pose[:4], f.pose[4:]
            cov = np.zeros(36, np.float64)
            odom = T["nav_msgs/msg/Odometry"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="odom"), child_frame_id=frame_id,
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=float(t[0]), y=float(t[1]), z=float(t[2])),
                        orientation=T["geometry_msgs/msg/Quaternion"](w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3]))),
                    covariance=cov),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                       angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                    covariance=cov))
            writer.write(c_cloud, ns, ts.serialize_cdr(cloud, cloud.__msgtype__))
            writer.write(c_pose, ns, ts.serialize_cdr(odom, odom.__msgtype__))
    return path


# ---------------------------------------------------------------------------------------------------------------
# map output
# ---------------------------------------------------------------------------------------------------------------
def save_map(path, state, params=None) -> Path:
    """Write every layer (world heights for elevation / upper_bound) plus the grid to ``path``, an ``.npz`` at exactly
    that name, atomically (:func:`m4jax._atomic.atomic_path`); returns ``path``."""
    from m4jax.mapping.state import LAYERS

    path = Path(path)
    grid = state.grid()
    arrays = {name: np.asarray(getattr(state, name)) for name in LAYERS}
    arrays["elevation_world"] = np.asarray(state.world_elevation())
    arrays["upper_bound_world"] = np.where(arrays["is_upper_bound"] > 0, arrays["upper_bound"] + float(state.center_z), np.nan)
    arrays.update(resolution=np.float64(grid.resolution), origin=np.asarray(grid.origin), center_z=np.float64(state.center_z))
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)
    return path


def save_png(path, state, truth=None) -> Path:
    """Elevation (and, with ``truth`` ``(H, W)`` on the same grid, the error) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = state.grid()
    elev = np.asarray(state.world_elevation())
    extent = (grid.origin[0], grid.origin[0] + grid.size[0], grid.origin[1], grid.origin[1] + grid.size[1])
    n = 2 if truth is not None else 1
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 5), squeeze=False)
    im = axes[0, 0].imshow(elev, origin="lower", extent=extent, cmap="terrain")
    axes[0, 0].set_title("elevation (m); white = unknown")
    fig.colorbar(im, ax=axes[0, 0])
    if truth is not None:
        err = elev - truth
        lim = max(float(np.nanquantile(np.abs(err), 0.99)) if np.isfinite(err).any() else 0.01, 1e-3)
        im = axes[0, 1].imshow(err, origin="lower", extent=extent, cmap="coolwarm", vmin=-lim, vmax=lim)
        axes[0, 1].set_title("map - truth (m)")
        fig.colorbar(im, ax=axes[0, 1])
    for ax in axes[0]:
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def frames_iter(frames: list[Frame]) -> Iterator[Frame]:
    yield from frames

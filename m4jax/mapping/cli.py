"""``m4jax map``: build an elevation map from simulated cameras over a scenario, a ROS bag or an npz sequence.

    m4jax map --scenario hilly --json
    m4jax map --bag run.bag --cloud-topic /camera/depth/points --pose-topic /odom --out out/run_map
    m4jax map --sequence clouds.npz
    m4jax map --cloud scan.ply --json
    m4jax map --config parameters.yaml --bag run_bag --pose-topic /tf --dump-config

Writes ``OUT.npz`` (all layers + grid, see :func:`m4jax.mapping.io.save_map`) and ``OUT.png``; with ``--bag-out``
also a rosbag2 (MCAP) folder with the map as ``grid_map_msgs/GridMap`` (layers ``elevation``, ``variance``,
``is_valid``, as elevation_mapping_cupy publishes them).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Literal

import numpy as np

from m4jax import _exit
from m4jax.grid import GridSpec
from m4jax.mapping.io import read_npz_sequence, save_map, save_png, usable_frames
from m4jax.mapping.simulate import SimConfig, map_metrics, map_terrain, scenario_params, truth_on
from m4jax.mapping.state import MapParams, init_state, move_to
from m4jax.mapping.update import update
from m4jax.sensors.camera import DepthCamera, height_at
from m4jax.terrain import Terrain


@dataclasses.dataclass
class MapArgs:
    """Build an elevation map and report its accuracy, coverage and speed."""

    scenario: str | None = None
    """Scenario name (hilly, step, enclosure, maze): drive simulated cameras over it."""
    bag: Path | None = None
    """ROS 1 ``.bag`` or ROS 2 bag folder / ``.db3`` / ``.mcap`` with PointCloud2 + poses."""
    sequence: Path | None = None
    """An npz cloud sequence (format in ``m4jax.mapping.io``)."""
    cloud: Path | None = None
    """One PLY or PCD cloud. A PCD with a VIEWPOINT other than the identity holds sensor-frame points seen from that
    pose; otherwise the points are world-frame and fuse as seen from 1 m above their highest point (raise
    --params max_range for clouds wider than 10 m)."""
    drop_nonfinite: bool = False
    """--cloud: drop points with NaN/inf coordinates instead of refusing the file."""
    cloud_topic: str = "/camera/depth/points"
    pose_topic: str = "/odom"
    """Odometry, PoseStamped or TFMessage topic (/tf, with /tf_static) giving the pose of the cloud's frame (or of
    the body, with --extrinsic); poses are interpolated to each cloud's stamp."""
    tf_child: str | None = None
    """TF poses: the frame whose pose is looked up (default: each cloud's frame_id)."""
    world_frame: str | None = None
    """TF poses: the frame the map is built in (default: the root of the TF tree)."""
    max_dt: float = 0.1
    """Bag poses: a cloud farther than this (s) from the pose samples is skipped."""
    extrinsic: tuple[float, float, float, float, float, float, float] | None = None
    """Pose-frame to sensor transform, in --pose-order, if the poses are of the body."""
    pose_order: Literal["wxyz", "ros"] = "wxyz"
    """Order of --extrinsic and of a --sequence file's poses: wxyz = qw qx qy qz x y z; ros = x y z qx qy qz qw."""
    out: Path = Path("out/map")
    """Output stem: writes OUT.npz and OUT.png."""
    json: bool = False
    """Print the metrics as one JSON object."""
    resolution: float = 0.04
    """Map cell size (m)."""
    window: float | None = None
    """Robot-centric square window of this size (m) that follows the sensor; default: one map over everything."""
    trajectory: str = "line"
    """Simulation path: line (start to goal) or sweep (lawnmower over the terrain)."""
    step: float = 0.25
    """Simulation: metres between frames."""
    camera_width: int = 212
    camera_height: int = 120
    noise: float = 0.001
    """Simulated depth sigma coefficient: sigma = noise * z**2 (m)."""
    fly_height: float = 0.0
    """Simulation: fly this high above the terrain and add the down camera."""
    noise_factor: float = 0.05
    """Recorded data: point variance = noise_factor * depth**noise_power (elevation_mapping_cupy's model)."""
    noise_power: float = 2.0
    max_cells: int = 4_000_000
    """Refuse maps larger than this many cells (fit-to-data maps of long recordings)."""
    seed: int = 0
    frame_id: str = "map"
    """Frame of the map written by --bag-out."""
    bag_out: Path | None = None
    """Also write the map as a grid_map_msgs/GridMap in this rosbag2 (MCAP) folder."""
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    """Further MapParams fields by name (a --config file's `params:` section or elevation_mapping_cupy keys)."""
    config: Path | None = None
    """YAML file of these options, or elevation_mapping_cupy's parameters.yaml; flags override it."""
    dump_config: bool = False
    """Print the effective configuration (options and mapping parameters) as YAML and exit."""


def _map_params(args: MapArgs, **kw) -> MapParams:
    """MapParams of the options plus ``--config``'s ``params``; an unknown name is a ValueError listing the known."""
    fields = {f.name for f in dataclasses.fields(MapParams)}
    unknown = sorted(set(args.params) - fields)
    if unknown:
        raise ValueError(f"unknown mapping parameter(s) {unknown}; MapParams has {', '.join(sorted(fields))}")
    base = dict(resolution=args.resolution, noise_factor=args.noise_factor, noise_power=args.noise_power)
    return MapParams(**{**base, **args.params, **kw})


def _fit_params(frames, args: MapArgs) -> tuple[MapParams, tuple[float, float, float]]:
    """A map covering every point of every cloud (plus 0.5 m), or the robot-centric window."""
    import itertools

    it = iter(frames())
    first_frame = next(it, None)
    if first_frame is None:
        raise ValueError("no clouds with a usable pose in the recording")
    frames = itertools.chain([first_frame], it)
    first = first_frame.pose[4:].astype(float)
    if args.window is not None:
        n = int(round(args.window / args.resolution))
        return _map_params(args, shape=(n, n)), tuple(first)
    import jaxlie

    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for f in frames:
        pts = f.points[np.isfinite(f.points).all(1)]
        pts = pts[np.linalg.norm(pts, axis=1) <= MapParams.max_range]
        if len(pts) == 0:
            continue
        w = np.asarray(jaxlie.SE3(f.pose).apply(pts))[:, :2]
        lo, hi = np.minimum(lo, w.min(0)), np.maximum(hi, w.max(0))
    if not np.isfinite(lo).all():
        raise ValueError("no finite points within range in the recording")
    lo, hi = lo - 0.5, hi + 0.5
    shape = (int(math.ceil((hi[1] - lo[1]) / args.resolution)), int(math.ceil((hi[0] - lo[0]) / args.resolution)))
    if shape[0] * shape[1] > args.max_cells:
        raise ValueError(f"the data spans {shape} cells at {args.resolution} m (> --max-cells {args.max_cells}); "
                         "use --window or a coarser --resolution")
    center = ((lo + hi) / 2).tolist()
    return _map_params(args, shape=shape), (center[0], center[1], float(first[2]))


def _map_recorded(frames, args: MapArgs):
    """Map the frames of ``frames()`` (a function returning a fresh iterable: a bag is streamed twice, once to fit
    the map's extent and once to fuse)."""
    params, center = _fit_params(frames, args)
    state = init_state(params, center=center)
    t_update, t_first, n_points, n = 0.0, 0.0, 0, 0
    import jax

    for i, f in enumerate(frames()):
        n += 1
        if args.window is not None:
            state = move_to(state, f.pose[4:], params)
        t0 = time.perf_counter()
        state = update(state, f.points, f.pose, params, stamp=f.stamp)
        jax.block_until_ready(state.elevation)
        if i == 0:  # compiles
            t_first = time.perf_counter() - t0
        else:
            t_update += time.perf_counter() - t0
            n_points += len(f.points)
    return state, {"frames": n, "clouds": n, "points_timed": n_points, "update_s": t_update,
                   "first_update_s": t_first, "points_per_s": n_points / max(t_update, 1e-9)}


def _parse(argv: list[str]) -> MapArgs:
    """MapArgs from the command line over a ``--config`` file (m4jax keys or elevation_mapping_cupy's)."""
    from m4jax.interop import config

    default = MapArgs()
    path = config.config_path(argv)
    if path is not None:
        try:
            data, skipped = config.translate_em_cupy(config.load_yaml(path))
            default = config.apply(default, data, str(path))
        except FileNotFoundError as err:
            raise _exit.CliError(_exit.NO_INPUT, str(err)) from None
        except ValueError as err:
            raise _exit.CliError(_exit.DATA, str(err)) from None
        if skipped:
            print(f"m4jax map: note: {path}: skipped elevation_mapping_cupy key(s) with no m4jax counterpart: "
                  f"{', '.join(skipped)}", file=sys.stderr)
    return _exit.parse(MapArgs, argv, prog="m4jax map", default=default)


def main(argv: list[str] | None = None) -> int:
    """``m4jax map``; exit codes as documented in :mod:`m4jax._exit`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return _exit.run("m4jax map", lambda: _main(_parse(argv)))


def _dump(args: MapArgs) -> str:
    from m4jax.interop import config

    out = config.to_plain(args)
    for k in ("config", "dump_config"):
        out.pop(k, None)
    out["params"] = config.to_plain(_map_params(args))
    out["params"].pop("shape", None)
    import yaml

    return yaml.safe_dump(out, sort_keys=False)


def _recorded_frames(args: MapArgs, report: dict):
    """``(frames factory, truth terrain or None)`` of a --bag, --sequence or --cloud source."""
    from m4jax.interop.poses import to_wxyz_xyz
    from m4jax.mapping.io import Frame, iter_bag_frames

    if args.bag is not None:
        if not args.bag.exists():
            raise FileNotFoundError(f"no such bag: {args.bag}")
        ext = None if args.extrinsic is None else to_wxyz_xyz(args.extrinsic, args.pose_order)

        def frames():
            for f in iter_bag_frames(args.bag, args.cloud_topic, args.pose_topic, extrinsic=ext, tf_child=args.tf_child,
                                     max_dt=args.max_dt, world_frame=args.world_frame, report=report):
                keep, bad = usable_frames([f])
                report["skipped_bad_pose"] = report.get("skipped_bad_pose", 0) + bad
                yield from keep
        return frames, None
    if args.cloud is not None:
        from m4jax.interop.clouds import IDENTITY_POSE, read_cloud

        c = read_cloud(args.cloud, drop_nonfinite=args.drop_nonfinite)
        report.update(points=len(c.points), dropped_nonfinite=c.dropped)
        pose, pts = np.asarray(c.pose, np.float64), c.points
        if np.allclose(pose, IDENTITY_POSE):  # world-frame points: fuse them as seen from 1 m above their top
            top = np.array([*pts[:, :2].mean(axis=0), pts[:, 2].max() + 1.0])
            pose, pts = np.array([1.0, 0, 0, 0, *top]), (pts - top).astype(np.float32)
        one = [Frame(pts, pose.astype(np.float32), 0.0)]
        return (lambda: one), None
    seq, truth_src = read_npz_sequence(args.sequence)
    if args.pose_order != "wxyz":
        seq = [dataclasses.replace(f, pose=to_wxyz_xyz(f.pose, args.pose_order).astype(np.float32)) for f in seq]
    seq, skipped = usable_frames(seq)
    report["skipped_bad_pose"] = skipped
    terrain = None
    if truth_src:
        g = truth_src["grid"]
        terrain = Terrain("sequence truth", truth_src["height"], g, g.center, g.center)
    return (lambda: seq), terrain


def _main(args: MapArgs) -> int:
    if args.dump_config:
        with _exit.usage():
            print(_dump(args), end="")
        return _exit.OK
    sources = [s for s in (args.scenario, args.bag, args.sequence, args.cloud) if s is not None]
    if len(sources) != 1:
        raise _exit.CliError(_exit.USAGE, "give exactly one of --scenario, --bag, --sequence or --cloud")
    with _exit.usage():
        GridSpec(args.resolution, (1, 1))  # --resolution: a number of metres in the accepted range
        for name in ("step", "noise_factor", "noise_power", "noise", "fly_height", "max_dt"):
            v = float(getattr(args, name))
            if not math.isfinite(v) or v < 0 or (name == "step" and v <= 0):
                raise ValueError(f"--{name.replace('_', '-')} must be finite and {'> 0' if name == 'step' else '>= 0'}, got {v!r}")
        if args.window is not None and not (math.isfinite(args.window) and args.window >= 2 * args.resolution):
            raise ValueError(f"--window must be a finite size >= 2 cells ({2 * args.resolution:g} m), got {args.window!r}")
        _map_params(args)
    npz_out, png_out = args.out.with_suffix(".npz"), args.out.with_suffix(".png")
    _exit.check_output(npz_out, "--out")
    _exit.check_output(png_out, "--out")
    if args.bag_out is not None:
        from m4jax.interop.bag import check_bag_target

        _exit.check_output_dir(args.bag_out.parent, "--bag-out")
        try:
            check_bag_target(args.bag_out)
        except ValueError as err:
            raise _exit.CliError(_exit.IO, f"--bag-out {err}") from None
    terrain: Terrain | None = None
    report: dict = {}
    if args.scenario is not None:
        from m4jax.terrain.scenarios import SCENARIOS, scenario

        if args.scenario not in SCENARIOS:
            raise _exit.CliError(_exit.USAGE, f"unknown scenario {args.scenario!r}; choose from {', '.join(SCENARIOS)}")
        terrain = scenario(args.scenario)
        with _exit.usage():
            cam = DepthCamera(width=args.camera_width, height=args.camera_height, noise_coeff=args.noise)
            cfg = SimConfig(trajectory=args.trajectory, step_m=args.step, fly_height=args.fly_height, camera=cam, seed=args.seed)
            params = scenario_params(terrain, args.resolution, args.window, cam)
        state, stats = map_terrain(terrain, cfg, params, window=args.window is not None)
    else:
        with _exit.data():
            frames, terrain = _recorded_frames(args, report)
            try:
                state, stats = _map_recorded(frames, args)
            except ValueError as err:
                if "no clouds with a usable pose" in str(err):
                    raise ValueError(f"no clouds with a usable pose ({report or 'sequence'})") from None
                raise
        skipped = report.pop("skipped_bad_pose", 0)
        if skipped:
            print(f"m4jax map: warning: skipped {skipped} cloud(s) whose pose is not finite", file=sys.stderr)
        stats["skipped_bad_pose"] = skipped
    metrics = {**map_metrics(state, terrain), **stats, **({"bag": report} if args.bag is not None else {}),
               **({"cloud": report} if args.cloud is not None else {})}
    metrics["map_shape"] = list(state.shape)
    metrics["resolution_m"] = state.resolution
    npz = save_map(npz_out, state)
    png = save_png(png_out, state, truth_on(state, terrain) if terrain is not None else None)
    metrics["files"] = [str(npz), str(png)]
    if args.bag_out is not None:
        from m4jax.interop.bag import BagWriter
        from m4jax.interop.gridmap import to_message

        valid = np.asarray(state.is_valid) > 0.5
        layers = {"elevation": np.where(valid, np.asarray(state.world_elevation()), np.nan),
                  "variance": np.asarray(state.variance), "is_valid": valid.astype(np.float32)}
        with BagWriter(args.bag_out) as bag:
            bag.write("/m4jax/elevation_map_raw", 0.0, to_message(layers, state.grid(), args.frame_id, 0.0,
                                                                   basic_layers=("elevation",)))
        metrics["files"].append(str(args.bag_out))
    if args.json:
        print(json.dumps(metrics, indent=None, sort_keys=True, default=float))
    else:
        for k, v in metrics.items():
            print(f"{k:>22}: {v:.6g}" if isinstance(v, float) else f"{k:>22}: {v}")
    return 0


__all__ = ["MapArgs", "main", "height_at"]

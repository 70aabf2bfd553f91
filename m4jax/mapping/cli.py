"""``m4jax map``: build an elevation map from simulated cameras over a scenario, a ROS bag or an npz sequence.

    m4jax map --scenario hilly --json
    m4jax map --bag run.bag --cloud-topic /camera/depth/points --pose-topic /odom --out out/run_map
    m4jax map --sequence clouds.npz

Writes ``OUT.npz`` (all layers + grid, see :func:`m4jax.mapping.io.save_map`) and ``OUT.png``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from m4jax import _exit
from m4jax.grid import GridSpec
from m4jax.mapping.io import read_bag, read_npz_sequence, save_map, save_png, usable_frames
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
    cloud_topic: str = "/camera/depth/points"
    pose_topic: str = "/odom"
    """Odometry, PoseStamped or TFMessage topic giving the pose of the cloud's frame (or of the body, with --extrinsic)."""
    extrinsic: tuple[float, float, float, float, float, float, float] | None = None
    """Pose-frame to sensor transform as qw qx qy qz x y z, if the poses are of the body."""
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


def _fit_params(frames, args: MapArgs) -> tuple[MapParams, tuple[float, float, float]]:
    """A map covering every point of every cloud (plus 0.5 m), or the robot-centric window."""
    base = dict(resolution=args.resolution, noise_factor=args.noise_factor, noise_power=args.noise_power)
    first = frames[0].pose[4:].astype(float)
    if args.window is not None:
        n = int(round(args.window / args.resolution))
        return MapParams(shape=(n, n), **base), tuple(first)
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
    return MapParams(shape=shape, **base), (center[0], center[1], float(first[2]))


def _map_recorded(frames, args: MapArgs):
    params, center = _fit_params(frames, args)
    state = init_state(params, center=center)
    t_update, t_first, n_points = 0.0, 0.0, 0
    import jax

    for i, f in enumerate(frames):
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
    return state, {"frames": len(frames), "clouds": len(frames), "points_timed": n_points, "update_s": t_update,
                   "first_update_s": t_first, "points_per_s": n_points / max(t_update, 1e-9)}


def main(argv: list[str] | None = None) -> int:
    """``m4jax map``; exit codes as documented in :mod:`m4jax._exit`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return _exit.run("m4jax map", lambda: _main(_exit.parse(MapArgs, argv, prog="m4jax map")))


def _main(args: MapArgs) -> int:
    sources = [s for s in (args.scenario, args.bag, args.sequence) if s is not None]
    if len(sources) != 1:
        raise _exit.CliError(_exit.USAGE, "give exactly one of --scenario, --bag or --sequence")
    with _exit.usage():
        GridSpec(args.resolution, (1, 1))  # --resolution: a number of metres in the accepted range
        for name in ("step", "noise_factor", "noise_power", "noise", "fly_height"):
            v = float(getattr(args, name))
            if not math.isfinite(v) or v < 0 or (name == "step" and v <= 0):
                raise ValueError(f"--{name.replace('_', '-')} must be finite and {'> 0' if name == 'step' else '>= 0'}, got {v!r}")
        if args.window is not None and not (math.isfinite(args.window) and args.window >= 2 * args.resolution):
            raise ValueError(f"--window must be a finite size >= 2 cells ({2 * args.resolution:g} m), got {args.window!r}")
    npz_out, png_out = args.out.with_suffix(".npz"), args.out.with_suffix(".png")
    _exit.check_output(npz_out, "--out")
    _exit.check_output(png_out, "--out")
    terrain: Terrain | None = None
    report: dict = {}
    skipped = 0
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
            if args.bag is not None:
                frames, report = read_bag(args.bag, args.cloud_topic, args.pose_topic, extrinsic=args.extrinsic)
                truth_src = None
            else:
                frames, truth_src = read_npz_sequence(args.sequence)
                if truth_src:
                    g = truth_src["grid"]
                    terrain = Terrain("sequence truth", truth_src["height"], g, g.center, g.center)
            frames, skipped = usable_frames(frames)
            if skipped:
                print(f"m4jax map: warning: skipped {skipped} cloud(s) whose pose is not finite", file=sys.stderr)
            if not frames:
                raise ValueError(f"no clouds with a usable pose ({report or 'sequence'}; {skipped} skipped for a bad pose)")
            state, stats = _map_recorded(frames, args)
        stats["skipped_bad_pose"] = skipped
    metrics = {**map_metrics(state, terrain), **stats, **({"bag": report} if report else {})}
    metrics["map_shape"] = list(state.shape)
    metrics["resolution_m"] = state.resolution
    npz = save_map(npz_out, state)
    png = save_png(png_out, state, truth_on(state, terrain) if terrain is not None else None)
    metrics["files"] = [str(npz), str(png)]
    if args.json:
        print(json.dumps(metrics, indent=None, sort_keys=True, default=float))
    else:
        for k, v in metrics.items():
            print(f"{k:>22}: {v:.6g}" if isinstance(v, float) else f"{k:>22}: {v}")
    return 0


__all__ = ["MapArgs", "main", "height_at"]

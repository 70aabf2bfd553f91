"""What the loop knows about the terrain: the ground truth, or a map built from simulated depth cameras.

Cameras. The one camera model of :mod:`m4jax.sensors` (pinhole intrinsics, the mounts of
:data:`m4jax.robot.CAMERA_MOUNTS`, depth noise ``sigma(z) = noise_floor_m + noise_coeff z^2``, seeded) with its
MuJoCo backend (:func:`m4jax.sensors.mujoco_rays.render_depth_mujoco`: ``mj_multiRay`` against geom group 0, the
terrain only): a front camera pitched down, two side cameras and a belly camera. Each returns points in its
optical frame (z forward, x right, y down). The map needs only ``(points, pose7)`` pairs, so any source of those
(e.g. the height-map backend :func:`m4jax.sensors.simulate_cloud`) can stand in for :class:`RayCameras`.

Map. ``--map truth`` hands the planner the terrain itself. ``--map sensed`` fuses the clouds with
``m4jax.mapping.update`` into one fixed window covering the scenario grid (same cells, same origin), and the
planner gets :meth:`SensedMap.height`.

Unknown cells: the policy of :mod:`m4jax.planning.unknown` (``LoopConfig.unknown``; default ``optimistic``,
from drivable ground: wall faces and wall tops are never carried into the unseen space behind a wall, so the
planner assumes unseen ground is drivable, heads into it, and the loop replans as soon as observations
contradict the plan). The robot's own footprint, which the cameras cannot see, is filled the same way.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from m4jax.grid import GridSpec
from m4jax.loop.world import World
from m4jax.planning.unknown import DEFAULT_POLICY, check_policy, closed_to_ground, fill_heights
from m4jax.sensors.camera import DepthCamera, optical_in_body
from m4jax.sensors.mujoco_rays import quat_wxyz, render_depth_mujoco

FRONT = DepthCamera(width=48, height=20, hfov_deg=90.0, vfov_deg=50.0, min_depth=0.1, max_depth=8.0)
"""The loop's front camera: 48 x 20 rays over 90 x 50 deg (a coarse RealSense-like view, quick in C MuJoCo)."""
SIDE = DepthCamera(width=24, height=12, hfov_deg=90.0, vfov_deg=50.0, min_depth=0.1, max_depth=8.0)
"""Each side camera: 24 x 12 rays over 90 x 50 deg."""
DOWN = DepthCamera(width=10, height=10, hfov_deg=90.0, vfov_deg=90.0, min_depth=0.1, max_depth=8.0)
"""The belly camera: 10 x 10 rays over 90 x 90 deg."""


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """The loop's cameras (the one camera model, :class:`m4jax.sensors.DepthCamera`) and their rate."""

    cameras: tuple[tuple[str, DepthCamera], ...] = (("front", FRONT), ("left", SIDE), ("right", SIDE), ("down", DOWN))
    """``(mount name in m4jax.robot.CAMERA_MOUNTS, camera)`` pairs: a wide front camera, two side cameras (together
    ~270 deg of view) and a belly camera for landing."""
    rate_hz: float = 4.0

    @property
    def max_range_m(self) -> float:
        """The farthest depth any camera returns, m."""
        return max(cam.max_depth for _, cam in self.cameras)


class RayCameras:
    """The cameras' MuJoCo backend (:func:`m4jax.sensors.mujoco_rays.render_depth_mujoco`) on the chassis;
    ``capture(world) -> [(points_optical (n, 3), pose7 wxyz_xyz), ...]``, one pair per camera."""

    def __init__(self, cfg: SensorConfig = SensorConfig(), seed: int = 0):
        from m4jax.robot import CAMERA_MOUNTS

        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        for name, _ in cfg.cameras:
            if name not in CAMERA_MOUNTS:
                raise ValueError(f"SensorConfig camera mount {name!r} is not one of {', '.join(CAMERA_MOUNTS)}")
        self._mounts = [(np.asarray(CAMERA_MOUNTS[name][0], np.float64), optical_in_body(*CAMERA_MOUNTS[name][1:]))
                        for name, _ in cfg.cameras]
        self._rays = [cam.pixel_rays() for _, cam in cfg.cameras]

    def capture(self, world: World) -> list[tuple[np.ndarray, np.ndarray]]:
        Rb = world.rotation()
        pb = world.data.xpos[world.chassis]
        out = []
        for (_, cam), (pos, Rc), rays in zip(self.cfg.cameras, self._mounts, self._rays):
            Rw = Rb @ Rc
            origin = pb + Rb @ pos
            depth = render_depth_mujoco(cam, world.model, world.data, Rw, origin, self.rng).reshape(-1)
            hit = np.isfinite(depth)
            pts = rays[hit] * depth[hit, None]
            out.append((pts.astype(np.float32), np.concatenate([quat_wxyz(Rw), origin])))
        return out


class TruthMap:
    """The ground truth, known from the start (``--map truth``)."""

    kind = "truth"

    def __init__(self, height: np.ndarray, grid: GridSpec):
        self.grid = grid
        self._h = np.asarray(height, np.float32)

    def observe(self, world: World, stamp: float) -> np.ndarray:
        return np.zeros((0, 3), np.float32)

    def height(self) -> np.ndarray:
        return self._h

    def known(self) -> np.ndarray:
        return np.ones(self._h.shape, bool)

    def closed(self) -> None:
        """Cells closed to ground modes by the unknown-cell policy: none (every cell is known)."""
        return None


class SensedMap:
    """An elevation map fused from the cameras (``--map sensed``) on the scenario's grid."""

    kind = "sensed"
    connected_sources = False
    """True: inpaint only from the robot's connected drivable ground plus lower ground (tried: hilly and the maze
    then flew, enclosure explored more); False (default): from every observed drivable cell."""
    robot_level_sources = True
    """True (default): while the robot is in its rover posture, inpainting sources are scored against unknowns
    at the robot's ground height (``source_fill`` of :func:`inpaint_ground`); False, or while flying: on the
    nearest-neighbour map."""

    def __init__(self, grid: GridSpec, cameras: RayCameras, ground_z: float = 0.0, low_radius_m: float = 0.6,
                 unknown: str = DEFAULT_POLICY):
        from m4jax.mapping import MapParams, init_state

        if abs(grid.origin[0] / grid.resolution - round(grid.origin[0] / grid.resolution)) > 1e-6 or \
           abs(grid.origin[1] / grid.resolution - round(grid.origin[1] / grid.resolution)) > 1e-6:
            raise ValueError(f"sensed map needs a grid whose origin lies on its cell lattice, got {grid}")
        self.grid = grid
        self.cameras = cameras
        rng = cameras.cfg.max_range_m
        self.params = MapParams(resolution=grid.resolution, shape=grid.shape, max_range=rng, max_ray_length=rng,
                                min_valid_distance=0.15, max_height_range=2.5, ramped_height_c=1.5)
        self.state = init_state(self.params, center=(*grid.center, 0.0))
        if self.state.grid() != grid:
            raise RuntimeError(f"mapping window {self.state.grid()} does not line up with the scenario grid {grid}")
        self.unknown = check_policy(unknown)
        """The unknown-cell policy (:mod:`m4jax.planning.unknown`) of :meth:`height` and :meth:`closed`."""
        self.ground_z = float(ground_z)
        self.low_radius_cells = max(int(round(low_radius_m / grid.resolution)), 1)
        self._cache = None
        self.robot_rc = None
        self.robot_ground_z = None
        """Ground height under the robot (chassis height minus ride height) while it is in its rover posture."""

    def observe(self, world: World, stamp: float) -> np.ndarray:
        """Capture both cameras, fuse them, return the world points (for the run log)."""
        from m4jax.mapping import update

        world_pts = []
        self.robot_rc = tuple(int(v) for v in self.grid.world_to_cell(world.data.qpos[:2]))
        rover = np.abs(world.data.qpos[world.hip_qpos]).max() < 0.1
        self.robot_ground_z = float(world.data.qpos[2] - world.ride_height_m) if rover else None
        for pts, pose7 in self.cameras.capture(world):
            if len(pts) == 0:
                continue
            self.state = update(self.state, pts, pose7, self.params, stamp=stamp)
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, pose7[:4])
            world_pts.append(pts @ R.reshape(3, 3).T + pose7[4:])
        self._cache = None
        return np.concatenate(world_pts).astype(np.float32) if world_pts else np.zeros((0, 3), np.float32)

    def _layers(self):
        if self._cache is None:
            elev = np.asarray(self.state.world_elevation(), np.float64)
            known = np.isfinite(elev)
            ub = np.asarray(self.state.is_upper_bound) > 0.5
            cap = np.where(ub, np.asarray(self.state.upper_bound, np.float64) + float(self.state.center_z), np.nan)
            filled = fill_heights(self.unknown, elev, known, self.grid.resolution, upper_bound=cap,
                                  fallback=self.ground_z,
                                  ground_z=self.robot_ground_z if self.robot_level_sources else None,
                                  robot_rc=self.robot_rc if self.connected_sources else None)
            self._cache = (filled, known)
        return self._cache

    def height(self) -> np.ndarray:
        """``(H, W)`` heights, unknown cells filled by the policy (:func:`m4jax.planning.unknown.fill_heights`)."""
        return self._layers()[0]

    def known(self) -> np.ndarray:
        """``(H, W)`` bool: cells the cameras have observed."""
        return self._layers()[1]

    def closed(self) -> np.ndarray | None:
        """``(H, W)`` bool cells the policy closes to ground modes, or None (:func:`m4jax.planning.unknown.closed_to_ground`)."""
        return closed_to_ground(self.unknown, self._layers()[1])

    def variance(self) -> np.ndarray:
        return np.asarray(self.state.variance, np.float32)

"""What the loop knows about the terrain: the ground truth, or a map built from simulated depth cameras.

Cameras. Two depth cameras on the chassis, ray-cast in C MuJoCo (``mj_multiRay`` against geom group 0, i.e.
the terrain only): a front camera pitched down, and a down camera under the belly. Each returns points in its
optical frame (z forward, x right, y down) with range noise ``sigma = a + b d^2``, seeded. The map needs only
``(points, pose7)`` pairs, so any source of those (e.g. :mod:`m4jax.sensors`) can stand in for :class:`RayCameras`.

Map. ``--map truth`` hands the planner the terrain itself. ``--map sensed`` fuses the clouds with
``m4jax.mapping.update`` into one fixed window covering the scenario grid (same cells, same origin), and the
planner gets :meth:`SensedMap.height`.

Unknown-cell policy (stated, as Nav2's ``allow_unknown``): **optimistic, from drivable ground**. A cell never
observed takes the height of the nearest observed cell that is drivable ground (classical traversability >= 0.5),
capped by the mapper's upper bound where a ray passed over it, and is scored by the same traversability as
observed cells (:func:`inpaint_ground`). Wall faces and wall tops are never carried into the unseen space behind
a wall, so the planner assumes unseen ground is drivable, heads into it, and the loop replans as soon as
observations contradict the plan. The robot's own footprint, which the cameras cannot see, is inpainted the same
way.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from m4jax.grid import GridSpec
from m4jax.loop.world import World
from m4jax.planning.unknown import DEFAULT_POLICY, check_policy, closed_to_ground, fill_heights
from m4jax.robot import CAMERA_GROUP


@dataclasses.dataclass(frozen=True)
class Camera:
    """One ray-cast depth camera: its mount on the chassis and a ``rows`` x ``cols`` grid of rays."""

    name: str
    pos_body: tuple[float, float, float]
    """Optical centre in the chassis frame (m)."""
    pitch_down_rad: float
    """Tilt of the optical axis below the chassis x axis (pi/2 looks straight down)."""
    hfov_rad: float
    vfov_rad: float
    cols: int
    rows: int
    yaw_rad: float = 0.0
    """Optical axis turned left of the chassis x axis (side cameras)."""


FRONT = Camera("front", (0.18, 0.0, 0.06), np.deg2rad(25.0), np.deg2rad(90.0), np.deg2rad(50.0), 48, 20)
LEFT = Camera("left", (0.0, 0.09, 0.06), np.deg2rad(25.0), np.deg2rad(90.0), np.deg2rad(50.0), 24, 12, np.pi / 2)
RIGHT = Camera("right", (0.0, -0.09, 0.06), np.deg2rad(25.0), np.deg2rad(90.0), np.deg2rad(50.0), 24, 12, -np.pi / 2)
DOWN = Camera("down", (0.0, 0.0, -0.08), np.pi / 2, np.deg2rad(90.0), np.deg2rad(90.0), 10, 10)


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """The loop's cameras, their rate, range and range noise."""

    cameras: tuple[Camera, ...] = (FRONT, LEFT, RIGHT, DOWN)
    """A wide front camera, two side cameras (together ~270 deg of view) and a belly camera for landing."""
    rate_hz: float = 4.0
    max_range_m: float = 8.0
    noise_a_m: float = 0.003
    noise_b_per_m: float = 0.0005
    """Range noise sigma = a + b d^2 (m): 1.6 cm at 5 m, a good stereo / ToF camera."""


def _optical_in_body(cam: Camera) -> np.ndarray:
    """Rotation body <- optical (columns: optical x right, y down, z forward)."""
    p, a = cam.pitch_down_rad, cam.yaw_rad
    z = np.array([np.cos(p) * np.cos(a), np.cos(p) * np.sin(a), -np.sin(p)])
    x = np.array([np.sin(a), -np.cos(a), 0.0])
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R.reshape(-1))
    return q


class RayCameras:
    """Depth cameras by ray casting; ``capture(world) -> [(points_optical (n, 3), pose7 wxyz_xyz), ...]``."""

    def __init__(self, cfg: SensorConfig = SensorConfig(), seed: int = 0):
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self._dirs = []
        for cam in cfg.cameras:
            u = np.tan(np.linspace(-cam.hfov_rad / 2, cam.hfov_rad / 2, cam.cols))
            v = np.tan(np.linspace(-cam.vfov_rad / 2, cam.vfov_rad / 2, cam.rows))
            uu, vv = np.meshgrid(u, v)
            d = np.stack([uu, vv, np.ones_like(uu)], -1).reshape(-1, 3)
            self._dirs.append(d / np.linalg.norm(d, axis=1, keepdims=True))
        self._rot = [_optical_in_body(c) for c in cfg.cameras]
        self._group = np.zeros(6, np.uint8)
        self._group[CAMERA_GROUP] = 1

    def capture(self, world: World) -> list[tuple[np.ndarray, np.ndarray]]:
        m, d = world.model, world.data
        Rb = world.rotation()
        pb = d.xpos[world.chassis]
        out = []
        for cam, dirs, Rc in zip(self.cfg.cameras, self._dirs, self._rot):
            Rw = Rb @ Rc
            origin = pb + Rb @ np.asarray(cam.pos_body)
            vec = (dirs @ Rw.T).astype(np.float64)
            n = len(vec)
            dist = np.zeros(n)
            geom = np.zeros(n, np.int32)
            mujoco.mj_multiRay(m, d, origin.astype(np.float64), vec.reshape(-1), self._group, 1, -1, geom, dist, None, n,
                               self.cfg.max_range_m)
            hit = (geom >= 0) & (dist > 0) & (dist <= self.cfg.max_range_m)
            r = dist[hit]
            r = r + self.rng.normal(0.0, 1.0, r.shape) * (self.cfg.noise_a_m + self.cfg.noise_b_per_m * r**2)
            pts = dirs[hit] * r[:, None]
            pose7 = np.concatenate([_quat_wxyz(Rw), origin])
            out.append((pts.astype(np.float32), pose7))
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

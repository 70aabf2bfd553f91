"""The closed loop's physics: ``models/m4.xml`` on a scenario's terrain, in C MuJoCo.

:func:`build_world` takes the robot's spec from :func:`m4jax.robot.spec` and changes it *in memory only*:

* the placeholder height field is resized to the terrain grid (one sample per cell centre, so hfield sample
  ``(r, c)`` sits exactly at ``GridSpec.cell_to_world((r, c))``) and filled with the terrain heights;
* robot geoms move to geom group 3 so the ray-cast cameras (group 0 only) see the terrain, not the robot;
* the physics step is ``WorldConfig.timestep_s`` (0.005 s; the MJCF's 0.01 s is the label rollouts').

Nothing else: damping, friction, motors, masses and the rotors' drag torque are the MJCF's (a test checks it).
``WorldConfig.wheel_damping`` and ``WorldConfig.yaw_torque_m`` override them in memory for experiments only;
both default to ``None`` (the MJCF's value).

The terrain's heights map to the hfield data as ``(height - min) / scale`` with ``scale = max(max - min, 0.05)``
m and the terrain geom at ``z = min`` (convention: :func:`m4jax.robot.terrain_hfield`).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from m4jax import robot
from m4jax.grid import bilinear
from m4jax.robot import (
    FLIGHT_HIP,
    HIP_NAMES,
    HIP_SIGN,
    ROBOT_GROUP,
    ROTOR_SITES,
    SPIN,
    TERRAIN,
    THRUST_NAMES,
    UNDERSIDE_M,
    WHEEL_NAMES,
)
from m4jax.terrain import Terrain


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """Physics settings of the closed loop."""

    timestep_s: float = 0.005
    """Physics step; control runs every ``control_every`` steps."""
    yaw_torque_m: float | None = None
    """Experiment only: rotor drag torque per newton of thrust (m) instead of the MJCF's thrust gear (0.02)."""
    spawn_clearance_m: float = 0.02
    """Wheels start this far above the highest terrain under the footprint."""
    wheel_damping: float | None = None
    """Experiment only: viscous damping of the wheel joints (N m s/rad) instead of the MJCF's 0.02 (which
    dissipates 4 b (v / r)^2 = 9.9 W driving straight at 1 m/s). The labels and nets use the MJCF's value."""


@dataclasses.dataclass
class World:
    """A compiled model on one terrain, with the indices the controllers need."""

    model: mujoco.MjModel
    data: mujoco.MjData
    terrain: Terrain
    hip: np.ndarray
    """Actuator ids of the hips (fl, rl, fr, rr)."""
    wheel: np.ndarray
    thrust: np.ndarray
    rotor_site: np.ndarray
    chassis: int
    """Body id of the chassis (the free body)."""
    terrain_geom: int
    hip_qpos: np.ndarray
    """qpos addresses of the hip joints."""
    mass_kg: float
    wheel_radius_m: float
    thrust_max_N: float
    ride_height_m: float
    """Chassis origin above flat ground with the legs down."""
    spawn_clearance_m: float = 0.02
    """Wheels (or the belly, in the flight posture) start this far above the terrain under the footprint."""

    # --- state readers (world frame) -------------------------------------------------------------------------
    def pose7(self) -> np.ndarray:
        """``(7,)`` x, y, z, qw, qx, qy, qz of the chassis."""
        return np.array(self.data.qpos[:7], dtype=np.float64)

    def rotation(self) -> np.ndarray:
        """``(3, 3)`` world-from-chassis rotation."""
        return self.data.xmat[self.chassis].reshape(3, 3).copy()

    def velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """World linear velocity and body-frame angular velocity of the chassis (free joint convention)."""
        return self.data.qvel[:3].copy(), self.data.qvel[3:6].copy()

    def yaw(self) -> float:
        """Heading of the chassis x axis about world z, rad."""
        r = self.rotation()
        return float(np.arctan2(r[1, 0], r[0, 0]))

    def ground_z(self, xy) -> float:
        """Terrain height under world ``xy`` (:func:`m4jax.grid.bilinear`: between cell centres, clamped to the
        edge cells, in the terrain's dtype)."""
        t = self.terrain
        xy = np.asarray(xy, float)
        return float(bilinear(t.height, t.grid.origin, t.grid.resolution, xy[..., 0], xy[..., 1]))

    def footprint_max_z(self, xy, radius_m: float = 0.4) -> float:
        """Highest terrain within ``radius_m`` of ``xy`` (what the landing legs may touch)."""
        t = self.terrain
        x, y = t.grid.cell_centers()
        near = (x - xy[0]) ** 2 + (y - xy[1]) ** 2 <= radius_m**2
        return float(t.height[near].max()) if near.any() else self.ground_z(xy)


def _spec(terrain: Terrain, cfg: WorldConfig) -> mujoco.MjSpec:
    """The robot's spec on ``terrain`` with the in-memory changes of the module docstring."""
    spec = robot.spec()
    h, w = terrain.height.shape
    res = terrain.grid.resolution
    lo, hi = float(terrain.height.min()), float(terrain.height.max())
    scale = max(hi - lo, 0.05)
    robot.set_terrain(spec, h, w, ((w - 1) * res / 2, (h - 1) * res / 2, scale, 0.1),
                      np.clip((terrain.height.astype(np.float64) - lo) / scale, 0.0, 1.0))
    ground = spec.geom(TERRAIN)
    cx, cy = terrain.grid.center
    ground.pos = [cx, cy, lo]
    for g in spec.geoms:
        if g.name != TERRAIN:
            g.group = ROBOT_GROUP
    if cfg.yaw_torque_m is not None:
        for name, sign in zip(THRUST_NAMES, SPIN):
            spec.actuator(name).gear = [0.0, 0.0, 1.0, 0.0, 0.0, sign * cfg.yaw_torque_m]
    spec.option.timestep = cfg.timestep_s
    if cfg.wheel_damping is not None:
        for name in WHEEL_NAMES:
            j = spec.joint(name)
            damping = np.asarray(j.damping, float).copy()
            damping[0] = float(cfg.wheel_damping)  # the linear (viscous) coefficient only
            j.damping = damping
    return spec


def build_world(terrain: Terrain, cfg: WorldConfig = WorldConfig()) -> World:
    """Compile the M4 on ``terrain`` and drop it at the terrain's start (legs down, wheels just above ground)."""
    m = _spec(terrain, cfg).compile()
    d = mujoco.MjData(m)

    def ids(kind, names):
        out = np.array([mujoco.mj_name2id(m, kind, n) for n in names])
        if (out < 0).any():
            missing = [n for n, i in zip(names, out) if i < 0]
            raise RuntimeError(f"models/m4.xml lacks {missing}; the loop needs {names}")
        return out

    act = mujoco.mjtObj.mjOBJ_ACTUATOR
    world = World(
        model=m, data=d, terrain=terrain,
        hip=ids(act, HIP_NAMES), wheel=ids(act, WHEEL_NAMES), thrust=ids(act, THRUST_NAMES),
        rotor_site=ids(mujoco.mjtObj.mjOBJ_SITE, ROTOR_SITES),
        chassis=int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis")),
        terrain_geom=int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, TERRAIN)),
        hip_qpos=m.jnt_qposadr[ids(mujoco.mjtObj.mjOBJ_JOINT, HIP_NAMES)],
        mass_kg=0.0, wheel_radius_m=0.0, thrust_max_N=0.0, ride_height_m=0.0, spawn_clearance_m=cfg.spawn_clearance_m,
    )
    world.mass_kg = float(m.body_subtreemass[world.chassis])
    wheel_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wheel_fl")
    world.wheel_radius_m = float(m.geom_size[wheel_geom, 0])
    world.thrust_max_N = float(m.actuator_ctrlrange[world.thrust, 1].min())
    mujoco.mj_forward(m, d)
    # Ride height: chassis origin minus the lowest wheel point, legs straight down (qpos = 0 hips).
    wz = d.geom_xpos[wheel_geom, 2]
    world.ride_height_m = float(d.qpos[2] - wz + world.wheel_radius_m)
    reset(world)
    return world


def reset(world: World, start_xy=None, yaw: float | None = None, flight_posture: bool = False) -> None:
    """Put the robot at rest at ``start_xy`` (default: the terrain's start), heading ``yaw`` (default: the goal),
    legs down (rover) or, with ``flight_posture``, folded out as rotors (the drone baseline)."""
    t = world.terrain
    m, d = world.model, world.data
    mujoco.mj_resetData(m, d)
    sx, sy = t.start if start_xy is None else start_xy
    if yaw is None:
        yaw = float(np.arctan2(t.goal[1] - sy, t.goal[0] - sx))
    clearance = world.spawn_clearance_m
    if flight_posture:
        z = world.footprint_max_z((sx, sy)) + UNDERSIDE_M + clearance
        d.qpos[world.hip_qpos] = HIP_SIGN * FLIGHT_HIP
    else:
        z = world.footprint_max_z((sx, sy)) + world.ride_height_m + clearance
    d.qpos[:3] = [sx, sy, z]
    d.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    d.ctrl[:] = 0.0
    mujoco.mj_forward(m, d)

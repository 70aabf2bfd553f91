"""The M4 robot: the one loader of ``models/m4.xml`` and the facts about the robot that code relies on.

:func:`spec` is the only place that reads the MJCF. Users edit the returned ``mujoco.MjSpec`` in memory (the
height field's size and data, solver options, geom groups) and compile it; the file itself is never rewritten.

Layout of the model (checked against the MJCF by the tests):

* Actuators, in ``ctrl`` order: four hip position servos, four wheel velocity servos, four thrust motors, each
  ordered (fl, rl, fr, rr); :data:`HIPS`, :data:`WHEELS`, :data:`THRUST` slice a ``(12,)`` ctrl vector.
* Joints: the free joint ``root`` (qpos 0-6), then per leg the hip hinge and the wheel hinge
  (:data:`HIP_QPOS_ADR`, :data:`WHEEL_QPOS_ADR`).
* Hip angle 0 is the rover posture (legs down); ``HIP_SIGN * FLIGHT_HIP`` is the flight posture (legs outboard,
  wheel axes vertical, the rotors under the wheels pointing up).
* The height field and its geom are both named :data:`TERRAIN`.
"""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np

from m4jax._paths import data_dir

MJCF = "m4.xml"
"""File name of the robot's MJCF under the project's ``models/`` folder."""
TERRAIN = "terrain"
"""Name of the placeholder height field and of the geom that carries it."""

HIP_NAMES = ("hip_fl", "hip_rl", "hip_fr", "hip_rr")
"""Hip joint and hip actuator names (fl, rl, fr, rr)."""
WHEEL_NAMES = ("wheel_fl", "wheel_rl", "wheel_fr", "wheel_rr")
"""Wheel joint, wheel actuator, wheel body and wheel geom names (fl, rl, fr, rr)."""
THRUST_NAMES = ("thrust_fl", "thrust_rl", "thrust_fr", "thrust_rr")
"""Thrust motor names (fl, rl, fr, rr); each pushes along its rotor site's z axis."""
ROTOR_SITES = ("rotor_fl", "rotor_rl", "rotor_fr", "rotor_rr")
"""Sites where the thrust acts (fl, rl, fr, rr)."""

HIPS = slice(0, 4)
"""Hip servos in the ``(12,)`` ctrl vector."""
WHEELS = slice(4, 8)
"""Wheel velocity servos in the ctrl vector."""
THRUST = slice(8, 12)
"""Thrust motors in the ctrl vector."""
HIP_QPOS_ADR = (7, 9, 11, 13)
"""qpos addresses of the hip joints (the free joint takes 0-6, then (hip, wheel) per leg)."""
WHEEL_QPOS_ADR = (8, 10, 12, 14)
"""qpos addresses of the wheel joints."""

HIP_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
"""``(4,)`` sign of the outward fold per leg (fl, rl, fr, rr): left legs fold outward with +angle, right with -angle."""
LEFT = np.array([True, True, False, False])
"""``(4,)`` whether each leg (fl, rl, fr, rr) is on the left side."""
SPIN = np.array([1.0, -1.0, -1.0, 1.0])
"""``(4,)`` rotor drag torque sign about +z per rotor (fl, rl, fr, rr): diagonal pairs spin the same way."""

FLIGHT_HIP = np.pi / 2
"""Hip angle magnitude of the flight posture, rad (the commanded angle is ``HIP_SIGN * FLIGHT_HIP``)."""
UNDERSIDE_M = 0.11
"""Chassis origin above the lowest point of the robot in the flight posture (the belly spheres), m."""
WHEEL_RADIUS_M = 0.09
"""Radius of the wheel spheres, m."""
LEG_LENGTH_M = 0.14
"""Hip axis to wheel centre, m."""

CAMERA_GROUP = 0
"""Geom group that ray-cast cameras see: the terrain only."""
ROBOT_GROUP = 3
"""Geom group the closed loop moves the robot's geoms to, so that cameras do not see the robot."""


ROTOR_RADIUS = "rotor_radius"
"""Name of the MJCF's ``<custom><numeric>`` that holds the propeller radius, m (see :func:`numeric`)."""


def numeric(m: mujoco.MjModel, name: str) -> float:
    """The single value of the compiled model's ``<custom><numeric name=...>`` (e.g. :data:`ROTOR_RADIUS`)."""
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0 or m.numeric_size[i] != 1:
        raise RuntimeError(f"models/{MJCF}: expected one <custom><numeric name={name!r}> with one value")
    return float(m.numeric_data[m.numeric_adr[i]])


def spec() -> mujoco.MjSpec:
    """A fresh ``mujoco.MjSpec`` of ``models/m4.xml``, as the file has it (placeholder height field, all zero)."""
    return mujoco.MjSpec.from_file(str(data_dir("models") / MJCF))


def terrain_hfield(s: mujoco.MjSpec):
    """The spec's height field named :data:`TERRAIN` (a ``mujoco.MjsHField`` to resize and fill).

    Height-field convention (MuJoCo): with ``size = (sx, sy, sz, base)`` and the geom at ``(px, py, pz)``,
    sample ``data[r * ncol + c]`` lies at ``x = px - sx + c * 2 sx / (ncol - 1)``,
    ``y = py - sy + r * 2 sy / (nrow - 1)``, height ``pz + data * sz``; data must lie in [0, 1].
    """
    found = [h for h in s.hfields if h.name == TERRAIN]
    if len(found) != 1:
        raise RuntimeError(f"models/{MJCF}: expected exactly one height field named {TERRAIN!r}, found {len(found)}")
    return found[0]


def set_terrain(s: mujoco.MjSpec, nrow: int, ncol: int, size, data=None):
    """Resize the spec's :data:`TERRAIN` height field in place and return it.

    Args:
        s: a spec from :func:`spec`.
        nrow, ncol: samples along y and x.
        size: MuJoCo's ``(sx, sy, sz, base)``, m (see :func:`terrain_hfield` for where the samples lie).
        data: ``(nrow * ncol,)`` or ``(nrow, ncol)`` row-major sample values in [0, 1]; default all zero.
    """
    hf = terrain_hfield(s)
    hf.nrow, hf.ncol = int(nrow), int(ncol)
    hf.size = [float(v) for v in size]
    hf.userdata = (np.zeros(nrow * ncol) if data is None else np.asarray(data, np.float64).reshape(-1)).tolist()
    return hf


def rotor_radius_m(m: mujoco.MjModel | None = None) -> float:
    """Propeller radius, m: the MJCF's ``<custom><numeric name="rotor_radius">`` (of ``m``, default the MJCF's)."""
    return numeric(spec().compile() if m is None else m, ROTOR_RADIUS)


def ground_physics_sha256(m: mujoco.MjModel | None = None) -> str:
    """A digest of everything in the compiled robot that shapes how it drives: every body's mass, inertia and
    pose, every geom's shape, pose and contact parameters, every joint's range, damping, armature and friction
    loss, and the hip and wheel actuators' gains, biases, gears and ranges (of ``m``, default the MJCF's).

    It leaves out what driving does not depend on (the thrust actuators, custom numbers, the placeholder height
    field, solver options), so labels, nets and energy calibrations made from one ground robot keep matching
    while flight-only details change. Values are rounded to 9 significant digits before hashing.
    """
    m = spec().compile() if m is None else m
    terrain = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, TERRAIN)
    geoms = [i for i in range(m.ngeom) if i != terrain]
    acts = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in (*HIP_NAMES, *WHEEL_NAMES)]
    parts = [
        m.body_mass, m.body_inertia, m.body_pos, m.body_quat, m.body_ipos, m.body_iquat,
        m.geom_type[geoms], m.geom_size[geoms], m.geom_pos[geoms], m.geom_quat[geoms], m.geom_friction[geoms],
        m.geom_solref[geoms], m.geom_solimp[geoms], m.geom_condim[geoms], m.geom_contype[geoms],
        m.geom_conaffinity[geoms], m.geom_margin[geoms], m.geom_bodyid[geoms],
        m.jnt_type, m.jnt_range, m.jnt_axis, m.jnt_pos, m.dof_damping, m.dof_armature, m.dof_frictionloss,
        m.actuator_gainprm[acts], m.actuator_biasprm[acts], m.actuator_gear[acts], m.actuator_ctrlrange[acts],
        m.actuator_forcerange[acts], m.actuator_trnid[acts],
    ]
    h = hashlib.sha256()
    for a in parts:
        x = np.asarray(a, np.float64)
        h.update(str(x.shape).encode())
        h.update(np.array([float(f"{v:.9g}") for v in x.ravel()]).tobytes())
    return h.hexdigest()

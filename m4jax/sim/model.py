"""Loading ``models/m4.xml`` and sizing its height field for label rollouts.

The MJCF ships a placeholder height field; :func:`load_model` rewrites its ``nrow``/``ncol``/``size`` so that
height samples sit exactly ``resolution`` metres apart, centred on the world origin, and applies the solver
settings that decide MJX speed (iterations, line-search iterations, timestep).

Height-field convention (MuJoCo): sample ``data[r * ncol + c]`` sits at
``x = -size_x + c * 2 size_x / (ncol - 1)``, ``y = -size_y + r * 2 size_y / (nrow - 1)`` and its height is
``data * size_z``. We use ``size_z = 1`` so ``hfield_data`` holds metres directly (values must be >= 0).
"""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np

from m4jax._paths import data_dir

# Actuator layout of models/m4.xml (ctrl vector order).
HIPS = slice(0, 4)
WHEELS = slice(4, 8)
THRUST = slice(8, 12)
# Hip sign: left legs fold outward with +angle, right legs with -angle (fl, rl, fr, rr).
HIP_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
WHEEL_RADIUS_M = 0.09
LEG_LENGTH_M = 0.14
HIP_QPOS_ADR = (7, 9, 11, 13)  # free joint 7, then (hip, wheel) per leg
WHEEL_QPOS_ADR = (8, 10, 12, 14)


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Physics settings of a label rollout. Hashable (static under jit)."""

    hfield_cells: int = 48
    """Height-field samples per side. The robot starts at the centre; 48 x 0.05 m covers +-1.175 m."""
    resolution_m: float = 0.05
    """Spacing of height samples, metres."""
    timestep_s: float = 0.01
    """Physics step. 0.01 s is stable with implicitfast + wheel armature (checked against 0.002 s)."""
    iterations: int = 4
    """Constraint solver iterations. Playground uses 1, but this model blows up below 3 (C MuJoCo and MJX
    alike); 4 agrees with the converged solver (100/50) on 99.7 % of generated-terrain labels."""
    ls_iterations: int = 4
    """Line-search iterations."""
    belly_spheres: bool = True
    """Whether the two belly spheres collide with the ground (catch high-centring)."""

    @property
    def half_extent_m(self) -> float:
        return 0.5 * self.resolution_m * (self.hfield_cells - 1)


def _xml(cfg: ModelConfig) -> str:
    text = (data_dir("models") / "m4.xml").read_text()
    n, s = cfg.hfield_cells, cfg.half_extent_m
    text, k = re.subn(
        r'<hfield name="terrain"[^>]*/>', f'<hfield name="terrain" nrow="{n}" ncol="{n}" size="{s!r} {s!r} 1.0 0.1"/>', text
    )
    if k != 1:
        raise RuntimeError("models/m4.xml: expected exactly one <hfield name=\"terrain\" .../> element")
    return text


def load_model(cfg: ModelConfig = ModelConfig()) -> mujoco.MjModel:
    """The M4 model with the height field and solver configured by ``cfg`` (height data all zero)."""
    if cfg.hfield_cells < 8 or cfg.resolution_m <= 0:
        raise ValueError(f"ModelConfig needs hfield_cells >= 8 and resolution_m > 0, got {cfg}")
    m = mujoco.MjModel.from_xml_string(_xml(cfg))
    m.opt.timestep = cfg.timestep_s
    m.opt.iterations = cfg.iterations
    m.opt.ls_iterations = cfg.ls_iterations
    if not cfg.belly_spheres:
        for name in ("belly_front", "belly_rear"):
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            m.geom_contype[gid] = 0
    m.hfield_data[:] = 0.0
    return m


def hfield_xy(cfg: ModelConfig) -> np.ndarray:
    """``(n,)`` coordinates of the height samples along x (and y), metres, in the height-field frame."""
    return (np.arange(cfg.hfield_cells) - 0.5 * (cfg.hfield_cells - 1)) * cfg.resolution_m

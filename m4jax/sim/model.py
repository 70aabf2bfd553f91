"""The M4 model for label rollouts: ``models/m4.xml`` with its height field sized by a :class:`ModelConfig`.

:func:`load_model` takes the robot's spec from :func:`m4jax.robot.spec`, sets the height field's
``nrow``/``ncol``/``size`` so that height samples sit exactly ``resolution_m`` metres apart, centred on the world
origin, and applies the solver settings that decide MJX speed (iterations, line-search iterations, timestep).

Height-field convention (MuJoCo): sample ``data[r * ncol + c]`` sits at
``x = -size_x + c * 2 size_x / (ncol - 1)``, ``y = -size_y + r * 2 size_y / (nrow - 1)`` and its height is
``data * size_z``. ``size_z = 1`` here, so ``hfield_data`` holds metres directly (values must be >= 0).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from m4jax import robot


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Physics settings of a label rollout. Hashable (static under jit)."""

    hfield_cells: int = 48
    """Height-field samples per side. The robot starts at the centre; 48 x 0.05 m covers +-1.175 m."""
    resolution_m: float = 0.05
    """Spacing of height samples, metres."""
    timestep_s: float = 0.01
    """Physics step, s; 0.01 s is stable with implicitfast and the wheel armature."""
    iterations: int = 4
    """Constraint solver iterations. The model is unstable below 3 (C MuJoCo and MJX alike); with 4, labels agree
    with the converged solver's (100/50 iterations) on 99.7 % of generated terrains."""
    ls_iterations: int = 4
    """Line-search iterations."""
    belly_spheres: bool = True
    """Whether the two belly spheres collide with the ground (catch high-centring)."""

    @property
    def half_extent_m(self) -> float:
        """Half the side of the height field, m: the outermost samples sit at +-this."""
        return 0.5 * self.resolution_m * (self.hfield_cells - 1)


def load_model(cfg: ModelConfig = ModelConfig()) -> mujoco.MjModel:
    """The M4 model with the height field and solver configured by ``cfg`` (height data all zero).

    The height field has ``cfg.hfield_cells`` x ``cfg.hfield_cells`` samples, ``size = (e, e, 1, 0.1)`` with
    ``e = cfg.half_extent_m``; without ``cfg.belly_spheres`` the belly spheres do not collide.
    """
    if cfg.hfield_cells < 8 or cfg.resolution_m <= 0:
        raise ValueError(f"ModelConfig needs hfield_cells >= 8 and resolution_m > 0, got {cfg}")
    spec = robot.spec()
    n, s = cfg.hfield_cells, cfg.half_extent_m
    robot.set_terrain(spec, n, n, (s, s, 1.0, 0.1))
    m = spec.compile()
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

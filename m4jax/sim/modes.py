"""Ground locomotion modes as data: a posture (hip angles) and a forward command.

Adding a mode is adding a row to :data:`MODES`. Each mode is an open-loop posture held by the hip position
servos plus equal wheel-speed commands on both sides (the forward command of the label recipe).

* ``drive``  - rover posture, legs straight down (the thesis's driving mode).
* ``crouch`` - legs splayed 45 deg outward: lower body, wider track, less ground clearance. The sphere wheels
  then spin about an axis tilted 45 deg, so the wheel speed is raised by 1/cos(45 deg) for the same ground speed.

Not modes here: segway/balance (it needs a balancing feedback controller on pitch) and flight (the thrust
actuators exist in the model, but flight ignores the ground, so it needs no traversability labels).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from m4jax.robot import CROUCH_HIP, HIP_SIGN, HIPS, LEG_LENGTH_M, THRUST, WHEEL_RADIUS_M, WHEELS


@dataclasses.dataclass(frozen=True)
class GroundMode:
    """One ground posture with a constant forward command."""

    name: str
    """Identifier, matching m4jax.planning.modes where the mode exists there (``"drive"``)."""
    hip_rad: float
    """Outward fold of every hip (0 = legs down, pi/2 = flight posture)."""
    speed_mps: float = 0.4
    """Commanded forward ground speed."""

    def wheel_rad_s(self) -> float:
        """Wheel spin that gives ``speed_mps`` on flat ground with the wheel axis tilted by ``hip_rad``."""
        return self.speed_mps / (WHEEL_RADIUS_M * np.cos(self.hip_rad))

    def ride_height_m(self) -> float:
        """Height of the chassis origin above flat ground in this posture."""
        return LEG_LENGTH_M * np.cos(self.hip_rad) + WHEEL_RADIUS_M


MODES: dict[str, GroundMode] = {
    "drive": GroundMode("drive", hip_rad=0.0),
    "crouch": GroundMode("crouch", hip_rad=CROUCH_HIP),
}


def get_mode(name: str) -> GroundMode:
    """The :class:`GroundMode` called ``name`` in :data:`MODES` (``KeyError`` naming the choices otherwise)."""
    try:
        return MODES[name]
    except KeyError:
        raise ValueError(f"unknown mode {name!r}; label modes are {sorted(MODES)}") from None


def mode_ctrl(mode: GroundMode, nu: int = 12) -> np.ndarray:
    """The constant ``(nu,)`` control vector of ``mode``: hips at the posture, wheels forward, no thrust."""
    ctrl = np.zeros(nu)
    ctrl[HIPS] = HIP_SIGN * mode.hip_rad
    ctrl[WHEELS] = mode.wheel_rad_s()
    ctrl[THRUST] = 0.0
    return ctrl

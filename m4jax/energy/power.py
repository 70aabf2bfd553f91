"""Electrical power of the M4 from its actuators' state: DC motors, rotors by momentum theory, avionics.

Pure functions of numbers (no MuJoCo): the loop's meter (:class:`m4jax.loop.metrics.EnergyMeter`) feeds them
MuJoCo's actuator forces and velocities. Every parameter and its source or reason: ``docs/energy.md``.

* **Wheel and hip motors** (:class:`DCMotor`): a joint torque ``tau`` and speed ``w`` at the joint, behind a
  gearbox of ratio ``N`` (motor torque ``tau / N``, motor speed ``N w``), draw the current ``I = tau / (N Kt)``
  and the electrical power ``tau w + I^2 R`` (``torque x speed`` plus copper loss), divided by the motor
  driver's efficiency. **No regeneration**: a motor that is braked (``tau w + I^2 R < 0``) draws 0, the
  energy it gives back is burnt. The gearbox's own losses are the MJCF's joint damping (MuJoCo dissipates
  them in the joint, so the actuator's torque already pays for them).
* **Rotors** (:class:`Rotor`): momentum theory. Ideal induced power for thrust ``T`` over a disk of area ``A``
  at axial climb speed ``v_c >= 0`` is ``T (v_c / 2 + sqrt(v_c^2 / 4 + T / (2 rho A)))``; at ``v_c = 0``
  (hover) ``T^1.5 / sqrt(2 rho A)``. In descent momentum theory does not hold (vortex ring state) and the
  hover value is used. Electrical = ideal / (figure of merit x motor efficiency x ESC efficiency).
* **Avionics**: a constant load in every mode (computer, sensors, radios).

Two parameter sets (:func:`params`): ``physical`` (the default) and ``thesis``, which ignores the actuators and
charges the thesis's constant power per mode (drive 1 W, fly 60 W, morph 30 W), so that table 4.1 can still be
compared.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

RHO_AIR = 1.225
"""Air density at sea level, ISA, kg/m^3."""


@dataclasses.dataclass(frozen=True)
class DCMotor:
    """A brushed (or field-oriented BLDC) DC motor behind a gearbox, driving one joint."""

    kt_Nm_per_A: float
    """Motor torque constant (= back-EMF constant in SI units, V s/rad)."""
    resistance_ohm: float
    """Winding resistance (phase-to-phase for a BLDC)."""
    gear_ratio: float
    """Motor turns per joint turn: joint torque = ``gear_ratio`` x motor torque."""
    driver_efficiency: float = 1.0
    """Motor driver (H-bridge / ESC) efficiency: battery power = motor input power / this."""

    def current_A(self, tau):
        """Motor current for joint torque ``tau`` (N m), A (signed)."""
        return np.asarray(tau, float) / (self.gear_ratio * self.kt_Nm_per_A)

    def electrical_W(self, tau, w):
        """Battery power for joint torque ``tau`` (N m) at joint speed ``w`` (rad/s), W; no regeneration."""
        tau, w = np.asarray(tau, float), np.asarray(w, float)
        p = tau * w + self.current_A(tau) ** 2 * self.resistance_ohm
        return np.maximum(p, 0.0) / self.driver_efficiency


@dataclasses.dataclass(frozen=True)
class Rotor:
    """One propeller, by momentum theory."""

    radius_m: float
    figure_of_merit: float
    """Ideal (momentum theory) over actual aerodynamic power in hover."""
    motor_efficiency: float
    """Shaft power over motor input power."""
    esc_efficiency: float
    """Motor input power over battery power."""
    air_density: float = RHO_AIR

    @property
    def area_m2(self) -> float:
        return math.pi * self.radius_m**2

    def ideal_W(self, thrust, climb_mps=0.0):
        """Momentum-theory induced power of ``thrust`` (N, clipped at 0) at axial climb speed ``climb_mps`` (m/s,
        along the thrust; descent uses the hover value)."""
        t = np.maximum(np.asarray(thrust, float), 0.0)
        vc = np.maximum(np.asarray(climb_mps, float), 0.0)
        return t * (vc / 2 + np.sqrt(vc**2 / 4 + t / (2 * self.air_density * self.area_m2)))

    def electrical_W(self, thrust, climb_mps=0.0):
        """Battery power of one rotor, W."""
        return self.ideal_W(thrust, climb_mps) / (self.figure_of_merit * self.motor_efficiency * self.esc_efficiency)


@dataclasses.dataclass(frozen=True)
class PowerParams:
    """One parameter set of the power model (see :func:`params`)."""

    name: str
    wheel: DCMotor
    hip: DCMotor
    rotor: Rotor
    avionics_W: float
    """Constant load in every mode."""
    mode_W: tuple[tuple[str, float], ...] | None = None
    """If set, ``((mode, W), ...)``: ignore the actuators and charge this constant power per mode (the thesis's
    assumption); the avionics are then inside these numbers."""

    def power(self, *, mode: str, wheel_tau, wheel_w, hip_tau, hip_w, thrust, climb_mps=0.0) -> dict:
        """Battery power per group, W: ``{"wheels", "hips", "rotors", "avionics"}``.

        Args:
            mode: the robot's mode now (``drive``, ``fly``, ``morph``, ...); only the ``thesis`` set uses it.
            wheel_tau, wheel_w: ``(4,)`` wheel joint torques (N m) and speeds (rad/s).
            hip_tau, hip_w: ``(4,)`` hip joint torques and speeds.
            thrust: ``(4,)`` rotor thrusts, N.
            climb_mps: ``(4,)`` or scalar speed of each rotor along its thrust axis, m/s.
        """
        if self.mode_W is not None:
            by = dict(self.mode_W)
            return {"wheels": 0.0, "hips": 0.0, "rotors": 0.0, "avionics": float(by.get(mode, 0.0))}
        return {
            "wheels": float(self.wheel.electrical_W(wheel_tau, wheel_w).sum()),
            "hips": float(self.hip.electrical_W(hip_tau, hip_w).sum()),
            "rotors": float(np.sum(self.rotor.electrical_W(thrust, climb_mps))),
            "avionics": float(self.avionics_W),
        }

    def hover_W(self, mass_kg: float, g: float = 9.81, rotors: int = 4) -> float:
        """Battery power to hover ``mass_kg`` on ``rotors`` equal rotors (hips and wheels idle), W."""
        if self.mode_W is not None:
            return float(dict(self.mode_W).get("fly", 0.0))
        return float(rotors * self.rotor.electrical_W(mass_kg * g / rotors)) + self.avionics_W


# --- parameter sets (values and reasons: docs/energy.md) ---------------------------------------------------------

WHEEL_MOTOR = DCMotor(kt_Nm_per_A=0.025, resistance_ohm=0.6, gear_ratio=20.0, driver_efficiency=0.95)
"""Assumed wheel gearmotor: reaches the MJCF's wheel limits (2 N m at 30 rad/s) within a 6S (22.2 V) pack."""
HIP_MOTOR = DCMotor(kt_Nm_per_A=0.025, resistance_ohm=0.6, gear_ratio=100.0, driver_efficiency=0.95)
"""Assumed hip gearmotor: the same motor behind 100:1, reaches the MJCF's 15 N m hip limit at 6 A."""
FIGURE_OF_MERIT = 0.6
"""Small propellers hover at 0.5-0.7 (Leishman, Principles of Helicopter Aerodynamics); the middle."""
ROTOR_MOTOR_EFFICIENCY = 0.85
"""Assumed BLDC outrunner efficiency near hover throttle."""
ESC_EFFICIENCY = 0.95
"""Assumed electronic speed controller efficiency."""
AVIONICS_W = 10.0
"""The real M4 carries a Jetson Nano (5 W and 10 W power modes): its 10 W mode, sensors included."""
THESIS_MODE_W = (("drive", 1.0), ("fly", 60.0), ("morph", 30.0))
"""The thesis's table 4.1 assumptions: drive 1 W, fly 60 W, morph 30 W (x 5 s, the switch time)."""


def params(name: str = "physical", rotor_radius_m: float | None = None) -> PowerParams:
    """The ``physical`` (default) or ``thesis`` parameter set.

    ``rotor_radius_m`` defaults to the MJCF's ``<custom><numeric name="rotor_radius">``
    (:func:`m4jax.robot.rotor_radius_m`).
    """
    if name not in ("physical", "thesis"):
        raise ValueError(f"unknown power parameter set {name!r}; use 'physical' or 'thesis'")
    if rotor_radius_m is None:
        from m4jax import robot

        rotor_radius_m = robot.rotor_radius_m()
    rotor = Rotor(float(rotor_radius_m), FIGURE_OF_MERIT, ROTOR_MOTOR_EFFICIENCY, ESC_EFFICIENCY)
    return PowerParams(name, WHEEL_MOTOR, HIP_MOTOR, rotor, AVIONICS_W,
                       mode_W=THESIS_MODE_W if name == "thesis" else None)

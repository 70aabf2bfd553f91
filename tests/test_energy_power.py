"""The power model against hand formulas: momentum-theory hover, DC motor copper loss, no regeneration, the
thesis set's constant powers, and the rotor radius read from models/m4.xml."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from m4jax import robot
from m4jax.energy import power


def test_rotor_radius_comes_from_the_mjcf():
    m = robot.spec().compile()
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "rotor_radius")
    assert i >= 0 and m.numeric_data[m.numeric_adr[i]] == 0.09
    assert robot.rotor_radius_m() == 0.09 == power.params().rotor.radius_m
    # the rotor is the wheel in the flight posture: it cannot be larger than the wheel sphere
    assert robot.rotor_radius_m() <= robot.WHEEL_RADIUS_M


def test_hover_power_of_the_mjcf_mass_is_momentum_theory():
    m = robot.spec().compile()
    mass = float(m.body_subtreemass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis")])
    assert mass == pytest.approx(6.0)
    p = power.params()
    T = mass * 9.81 / 4  # per rotor
    A = math.pi * 0.09**2
    ideal = T**1.5 / math.sqrt(2 * 1.225 * A)  # per rotor, hand formula
    assert ideal == pytest.approx(226.0, abs=0.5)  # 14.715^1.5 / sqrt(2 * 1.225 * 0.025447)
    eff = 0.6 * 0.85 * 0.95
    assert p.hover_W(mass) == pytest.approx(4 * ideal / eff + 10.0, rel=1e-12)
    assert p.hover_W(mass) == pytest.approx(1876, abs=2)  # ~31x the thesis's 60 W
    # the meter's per-group power gives the same at the hover thrusts
    z = np.zeros(4)
    out = p.power(mode="fly", wheel_tau=z, wheel_w=z, hip_tau=z, hip_w=z, thrust=np.full(4, T))
    assert out["rotors"] + out["avionics"] == pytest.approx(p.hover_W(mass), rel=1e-12)


def test_climb_adds_momentum_theory_climb_power_and_descent_is_charged_as_hover():
    r = power.params().rotor
    T, vc = 15.0, 1.0
    vh = math.sqrt(T / (2 * 1.225 * r.area_m2))
    assert r.ideal_W(T, vc) == pytest.approx(T * (vc / 2 + math.sqrt(vc**2 / 4 + vh**2)))
    assert r.ideal_W(T, -1.0) == pytest.approx(T * vh)
    assert r.ideal_W(-3.0) == 0.0  # no negative thrust


def test_stalled_wheel_draws_copper_loss_only():
    mot = power.WHEEL_MOTOR
    tau = 2.0  # the MJCF's wheel torque limit, N m
    i = tau / (mot.gear_ratio * mot.kt_Nm_per_A)
    assert i == pytest.approx(4.0)
    assert mot.electrical_W(tau, 0.0) == pytest.approx(i**2 * 0.6 / 0.95)  # 10.1 W per stalled wheel
    # driving: torque x speed + copper
    assert mot.electrical_W(0.5, 10.0) == pytest.approx((5.0 + 1.0**2 * 0.6) / 0.95)


def test_no_regeneration_a_braked_motor_draws_nothing_but_copper_can_exceed_the_returned_power():
    mot = power.WHEEL_MOTOR
    assert mot.electrical_W(-0.5, 10.0) == 0.0  # -5 W mechanical + 0.6 W copper < 0: clipped
    # a hard brake at low speed: copper 9.6 W > the 2 W given back, the motor still draws
    assert mot.electrical_W(-2.0, 1.0) == pytest.approx((-2.0 + 16 * 0.6) / 0.95)


def test_wheel_motor_reaches_the_mjcf_limits_on_a_6s_pack():
    m = robot.spec().compile()
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, robot.WHEEL_NAMES[0])
    tau_max, w_max = float(m.actuator_forcerange[a, 1]), float(m.actuator_ctrlrange[a, 1])
    mot = power.WHEEL_MOTOR
    volts = float(mot.current_A(tau_max)) * mot.resistance_ohm + mot.kt_Nm_per_A * mot.gear_ratio * w_max
    assert volts < 22.2
    h = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, robot.HIP_NAMES[0])
    assert float(power.HIP_MOTOR.current_A(m.actuator_forcerange[h, 1])) == pytest.approx(6.0)


def test_thesis_set_charges_the_thesis_constants_per_mode():
    p = power.params("thesis")
    big = np.full(4, 20.0)
    kw = dict(wheel_tau=big, wheel_w=big, hip_tau=big, hip_w=big, thrust=big)
    assert sum(p.power(mode="drive", **kw).values()) == 1.0
    assert sum(p.power(mode="fly", **kw).values()) == 60.0
    assert sum(p.power(mode="morph", **kw).values()) * 5.0 == 150.0  # 30 W x 5 s
    assert p.hover_W(6.0) == 60.0
    with pytest.raises(ValueError, match="physical"):
        power.params("nope")

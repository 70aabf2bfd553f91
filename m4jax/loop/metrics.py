"""Energy and run metrics: measured electrical energy, and the energy model on the executed path.

Measured energy (:class:`EnergyMeter`, integrated every physics step): the power model of
:mod:`m4jax.energy.power` fed with MuJoCo's actuator state, per group (``wheels``, ``hips``, ``rotors``,
``avionics``) and per mode of the follower (``drive``, ``morph``, ``fly``):

* wheels and hips: DC motors, battery power ``max(tau w + (tau / (N Kt))^2 R, 0) / eta_driver`` from each
  actuator's ``actuator_force`` (joint torque) and ``actuator_velocity`` (joint speed): copper losses count, no
  regeneration;
* rotors: momentum theory on each thrust motor's ``actuator_force`` with the MJCF's rotor disk area, at the
  rotor's climb speed (the chassis velocity along the rotor axis), over figure of merit x motor x ESC
  efficiency. Nothing here is calibrated to the planner's energy model: the physical set's hover is ~1.9 kW,
  the thesis's 60 W is the ``thesis`` set;
* avionics: a constant load in every mode.

With the ``thesis`` parameter set the meter charges the thesis's constant power per mode instead (drive 1 W,
fly 60 W, morph 30 W), whatever the actuators do.

Model energy on the executed path (the planner's own cost model, applied to what the robot did): between
logged frames, ``P/v * |dp| + climb_J_per_m * max(dz, 0)`` of the frame's mode for drive and fly, and the
morph power times the time spent morphing.
"""

from __future__ import annotations

import numpy as np

from m4jax.energy.power import PowerParams, params
from m4jax.loop.world import World
from m4jax.planning.modes import EnergyModel

GROUPS = ("wheels", "hips", "rotors", "avionics")
"""The meter's groups."""


class EnergyMeter:
    """Integrates measured electrical energy of one run per group (:data:`GROUPS`) and per mode."""

    def __init__(self, world: World, power: PowerParams | str = "physical"):
        self.w = world
        if isinstance(power, str):
            from m4jax import robot

            power = params(power, rotor_radius_m=robot.rotor_radius_m(world.model))
        self.params = power
        self.J = dict.fromkeys(GROUPS, 0.0)
        self.J_by_mode: dict[str, float] = {}

    def power(self, mode: str = "drive") -> dict:
        """Battery power per group now, W."""
        d, w = self.w.data, self.w
        f, v = d.actuator_force, d.actuator_velocity
        axes = d.site_xmat[w.rotor_site].reshape(-1, 3, 3)[:, :, 2]  # rotor thrust axes, world frame
        climb = axes @ d.qvel[:3]  # chassis velocity along each rotor axis
        return self.params.power(mode=mode, wheel_tau=f[w.wheel], wheel_w=v[w.wheel], hip_tau=f[w.hip],
                                 hip_w=v[w.hip], thrust=f[w.thrust], climb_mps=climb)

    def step(self, dt: float, mode: str = "drive") -> None:
        p = self.power(mode)
        for k, v in p.items():
            self.J[k] += v * dt
        self.J_by_mode[mode] = self.J_by_mode.get(mode, 0.0) + sum(p.values()) * dt

    @property
    def total_J(self) -> float:
        return float(sum(self.J.values()))


def model_energy(times: np.ndarray, positions: np.ndarray, modes, energy: EnergyModel) -> dict:
    """Energy model applied to an executed path: per-mode joules, metres and seconds, plus the total."""
    by = {m.name: m for m in energy.modes}
    morph_W = max((s.power_W for s in energy.switches), default=0.0)
    out = {"total_J": 0.0, "J": {}, "m": {}, "s": {}}
    if len(times) < 2:
        return out
    dp = np.diff(positions, axis=0)
    dist = np.linalg.norm(dp, axis=1)
    dz = dp[:, 2]
    dt = np.diff(times)
    for i, mode in enumerate(modes[:-1]):
        out["s"][mode] = out["s"].get(mode, 0.0) + float(dt[i])
        if mode in by:
            m = by[mode]
            e = m.power_W / m.speed_mps * dist[i] + m.climb_J_per_m * max(dz[i], 0.0) + m.descent_J_per_m * max(-dz[i], 0.0)
            out["m"][mode] = out["m"].get(mode, 0.0) + float(dist[i])
        else:  # morph: in place, charged by time
            e = morph_W * dt[i]
        out["J"][mode] = out["J"].get(mode, 0.0) + float(e)
    out["total_J"] = float(sum(out["J"].values()))
    return out


def path_length(positions: np.ndarray, modes=None, only=None) -> float:
    if len(positions) < 2:
        return 0.0
    step = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    if only is not None:
        step = step[np.array([m in only for m in modes[:-1]])]
    return float(step.sum())


def plan_energy_by_mode(plan, energy: EnergyModel) -> dict:
    """A plan's predicted energy per meter mode (``drive``, ``morph``, ``fly``), J, summing to ``plan.energy_J``.

    Segments count in their mode; a switch's morph (``Switch.energy_J``) counts as ``morph`` and the rest of its
    graph cost (the vertical take-off or landing) as the aerial mode's, as the follower's take-off and land tasks
    are metered in flight. A drone plan is one fly segment (take-off and landing included)."""
    out: dict[str, float] = {}
    if not plan.reachable:
        return out
    for seg in plan.segments:
        out[seg.mode] = out.get(seg.mode, 0.0) + float(seg.energy_J)
    by = {m.name: m for m in energy.modes}
    for src, dst, e, _t, _dz in plan.events:
        sw = next((s for s in energy.switches if s.src == src and s.dst == dst), None)
        morph = min(float(sw.energy_J), float(e)) if sw is not None else 0.0
        out["morph"] = out.get("morph", 0.0) + morph
        air = dst if not by[dst].ground else src
        out[air] = out.get(air, 0.0) + float(e) - morph
    return out

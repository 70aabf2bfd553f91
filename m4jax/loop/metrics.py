"""Energy and run metrics: measured from the actuators, and from the energy model on the executed path.

Actuator energy (integrated every physics step, no regeneration):

* wheels and hips: mechanical power ``|tau * qdot|`` of each position / velocity actuator (MuJoCo's
  ``actuator_force * actuator_velocity``);
* rotors: a thrust force does no mechanical work on a hovering body, so rotor power follows momentum theory,
  ``P_i = P_hover (f_i / f_hover)^1.5``, calibrated so that four rotors holding the robot's weight draw the energy
  model's flight power (``P_hover = P_fly / 4``, ``f_hover = m g / 4``). Climbing, accelerating, attitude
  corrections and hovering during take-off and landing therefore all cost what they physically demand, at the
  thesis's power scale.

Model energy on the executed path (the planner's own cost model, applied to what the robot did): between
logged frames, ``P/v * |dp| + climb_J_per_m * max(dz, 0)`` of the frame's mode for drive and fly, and the
morph power times the time spent morphing.
"""

from __future__ import annotations

import numpy as np

from m4jax.loop.world import World
from m4jax.planning.modes import EnergyModel, G


class EnergyMeter:
    """Integrates actuator energy per group (``wheels``, ``hips``, ``rotors``) of one run."""

    def __init__(self, world: World, energy: EnergyModel, fly_mode: str = "fly"):
        self.w = world
        fly = energy.modes[energy.index(fly_mode)]
        self.p_hover = fly.power_W / 4.0
        self.f_hover = world.mass_kg * G / 4.0
        self.J = {"wheels": 0.0, "hips": 0.0, "rotors": 0.0}

    def power(self) -> dict:
        d, w = self.w.data, self.w
        mech = np.abs(d.actuator_force * d.actuator_velocity)
        f = np.maximum(d.actuator_force[w.thrust], 0.0)
        return {
            "wheels": float(mech[w.wheel].sum()),
            "hips": float(mech[w.hip].sum()),
            "rotors": float((self.p_hover * (f / self.f_hover) ** 1.5).sum()),
        }

    def step(self, dt: float) -> None:
        for k, p in self.power().items():
            self.J[k] += p * dt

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
            e = m.power_W / m.speed_mps * dist[i] + m.climb_J_per_m * max(dz[i], 0.0)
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

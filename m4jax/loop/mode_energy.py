"""Measured power of the ground postures and of the morphs between them: C MuJoCo rollouts of ``models/m4.xml``
with the loop's follower, metered by the physical power model (:class:`m4jax.loop.metrics.EnergyMeter`).

``python -m m4jax.loop.mode_energy --out out/modes/energy_modes.json`` runs :func:`measure` and writes the
numbers that :func:`m4jax.planning.m4_modes.m4_modes` reads (shipped as ``models/energy_modes.json``; writing
there needs ``--replace-shipped``). Each ground rollout drives straight along +x on a plane of ``slope_deg`` in one
posture (:data:`m4jax.robot.POSTURE_HIP`) for ``warm_s`` to settle, then measures ``measure_s``: mean electrical
power, distance along the ground and height gained. A morph rollout runs the follower's morph task at rest on
flat ground and measures its energy over its time (morph time plus the follower's settle pause).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import mujoco
import numpy as np

from m4jax._atomic import write_text
from m4jax.loop import control as C
from m4jax.loop.corners import MeteredSim
from m4jax.loop.corners import plane as _plane
from m4jax.loop.follow import Follower, FollowerConfig, Task
from m4jax.robot import HIP_SIGN, POSTURE_HIP, wheel_spin_scale
from m4jax.terrain import Terrain

FORMAT = "m4jax-modes-1"
SHIPPED = Path(__file__).resolve().parent.parent.parent / "models" / "energy_modes.json"
"""The shipped measurement, read by :func:`m4jax.planning.m4_modes.m4_modes`."""


def _world(terrain: Terrain):
    sim = MeteredSim(terrain)  # the calibration's world and meter
    return sim.w, sim.meter, sim.dt


def ground_power(mode: str, v_mps: float, slope_deg: float = 0.0, warm_s: float = 3.0, measure_s: float = 4.0) -> dict:
    """Drive straight at ``v_mps`` in ``mode``'s posture up a plane of ``slope_deg``: ``{"P_W", "E_J", "T_s",
    "dist_m", "dz_m", "upright"}`` over the measured window (mean electrical power of the physical power model)."""
    hip = POSTURE_HIP[mode]
    w, meter, dt = _world(_plane(slope_deg, v_mps * (warm_s + measure_s) + 5.0))
    d, g, fc = w.data, C.GroundGains(), FollowerConfig()
    d.ctrl[w.hip] = HIP_SIGN * hip
    for _ in range(int(1.0 / dt)):  # fold into the posture at rest first (not measured)
        mujoco.mj_step(w.model, d)
    t, v_cmd, k, rec, dist = 0.0, 0.0, 0, None, 0.0
    while t < warm_s + measure_s:
        if t >= warm_s and rec is None:
            rec = (meter.total_J, d.qpos[:3].copy(), t)
        if k % fc.ground_every == 0:
            v_cmd = min(v_mps, v_cmd + fc.accel_mps2 * dt * fc.ground_every)
            d.ctrl[w.wheel] = C.wheel_speeds(v_cmd, 0.0, w.wheel_radius_m, g) * wheel_spin_scale(hip)
            d.ctrl[w.thrust] = 0.0
        k += 1
        p0 = d.qpos[:3].copy()
        mujoco.mj_step(w.model, d)
        meter.step(dt, mode)
        t += dt
        if rec is not None:
            dist += float(np.linalg.norm(d.qpos[:3] - p0))
    E, T = meter.total_J - rec[0], t - rec[2]
    return {"P_W": E / T, "E_J": E, "T_s": T, "dist_m": dist, "dz_m": float(d.qpos[2] - rec[1][2]),
            "upright": float(w.rotation()[2, 2])}


def morph_energy(src: str, dst: str, time_s: float = 2.0) -> dict:
    """The follower's morph task from ``src``'s posture to ``dst``'s at rest on flat ground: ``{"E_J", "T_s"}``
    (``T_s`` includes the follower's settle pause; ``time_s`` is the hip ramp)."""
    w, meter, dt = _world(_plane(0.0, 6.0))
    d = w.data
    f = Follower(w, FollowerConfig(), flight_posture=src == "fly")
    f.hip, f.posture = POSTURE_HIP[src], src
    d.ctrl[w.hip] = HIP_SIGN * f.hip
    if src != "fly":
        for _ in range(int(1.0 / dt)):
            mujoco.mj_step(w.model, d)
    f.set_tasks([Task("morph", duration_s=time_s, to_mode=dst)])
    E0, t = meter.total_J, 0.0
    while not f.done and t < time_s + 5.0:
        f.step(dt)
        mujoco.mj_step(w.model, d)
        meter.step(dt, "morph")
        t += dt
    return {"E_J": meter.total_J - E0, "T_s": t, "ok": bool(f.done), "upright": float(w.rotation()[2, 2])}


@dataclasses.dataclass(frozen=True)
class MeasureConfig:
    """What :func:`measure` runs."""

    speed_mps: float = 1.0
    """Cruise speed of the ground rows (the calibrated drive row's)."""
    climb_slope_deg: float = 12.0
    """Slope of the climb rollout; climb J/m = (E/m uphill - E/m flat) / (dz/ds)."""
    crouch_morph_s: float = 2.0
    """Hip ramp of a drive <-> crouch morph (45 deg in 2 s)."""


def measure(cfg: MeasureConfig = MeasureConfig()) -> dict:
    """The crouch row (flat power at the cruise speed, energy per metre climbed) and the crouch switches, beside
    the same rollouts in the drive posture for comparison; JSON-ready."""
    rows = {}
    for mode in ("drive", "crouch"):
        flat = ground_power(mode, cfg.speed_mps)
        up = ground_power(mode, cfg.speed_mps, cfg.climb_slope_deg)
        per_m_flat, per_m_up = flat["E_J"] / flat["dist_m"], up["E_J"] / up["dist_m"]
        grade = max(up["dz_m"] / up["dist_m"], 1e-6)
        rows[mode] = {"power_W": round(flat["P_W"], 4), "speed_mps": round(flat["dist_m"] / flat["T_s"], 4),
                      "J_per_m": round(per_m_flat, 4),
                      "climb_J_per_m": round(max(per_m_up - per_m_flat, 0.0) / grade, 4),
                      "rollouts": {"flat": flat, "climb": up}}
    switches = {}
    for src, dst in (("drive", "crouch"), ("crouch", "drive")):
        m = morph_energy(src, dst, cfg.crouch_morph_s)
        switches[f"{src}->{dst}"] = {"time_s": round(m["T_s"], 4), "energy_J": round(m["E_J"], 4), "ok": m["ok"]}
    return {"format": FORMAT, "power_model": "physical", "config": dataclasses.asdict(cfg), "modes": rows,
            "switches": switches, "note": "measured rollout powers (C MuJoCo, models/m4.xml, physical power model)"}


def main(argv: list[str] | None = None) -> int:
    """``python -m m4jax.loop.mode_energy --out FILE [--replace-shipped]``: run :func:`measure`, write FILE."""
    ap = argparse.ArgumentParser(prog="python -m m4jax.loop.mode_energy", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/modes/energy_modes.json"))
    ap.add_argument("--replace-shipped", action="store_true", help="allow --out to be models/energy_modes.json")
    a = ap.parse_args(argv)
    if a.out.resolve() == SHIPPED and not a.replace_shipped:
        print(f"{a.out} is the shipped file; pass --replace-shipped to rewrite it", file=sys.stderr)
        return 2
    doc = measure()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(a.out, json.dumps(doc, indent=1) + "\n")
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "rollouts"} for k, v in doc["modes"].items()}))
    print(json.dumps(doc["switches"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

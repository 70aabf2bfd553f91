"""Energy calibration: C MuJoCo rollouts of ``models/m4.xml`` measured with the physical power model, and the
compact energy model fitted to them (``models/energy_m4.json``; ``m4jax calibrate``).

Each rollout (:data:`ROLLOUTS`) drives the MJCF robot with the loop's own controllers
(:mod:`m4jax.loop.control`, :class:`m4jax.loop.follow.Follower`) on a flat or inclined plane and meters it with
:class:`m4jax.loop.metrics.EnergyMeter` (``physical`` set). A steady rollout runs ``warm_s`` to settle, then
measures ``measure_s``: mean electrical power, distance along the ground (chassis, 3-D), height gained and yaw
turned. An event rollout (take-off, landing, morphs) measures the energy of each of the follower's tasks.

The fit (:func:`fit`), per quantity, by least squares on the *fit* rollouts only; the *held-out* rollouts
(speeds, rates, slopes and heights not used in the fit, ``held_out=True``) are predicted by it and their error is
stored beside (``residuals``, ``held_out``) and tested (``tests/test_calibrate.py``):

* drive power on flat ground ``P(v) = p0 + p1 v + p2 v^2`` (W; energy per metre ``P(v) / v``);
* drive per metre climbed (uphill) and per metre descended (downhill), J/m, on top of the flat per-metre energy
  at cruise speed: ``E/m = P(v)/v + k_up max(dz/ds, 0) + k_down max(-dz/ds, 0)``;
* turning on the spot ``P(w) = s0 + s1 |w|`` (J/rad = ``P / |w|``), and the extra power of turning while driving
  at :data:`ARC_MPS`, ``P(v, w) - P(v, 0) = a0 + a1 |w|`` (``a0``: the wheels fighting each other's slip);
* flight: hover power, forward flight ``P(v) = f0 + f2 v^2``, climb ``P(vz) = P_hover + c1 vz`` and descent
  ``P(vz) = P_hover + d1 |vz|`` (W);
* take-off to height ``h`` ``E = a_to + b_to h`` and landing from ``h`` ``E = a_ld + b_ld h`` (the follower's
  take-off and land tasks, J), a flight segment of length ``L`` between them ``E = e_fly + (P_fly / v) L``
  (``e_fly``: accelerating, braking and settling; charged with the take-off), and the energy of each morph (J).

The planner's :class:`~m4jax.planning.modes.EnergyModel` (:func:`m4jax.planning.calibrated.calibrated_modes`)
takes from the fit: drive power at the cruise speed, drive climb J/m; flight power at the fly speed, flight
climb J/m at the follower's climb rate (``P(vz) / vz - P_fwd / v`` so that the graph's take-off, ``(P/v + climb)
x dz``, is the measured climb); the morph energies plus the take-off and landing overheads (what the graph's
linear take-off / landing terms do not cover) as the two switches. Turning and descending are in the file but
not yet in the planner's graph.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from m4jax import robot
from m4jax.loop import control as C
from m4jax.loop.corners import (
    FIT_ANGLES_DEG,
    HELD_OUT_ANGLES_DEG,
    RELIEF_M,
    ROUGH_FIT,
    ROUGH_HELD_OUT,
    SLOPE_FIT,
    SLOPE_HELD_OUT,
    corner_rollout,
    fit_corners,
    fit_rough_corners,
    fit_slope_corners,
)
from m4jax.loop.corners import MeteredSim as _Sim
from m4jax.loop.corners import plane as _plane
from m4jax.loop.follow import Follower, FollowerConfig, Task
from m4jax.loop.queries import footprint_max_fn, landing_spot_fn
from m4jax.loop.sensing import TruthMap
from m4jax.robot import FLIGHT_HIP, HIP_SIGN

MODEL_XML = Path(robot.__file__).resolve().parent.parent / "models" / "m4.xml"
SHIPPED = MODEL_XML.parent / "energy_m4.json"
"""The shipped calibration, read by :func:`m4jax.planning.calibrated.calibrated_modes`."""
FORMAT = "m4jax-energy-1"


def mjcf_sha256(path: Path = MODEL_XML) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def controller_sha256() -> str:
    """Digest of the loop's default controller settings (``FollowerConfig()``, its gains included): the rollouts
    measure the robot as these controllers drive it, so a cached rollout or a fit made with other settings is
    stale."""
    from m4jax.loop.follow import FollowerConfig

    return hashlib.sha256(repr(FollowerConfig()).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------------------------
# Rollouts
# ---------------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Rollout:
    """One calibration rollout (its ``key`` names its cached result)."""

    kind: str
    """``drive`` (v, w on a plane of ``slope_deg``), ``hover``, ``fly`` (forward v), ``climb`` (vertical vz,
    negative = descent) or ``events`` (morph, take-off to ``h``, land, morph)."""
    v: float = 0.0
    w: float = 0.0
    slope_deg: float = 0.0
    vz: float = 0.0
    h: float = 0.0
    L: float = 0.0
    """``events``: length of the flight between take-off and landing, m."""
    h_end: float | None = None
    """``events``: flight height at the flight's end (None: ``h``), so the flight climbs or descends."""
    held_out: bool = False
    """Not used in the fit; predicted by it (the test)."""
    angle_deg: float = 0.0
    """``corner``: the turn between the path's two legs (:mod:`m4jax.loop.corners`; 0 = the straight baseline)."""
    uphill_deg: float = 0.0
    """``corner`` on a plane of ``slope_deg``: the direction it rises toward, relative to the first leg."""
    relief_m: float = 0.0
    """``corner``: noise on the ground (amplitude, m; seed ``seed``)."""
    seed: int = 0

    @property
    def key(self) -> str:
        if self.kind == "corner":
            tilt = f"_s{self.slope_deg:g}_u{self.uphill_deg:g}" if self.slope_deg else ""
            rough = f"_r{self.relief_m:g}_n{self.seed}" if self.relief_m else ""
            return f"corner_a{self.angle_deg:g}{tilt}{rough}"
        return (f"{self.kind}_v{self.v:g}_w{self.w:g}_s{self.slope_deg:g}_vz{self.vz:g}_h{self.h:g}_L{self.L:g}" + ("" if self.h_end is None else f"_e{self.h_end:g}")
                .replace("-", "m"))


ARC_MPS = 0.5
"""Forward speed of the turn-while-driving rollouts."""


def _r(kind, held=False, **kw):
    return Rollout(kind, held_out=held, **kw)


ROLLOUTS: tuple[Rollout, ...] = (
    # straight on flat ground
    *(_r("drive", v=v) for v in (0.25, 0.5, 1.0, 1.5)),
    *(_r("drive", True, v=v) for v in (0.75, 1.25)),
    # slopes, up (+) and down (-), at 1 m/s
    *(_r("drive", v=1.0, slope_deg=s) for s in (-12.0, -4.0, 4.0, 12.0)),
    *(_r("drive", True, v=1.0, slope_deg=s) for s in (-8.0, 8.0)),
    # turning on the spot and while driving at 1 m/s
    *(_r("drive", w=w) for w in (0.5, 1.0, 2.0)),
    _r("drive", True, w=1.5),
    # (at 1 m/s a skid-steer arc of 0.35 rad/s or more flips the MJCF robot over: arcs are measured at 0.5 m/s)
    *(_r("drive", v=ARC_MPS, w=w) for w in (0.25, 1.0)),
    _r("drive", True, v=ARC_MPS, w=0.5),
    # corners of a ground path driven by the follower (and the straight path of the same length)
    *(_r("corner", angle_deg=a) for a in (0.0, *FIT_ANGLES_DEG)),
    *(_r("corner", True, angle_deg=a) for a in HELD_OUT_ANGLES_DEG),
    # the same corners on tilted planes (and their straight baselines)
    *(_r("corner", angle_deg=a, slope_deg=s, uphill_deg=u) for s, u in sorted({(s, u) for s, u, _ in SLOPE_FIT})
      for a in (0.0, *sorted({a for s2, u2, a in SLOPE_FIT if (s2, u2) == (s, u)}))),
    *(r for s, u, a in SLOPE_HELD_OUT
      for r in (_r("corner", True, angle_deg=0.0, slope_deg=s, uphill_deg=u),
                _r("corner", True, angle_deg=a, slope_deg=s, uphill_deg=u))),
    # and on rough flat ground
    *(_r("corner", angle_deg=a, relief_m=RELIEF_M, seed=n) for n in sorted({n for n, _ in ROUGH_FIT})
      for a in (0.0, *FIT_ANGLES_DEG)),
    *(r for n, a in ROUGH_HELD_OUT for r in (_r("corner", True, angle_deg=0.0, relief_m=RELIEF_M, seed=n),
                                            _r("corner", True, angle_deg=a, relief_m=RELIEF_M, seed=n))),
    # flight
    _r("hover"),
    *(_r("fly", v=v) for v in (0.5, 1.0, 2.0)),
    _r("fly", True, v=1.5),
    *(_r("climb", vz=vz) for vz in (0.5, 1.0, 1.5, -0.4, -1.0)),
    *(_r("climb", True, vz=vz) for vz in (0.75, -0.7)),
    # take-off, landing, morphs
    *(_r("events", h=h, L=L) for h, L in ((0.6, 1.0), (1.6, 2.0), (0.6, 8.0), (1.6, 6.0))),
    _r("events", True, h=1.1, L=4.0),
    # flights that climb or descend on the way (the follower descends at descent_mps)
    *(_r("events", h=h, L=L, h_end=e) for h, L, e in ((1.6, 1.0, 0.6), (1.6, 4.0, 0.6), (0.6, 2.0, 1.6), (0.6, 5.0, 1.6))),
    _r("events", True, h=1.4, L=2.5, h_end=0.6),
    _r("events", True, h=0.6, L=3.0, h_end=1.2),
)
"""The calibration's rollouts; ``held_out`` ones test the fit."""


def _drive(r: Rollout, warm_s: float, measure_s: float) -> dict:
    travel = abs(r.v) * (warm_s + measure_s) + 3.0
    if r.w and r.v:  # an arc: a square plane with the start at its centre
        side = 2 * min(abs(r.v / r.w), travel) + 6.0
        t = _plane(0.0, side, side)
        t = dataclasses.replace(t, start=(side / 2, 0.0), goal=(side / 2 + 1.0, 0.0))
    else:
        t = _plane(r.slope_deg, travel + 2.0 if r.slope_deg else max(travel + 2.0, 8.0))
    sim = _Sim(t)
    w, d, g = sim.w, sim.w.data, C.GroundGains()
    every = FollowerConfig().ground_every
    accel = FollowerConfig().accel_mps2
    v_cmd, k = 0.0, 0
    rec = None
    yaw_prev, yaw_sum = w.yaw(), 0.0
    while sim.t < warm_s + measure_s:
        if sim.t >= warm_s and rec is None:
            rec = dict(E=sim.meter.total_J, J={**sim.meter.J}, p=d.qpos[:3].copy(), t=sim.t, s=0.0)
            yaw_sum = 0.0
        if k % every == 0:
            v_cmd = min(r.v, v_cmd + accel * sim.dt * every)
            d.ctrl[w.wheel] = C.wheel_speeds(v_cmd, r.w, w.wheel_radius_m, g)
            d.ctrl[w.hip] = 0.0
            d.ctrl[w.thrust] = 0.0
        k += 1
        p0 = d.qpos[:3].copy()
        sim.step("drive")
        y = w.yaw()
        yaw_sum += float(C.wrap(y - yaw_prev))
        yaw_prev = y
        if rec is not None:
            rec["s"] += float(np.linalg.norm(d.qpos[:3] - p0))
    T = sim.t - rec["t"]
    E = sim.meter.total_J - rec["E"]
    dp = d.qpos[:3] - rec["p"]
    return {"P_W": E / T, "E_J": E, "T_s": T, "dist_m": rec["s"], "dz_m": float(dp[2]),
            "speed_mps": rec["s"] / T, "yaw_rad": yaw_sum, "yaw_rate_rad_s": yaw_sum / T,
            "by_group_J": {k_: sim.meter.J[k_] - rec["J"][k_] for k_ in sim.meter.J},
            "upright": float(w.rotation()[2, 2])}


def _air_sim(alt_m: float = 3.0) -> tuple[_Sim, Follower]:
    sim = _Sim(_plane(0.0, 30.0, 8.0), flight=True)
    d = sim.w.data
    d.qpos[2] = alt_m
    mujoco.mj_forward(sim.w.model, d)
    f = Follower(sim.w, FollowerConfig(), flight_posture=True)
    return sim, f


def _air(r: Rollout, warm_s: float, measure_s: float) -> dict:
    """Hover, forward flight at ``v`` (x) or vertical flight at ``vz``, with the follower's air controller."""
    z0 = 1.5 + (max(-r.vz, 0.0) * (warm_s + measure_s))
    sim, f = _air_sim(z0)
    w, d = sim.w, sim.w.data
    p_start = d.qpos[:3].copy()
    rec = None
    v_ref = np.array([r.v, 0.0, r.vz])
    while sim.t < warm_s + measure_s:
        if sim.t >= warm_s and rec is None:
            rec = dict(E=sim.meter.total_J, p=d.qpos[:3].copy(), t=sim.t, J={**sim.meter.J})
        tau = sim.t**2 / 2 if sim.t < 1.0 else sim.t - 0.5  # speed ramps in over the first second
        ref_p, ref_v = p_start + v_ref * tau, v_ref * min(sim.t, 1.0)
        d.ctrl[w.hip] = HIP_SIGN * FLIGHT_HIP
        f._air(ref_p, ref_v)
        sim.step("fly")
    T = sim.t - rec["t"]
    E = sim.meter.total_J - rec["E"]
    dp = d.qpos[:3] - rec["p"]
    return {"P_W": E / T, "E_J": E, "T_s": T, "dx_m": float(dp[0]), "dz_m": float(dp[2]),
            "speed_mps": float(dp[0]) / T, "vz_mps": float(dp[2]) / T,
            "by_group_J": {k_: sim.meter.J[k_] - rec["J"][k_] for k_ in sim.meter.J},
            "upright": float(w.rotation()[2, 2])}


def _events(r: Rollout, morph_s: float = 5.0) -> dict:
    """Rover at rest -> morph to fly -> take off to ``h`` (underside above ground) -> fly ``L`` along x -> land ->
    morph to drive, with the follower's tasks; energy and time of each task."""
    sim = _Sim(_plane(0.0, r.L + 8.0, 4.0))
    w, d = sim.w, sim.w.data
    for _ in range(int(0.5 / sim.dt)):  # settle on the wheels
        sim.step("drive")
    f = Follower(w, FollowerConfig())
    truth = TruthMap(w.terrain.height, w.terrain.grid)  # the loop's flight rules on the true map
    f.height_map = footprint_max_fn(truth, FollowerConfig().footprint_m)
    f.landing_spot = landing_spot_fn(truth, FollowerConfig().footprint_m + 0.1)
    xy = d.qpos[:2].copy()
    tasks = [Task("morph", duration_s=morph_s, to_mode="fly"), Task("takeoff", np.array([[*xy, r.h]])),
             Task("fly", np.array([[*xy, r.h], [xy[0] + max(r.L, 0.01), xy[1], r.h if r.h_end is None else r.h_end]])),
             Task("land", np.array([[xy[0] + max(r.L, 0.01), xy[1], 0.0]])),
             Task("morph", duration_s=morph_s, to_mode="drive")]
    f.set_tasks(tasks)
    names = ["morph_drive_fly", "takeoff", "fly", "land", "morph_fly_drive"]
    out: dict = {n: {"E_J": 0.0, "T_s": 0.0} for n in names}
    z_before = {}
    idx, cur = 0, f.task
    t_end = 60.0 + 3.0 * r.L
    while not f.done and sim.t < t_end:
        if f.task is not cur:
            idx, cur = idx + 1, f.task
        name = names[min(idx, len(names) - 1)]
        z_before.setdefault(name, float(d.qpos[2]))
        e0 = sim.meter.total_J
        f.step(sim.dt)
        sim.step(f.mode)
        out[name]["E_J"] += sim.meter.total_J - e0
        out[name]["T_s"] += sim.dt
    out["ok"] = bool(f.done)
    out["rise_m"] = z_before.get("fly", 0.0) - z_before.get("takeoff", 0.0)
    out["drop_m"] = z_before.get("land", 0.0) - z_before.get("morph_fly_drive", 0.0)
    out["upright"] = float(w.rotation()[2, 2])
    return out


def rollout(r: Rollout, warm_s: float = 3.0, measure_s: float = 4.0) -> dict:
    """Run one rollout; its measurements (see the module docstring)."""
    t0 = time.perf_counter()
    if r.kind == "drive":
        res = _drive(r, warm_s, measure_s)
    elif r.kind in ("hover", "fly", "climb"):
        res = _air(r, warm_s, measure_s)
    elif r.kind == "events":
        res = _events(r)
    elif r.kind == "corner":
        res = corner_rollout(r.angle_deg, slope_deg=r.slope_deg, uphill_deg=r.uphill_deg, relief_m=r.relief_m,
                             seed=r.seed)
    else:
        raise ValueError(f"unknown rollout kind {r.kind!r}")
    res["wall_s"] = round(time.perf_counter() - t0, 2)
    return res


def _run_one(args) -> tuple[str, dict]:
    r, warm_s, measure_s = args
    return r.key, {"rollout": dataclasses.asdict(r), "result": rollout(r, warm_s, measure_s)}


def run_rollouts(rollouts=ROLLOUTS, cache_dir: Path | None = None, workers: int = 1, warm_s: float = 3.0,
                 measure_s: float = 4.0, log=print) -> dict:
    """``{key: {"rollout", "result"}}`` for every rollout; with ``cache_dir`` each result is a JSON file there
    and a rollout whose file exists is not run again (resumable)."""
    out, todo = {}, []
    stamp = {"warm_s": warm_s, "measure_s": measure_s, "mjcf_sha256": mjcf_sha256(),
             "controller_sha256": controller_sha256()}
    for r in rollouts:
        f = cache_dir / f"{r.key}.json" if cache_dir else None
        if f is not None and f.exists():
            rec = json.loads(f.read_text())
            if all(rec.get(k) == v for k, v in stamp.items()):
                out[r.key] = rec
                continue
        todo.append(r)
    log(f"calibrate: {len(out)} rollouts cached, {len(todo)} to run ({workers} worker(s))")

    def keep(key, rec):
        rec.update(stamp)
        out[key] = rec
        if cache_dir:
            cache_dir.mkdir(parents=True, exist_ok=True)
            tmp = cache_dir / f".{key}.tmp"
            tmp.write_text(json.dumps(rec, indent=1))
            tmp.replace(cache_dir / f"{key}.json")
        log(f"  {key}: {json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in rec['result'].items() if not isinstance(v, dict)})}")

    jobs = [(r, warm_s, measure_s) for r in todo]
    if workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as pool:
            for key, rec in pool.imap_unordered(_run_one, jobs):
                keep(key, rec)
    else:
        for j in jobs:
            keep(*_run_one(j))
    return out


# ---------------------------------------------------------------------------------------------------------------
# Fit
# ---------------------------------------------------------------------------------------------------------------

CRUISE_MPS = 1.0
"""Drive and fly speed of the planner's modes and the loop's controllers (``GroundGains``, ``FollowerConfig``)."""
MORPH_S = 5.0
"""Morph time of the rollouts and of the planner's switches (the follower morphs for the switch's time)."""


def _lstsq(X, y):
    X, y = np.asarray(X, float), np.asarray(y, float)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coef


def _err(key, measured, predicted, unit, held_out) -> dict:
    measured, predicted = float(measured), float(predicted)
    return {"rollout": key, "measured": round(measured, 4), "predicted": round(predicted, 4),
            "error_pct": round(100.0 * (predicted - measured) / measured, 2) if measured else None, "unit": unit,
            "held_out": bool(held_out)}


def _groups(records: dict) -> dict:
    g: dict = {"flat": [], "slope": [], "spin": [], "arc": [], "hover": [], "fly": [], "climb": [], "descent": [],
               "events": [], "corner": []}
    for key, rec in sorted(records.items()):
        r, res = Rollout(**rec["rollout"]), rec["result"]
        if r.kind == "drive":
            name = "arc" if r.v and r.w else "spin" if r.w else "slope" if r.slope_deg else "flat"
        elif r.kind == "climb":
            name = "climb" if r.vz > 0 else "descent"
        else:
            name = r.kind
        g[name].append((key, r, res))
    return g


def fit(records: dict) -> dict:
    """The compact energy model of ``records`` (:func:`run_rollouts`), its residuals on the fit rollouts and its
    errors on the held-out ones; ``planner`` holds the numbers of the planner's energy model."""
    g = _groups(records)
    rows: list[dict] = []

    def train(name):
        return [x for x in g[name] if not x[1].held_out]

    # drive, flat: P(v) = p0 + p1 v + p2 v^2 over the measured ground speed
    tr = train("flat")
    p = _lstsq([[1, res["speed_mps"], res["speed_mps"] ** 2] for _, _, res in tr], [res["P_W"] for _, _, res in tr])

    def P_flat(v):
        return float(p[0] + p[1] * v + p[2] * v * v)

    for key, r, res in g["flat"]:
        rows.append(_err(key, res["P_W"], P_flat(res["speed_mps"]), "W", r.held_out) | {"fit": "drive_flat"})
    e_flat = P_flat(CRUISE_MPS) / CRUISE_MPS

    # drive, slopes: E/m - e_flat(v) = k_up grade+ + k_down grade-  (grade = dz / ds)
    def per_m_extra(res):
        return res["E_J"] / res["dist_m"] - P_flat(res["speed_mps"]) / res["speed_mps"]

    up = [x for x in train("slope") if x[2]["dz_m"] > 0]
    dn = [x for x in train("slope") if x[2]["dz_m"] < 0]
    k_up = float(_lstsq([[x[2]["dz_m"] / x[2]["dist_m"]] for x in up], [per_m_extra(x[2]) for x in up])[0])
    k_dn = float(_lstsq([[-x[2]["dz_m"] / x[2]["dist_m"]] for x in dn], [per_m_extra(x[2]) for x in dn])[0])
    for key, r, res in g["slope"]:
        grade = res["dz_m"] / res["dist_m"]
        pred = P_flat(res["speed_mps"]) / res["speed_mps"] + (k_up * grade if grade > 0 else -k_dn * grade)
        rows.append(_err(key, res["E_J"] / res["dist_m"], pred, "J/m", r.held_out) | {"fit": "drive_slope"})

    # turning on the spot: P(w) = s0 + s1 |w| (measured yaw rate)
    tr = train("spin")
    s = _lstsq([[1, abs(res["yaw_rate_rad_s"])] for _, _, res in tr], [res["P_W"] for _, _, res in tr])
    for key, r, res in g["spin"]:
        rows.append(_err(key, res["P_W"], s[0] + s[1] * abs(res["yaw_rate_rad_s"]), "W", r.held_out)
                    | {"fit": "turn_spot"})

    # turning while driving at ARC_MPS: P(v, w) - P_flat(v) = a0 + a1 |w|
    tr = train("arc")
    a = _lstsq([[1, abs(res["yaw_rate_rad_s"])] for _, _, res in tr],
               [res["P_W"] - P_flat(res["speed_mps"]) for _, _, res in tr])
    for key, r, res in g["arc"]:
        pred = P_flat(res["speed_mps"]) + a[0] + a[1] * abs(res["yaw_rate_rad_s"])
        rows.append(_err(key, res["P_W"], pred, "W", r.held_out) | {"fit": "turn_moving"})

    # flight: hover, forward P(v) = f0 + f2 v^2, climb P = P_h + c1 vz, descent P = P_h + d1 |vz|
    P_h = float(np.mean([res["P_W"] for _, _, res in g["hover"]]))
    tr = train("fly") + [x for x in g["hover"]]
    f = _lstsq([[1, res["speed_mps"] ** 2] for _, _, res in tr], [res["P_W"] for _, _, res in tr])
    for key, r, res in g["fly"] + g["hover"]:
        rows.append(_err(key, res["P_W"], f[0] + f[1] * res["speed_mps"] ** 2, "W", r.held_out) | {"fit": "fly"})
    tr = train("climb")
    c1 = float(_lstsq([[res["vz_mps"]] for _, _, res in tr], [res["P_W"] - P_h for _, _, res in tr])[0])
    for key, r, res in g["climb"]:
        rows.append(_err(key, res["P_W"], P_h + c1 * res["vz_mps"], "W", r.held_out) | {"fit": "fly_climb"})
    tr = train("descent")
    d1 = float(_lstsq([[-res["vz_mps"]] for _, _, res in tr], [res["P_W"] - P_h for _, _, res in tr])[0])
    for key, r, res in g["descent"]:
        rows.append(_err(key, res["P_W"], P_h - d1 * res["vz_mps"], "W", r.held_out) | {"fit": "fly_descent"})
    P_fly = float(f[0] + f[1] * CRUISE_MPS**2)
    climb_rate = FollowerConfig().climb_mps
    fly_climb_J_per_m = max((P_h + c1 * climb_rate) / climb_rate - P_fly / CRUISE_MPS, 0.0)

    # events: morphs (mean), take-off / landing E = a + b h (rise / drop of the chassis)
    tr = train("events")
    morph_df = float(np.mean([res["morph_drive_fly"]["E_J"] for _, _, res in tr]))
    morph_fd = float(np.mean([res["morph_fly_drive"]["E_J"] for _, _, res in tr]))
    to = _lstsq([[1, res["rise_m"]] for _, _, res in tr], [res["takeoff"]["E_J"] for _, _, res in tr])
    # a flight segment of length L between take-off and landing: E = fly_over + (P_fly / v) L (start, stop, settle)
    # E_fly = fly_over + (P_fly / v) |3-D length| + k_fup max(dz, 0) + k_fdn max(-dz, 0)  (dz = h_end - h)

    def seg(r):
        dz = (r.h if r.h_end is None else r.h_end) - r.h
        return float(np.hypot(r.L, dz)), max(dz, 0.0), max(-dz, 0.0)

    fo = _lstsq([[1.0, seg(r)[1], seg(r)[2]] for _, r, _ in tr],
                [res["fly"]["E_J"] - P_fly / CRUISE_MPS * seg(r)[0] for _, r, res in tr])
    fly_over, k_fup, k_fdn = float(fo[0]), max(float(fo[1]), 0.0), max(float(fo[2]), 0.0)
    ld = _lstsq([[1, res["drop_m"]] for _, _, res in tr], [res["land"]["E_J"] for _, _, res in tr])
    # The planner's aerial mode charges a take-off E = takeoff_J + takeoff_J_per_m dz and a landing likewise
    # (m4jax.planning.modes.Mode): the fitted lines, intercepts clipped at 0 (an energy).
    # The flight segment's start / stop overhead is charged with its take-off (every flight starts with one).
    to_a, to_b, ld_a, ld_b = max(to[0] + fly_over, 0.0), max(to[1], 0.0), max(ld[0], 0.0), max(ld[1], 0.0)
    for key, r, res in g["events"]:
        rows.append(_err(key, res["morph_drive_fly"]["E_J"], morph_df, "J", r.held_out) | {"fit": "morph_drive_fly"})
        rows.append(_err(key, res["morph_fly_drive"]["E_J"], morph_fd, "J", r.held_out) | {"fit": "morph_fly_drive"})
        rows.append(_err(key, res["takeoff"]["E_J"], to[0] + to[1] * res["rise_m"], "J", r.held_out)
                    | {"fit": "takeoff"})
        L3, up_, dn_ = seg(r)
        e_fly = fly_over + P_fly / CRUISE_MPS * L3 + k_fup * up_ + k_fdn * dn_
        rows.append(_err(key, res["fly"]["E_J"], e_fly, "J", r.held_out) | {"fit": "fly_segment"})
        rows.append(_err(key, res["land"]["E_J"], ld[0] + ld[1] * res["drop_m"], "J", r.held_out) | {"fit": "land"})
        trip = sum(res[k]["E_J"] for k in ("morph_drive_fly", "takeoff", "fly", "land", "morph_fly_drive"))
        graph = morph_df + to_a + to_b * res["rise_m"] + e_fly - fly_over + ld_a + ld_b * res["drop_m"] + morph_fd
        rows.append(_err(key, trip, graph, "J", r.held_out) | {"fit": "hop_as_planned"})

    # corners: E(a) - E(0) = turn_J_per_rad |a| (and the same line for the time), the follower's own; on tilted
    # planes (turn_J_per_rad + turn_J_per_rad_per_grade tan(slope)) |a|
    corners = {r.angle_deg: res for _, r, res in g["corner"] if not r.slope_deg and not r.relief_m}
    cf = fit_corners({a: res for a, res in corners.items()})
    for row in cf["rows"]:
        key = Rollout("corner", angle_deg=row["angle_deg"]).key
        rows.append(_err(key, row["E_J"], row["E_pred_J"], "J", row["held_out"]) | {"fit": "corner"})
    turn = {k: cf[k] for k in ("turn_J_per_rad", "turn_s_per_rad")}
    tilted = {(r.slope_deg, r.uphill_deg, r.angle_deg): res for _, r, res in g["corner"]
              if r.slope_deg and not r.relief_m}
    if tilted:
        sf = fit_slope_corners(cf, tilted, k_up)
        for row in sf["rows"]:
            key = Rollout("corner", angle_deg=row["angle_deg"], slope_deg=row["slope_deg"],
                          uphill_deg=row["uphill_deg"]).key
            rows.append(_err(key, row["E_J"], row["E_pred_J"], "J", row["held_out"]) | {"fit": "corner_slope"})
        turn |= {k: sf[k] for k in ("turn_J_per_rad_per_grade", "turn_s_per_rad_per_grade")}
    rough = {(r.seed, r.angle_deg): res for _, r, res in g["corner"] if r.relief_m and not r.slope_deg}
    if rough:
        rf = fit_rough_corners(cf, rough)
        for row in rf["rows"]:
            key = Rollout("corner", angle_deg=row["angle_deg"], relief_m=RELIEF_M, seed=row["seed"]).key
            rows.append(_err(key, row["E_J"], row["E_pred_J"], "J", row["held_out"]) | {"fit": "corner_rough"})
        turn |= {k: rf[k] for k in ("turn_J_per_rad_rough", "turn_s_per_rad_rough")}

    params = {
        "drive_flat_W": {"p0": p[0], "p1": p[1], "p2": p[2], "form": "P(v) = p0 + p1 v + p2 v^2, v in m/s"},
        "drive_J_per_m_at_cruise": e_flat,
        "drive_climb_J_per_m": k_up,
        "drive_descent_J_per_m": k_dn,
        "turn_spot_W": {"s0": s[0], "s1": s[1], "form": "P(w) = s0 + s1 |w|, w in rad/s"},
        "turn_moving_extra_W": {"a0": a[0], "a1": a[1], "v_mps": ARC_MPS, "form": "P(v, w) - P(v) = a0 + a1 |w|"},
        "hover_W": P_h,
        "fly_W": {"f0": f[0], "f2": f[1], "form": "P(v) = f0 + f2 v^2"},
        "fly_climb_W_per_mps": c1,
        "fly_descent_W_per_mps": d1,
        "takeoff_J": {"a": to[0], "b": to[1], "form": "E(h) = a + b h (take-off and settling, h: rise in m)"},
        "fly_segment_J": {"overhead": fly_over, "per_m": P_fly / CRUISE_MPS, "per_m_climbed": k_fup,
                          "per_m_descended": k_fdn, "steady_climb_J_per_m": fly_climb_J_per_m,
                          "form": "E = overhead + per_m L3d + per_m_climbed dz+ + per_m_descended dz- (the follower's fly task)"},
        "land_J": {"a": ld[0], "b": ld[1], "form": "E(h) = a + b h (descent and touchdown, h: drop in m)"},
        "morph_drive_fly_J": morph_df,
        "morph_fly_drive_J": morph_fd,
        "morph_s": MORPH_S,
        "corner": turn | {"form": "E(a) = (turn_J_per_rad + turn_J_per_rad_per_grade tan(slope) + turn_J_per_rad_rough "
                                  "rough) |a|, the same for T(a) (a: the corner's turn, rad; beyond the straight path "
                                  "of the same length on the same ground; rough: 1 on ground with relief, 0 on an "
                                  "ideal plane; the follower turning in place)"},
    }
    planner = {
        "drive": {"power_W": P_flat(CRUISE_MPS), "speed_mps": CRUISE_MPS, "climb_J_per_m": k_up, **turn},
        "fly": {"power_W": P_fly, "speed_mps": CRUISE_MPS, "climb_J_per_m": k_fup, "descent_J_per_m": k_fdn,
                "takeoff_J": to_a, "takeoff_J_per_m": to_b, "land_J": ld_a, "land_J_per_m": ld_b},
        "switches": {"drive->fly": {"time_s": MORPH_S, "energy_J": morph_df},
                     "fly->drive": {"time_s": MORPH_S, "energy_J": morph_fd}},
        "not_in_graph": ["downhill driving (drive_descent_J_per_m)"],
    }
    return {"params": _round(params), "planner": _round(planner), "residuals": rows}


def _round(x):
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_round(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return round(float(x), 4)
    return x


def summary_errors(rows: list[dict]) -> dict:
    """``{fit: {"fit_max_abs_pct", "held_out_max_abs_pct"}}``."""
    out: dict = {}
    for r in rows:
        if r["error_pct"] is None:
            continue
        k = out.setdefault(r["fit"], {"fit_max_abs_pct": 0.0, "held_out_max_abs_pct": 0.0})
        field = "held_out_max_abs_pct" if r["held_out"] else "fit_max_abs_pct"
        k[field] = max(k[field], abs(r["error_pct"]))
    return out


# ---------------------------------------------------------------------------------------------------------------
# Output: the data file, figures, the command
# ---------------------------------------------------------------------------------------------------------------


def document(records: dict, command: str) -> dict:
    """The calibration file's content: format, provenance, the fit, its residuals and the rollouts' results."""
    from m4jax.energy.power import params

    F = fit(records)
    p = params("physical")
    return {
        "format": FORMAT,
        "mjcf": "models/m4.xml",
        "mjcf_sha256": mjcf_sha256(),
        "controller_sha256": controller_sha256(),
        "power_model": {"name": p.name, "avionics_W": p.avionics_W, "figure_of_merit": p.rotor.figure_of_merit,
                        "rotor_radius_m": p.rotor.radius_m},
        "command": command,
        "rollout_s": {"warm": next(iter(records.values()))["warm_s"], "measure": next(iter(records.values()))["measure_s"]},
        "planner": F["planner"],
        "params": F["params"],
        "errors": summary_errors(F["residuals"]),
        "residuals": F["residuals"],
        "rollouts": {k: {"rollout": v["rollout"], "result": _round(v["result"])} for k, v in sorted(records.items())},
    }


def figures(records: dict, doc: dict, folder: Path) -> list[Path]:
    """One PNG per fit: measurements (fit: filled, held out: open) and the fitted curve."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    g, P = _groups(records), doc["params"]
    folder.mkdir(parents=True, exist_ok=True)
    out = []

    def pts(ax, xs, ys, held, color="C0", what=""):
        xs, ys, held = np.asarray(xs), np.asarray(ys), np.asarray(held, bool)
        ax.plot(xs[~held], ys[~held], "o", color=color, label=f"{what} fit rollouts".strip())
        if held.any():
            ax.plot(xs[held], ys[held], "o", mfc="none", color=color, ms=9, label=f"{what} held out".strip())

    def save(fig, ax, name, title, xl, yl):
        ax.set_title(title)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = folder / f"{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        out.append(path)

    d = P["drive_flat_W"]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    x = [res["speed_mps"] for _, _, res in g["flat"]]
    pts(ax, x, [res["P_W"] for _, _, res in g["flat"]], [r.held_out for _, r, _ in g["flat"]])
    v = np.linspace(0.1, 1.6, 50)
    ax.plot(v, d["p0"] + d["p1"] * v + d["p2"] * v * v, "-", color="C1", label="P(v) fit")
    save(fig, ax, "drive_flat", "drive, flat ground", "speed, m/s", "electrical power, W")

    fig, ax = plt.subplots(figsize=(5, 3.5))
    gr = [res["dz_m"] / res["dist_m"] for _, _, res in g["slope"]]
    pts(ax, gr, [res["E_J"] / res["dist_m"] for _, _, res in g["slope"]], [r.held_out for _, r, _ in g["slope"]])
    gg = np.linspace(-0.25, 0.25, 51)
    e0 = P["drive_J_per_m_at_cruise"]
    ax.plot(gg, e0 + np.where(gg > 0, P["drive_climb_J_per_m"] * gg, -P["drive_descent_J_per_m"] * gg), "-",
            color="C1", label="fit (at 1 m/s)")
    save(fig, ax, "drive_slope", "drive on slopes, 1 m/s", "grade dz/ds", "energy per metre, J/m")

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, c, col in (("spin", P["turn_spot_W"], "C1"), ("arc", P["turn_moving_extra_W"], "C2")):
        w = [abs(res["yaw_rate_rad_s"]) for _, _, res in g[name]]
        pts(ax, w, [res["P_W"] for _, _, res in g[name]], [r.held_out for _, r, _ in g[name]], col, name)
        ww = np.linspace(0, 1.4, 30)
        if name == "spin":
            ax.plot(ww, c["s0"] + c["s1"] * ww, "-", color="C1", label="fit, on the spot")
        else:
            v0 = ARC_MPS
            ax.plot(ww, d["p0"] + d["p1"] * v0 + d["p2"] * v0 * v0 + c["a0"] + c["a1"] * ww, "--", color="C2",
                    label=f"fit, arc at {v0} m/s")
    save(fig, ax, "turn", "turning (skid steer)", "measured yaw rate, rad/s", "electrical power, W")

    fig, ax = plt.subplots(figsize=(5, 3.5))
    xs = [res["vz_mps"] for k in ("climb", "descent", "hover") for _, _, res in g[k]]
    ys = [res["P_W"] for k in ("climb", "descent", "hover") for _, _, res in g[k]]
    pts(ax, xs, ys, [r.held_out for k in ("climb", "descent", "hover") for _, r, _ in g[k]])
    vz = np.linspace(-1.1, 1.6, 60)
    ax.plot(vz, P["hover_W"] + np.where(vz > 0, P["fly_climb_W_per_mps"] * vz, -P["fly_descent_W_per_mps"] * vz),
            "-", color="C1", label="fit")
    fx = [res["speed_mps"] for _, _, res in g["fly"]]
    ax.plot(fx, [res["P_W"] for _, _, res in g["fly"]], "s", color="C4", label="forward flight (x: speed)")
    save(fig, ax, "fly", "flight", "vertical (or forward) speed, m/s", "electrical power, W")

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, hk, ek, c, col in (("takeoff", "rise_m", ("takeoff",), P["takeoff_J"], "C0"),
                                 ("land", "drop_m", ("land",), P["land_J"], "C1")):
        hs = [res[hk] for _, _, res in g["events"]]
        pts(ax, hs, [sum(res[k]["E_J"] for k in ek) for _, _, res in g["events"]], [r.held_out for _, r, _ in g["events"]],
            col, name)
        hh = np.linspace(0.3, 1.8, 10)
        ax.plot(hh, c["a"] + c["b"] * hh, "-", color=col, label=f"{name} fit")
    save(fig, ax, "takeoff_land", "take-off (to settled) and landing", "height, m", "energy, J")
    return out


def _command(argv) -> str:
    return " ".join(["m4jax", "calibrate", *argv])


def main(argv: list[str] | None = None) -> int:
    import argparse

    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="m4jax calibrate", description=(
        "C MuJoCo rollouts of models/m4.xml with the loop's controllers, metered with the physical power model; "
        "fits the planner's calibrated energy model (docs/energy.md)."))
    ap.add_argument("--out", type=Path, default=Path("out/calibrate"),
                    help="folder for energy_m4.json, the figures and the rollout cache (resumable)")
    ap.add_argument("--workers", type=int, default=1, help="parallel rollout processes")
    ap.add_argument("--warm-s", type=float, default=3.0, help="settling time of a steady rollout, s")
    ap.add_argument("--measure-s", type=float, default=4.0, help="measured time of a steady rollout, s")
    ap.add_argument("--fresh", action="store_true", help="ignore the rollout cache")
    ap.add_argument("--replace-shipped", action="store_true", help="also write models/energy_m4.json")
    ap.add_argument("--no-figures", action="store_true")
    a = ap.parse_args(argv)
    cache = None if a.fresh else a.out / "rollouts"
    recs = run_rollouts(cache_dir=cache, workers=a.workers, warm_s=a.warm_s, measure_s=a.measure_s,
                        log=lambda *x: print(*x, file=sys.stderr, flush=True))
    doc = document(recs, _command(argv))
    text = json.dumps(doc, indent=1) + "\n"
    from m4jax._atomic import write_text

    targets = [a.out / "energy_m4.json"] + ([SHIPPED] if a.replace_shipped else [])
    for t in targets:
        t.parent.mkdir(parents=True, exist_ok=True)
        write_text(t, text)
        print(f"wrote {t}", file=sys.stderr)
    if not a.no_figures:
        for f in figures(recs, doc, a.out / "figures"):
            print(f"wrote {f}", file=sys.stderr)
    pl = doc["planner"]
    print(f"drive {pl['drive']['power_W']:.1f} W at {pl['drive']['speed_mps']} m/s (+{pl['drive']['climb_J_per_m']:.0f} J "
          f"per m climbed); fly {pl['fly']['power_W']:.0f} W (+{pl['fly']['climb_J_per_m']:.0f} J/m climbed; take-off "
          f"{pl['fly']['takeoff_J']:.0f} J + {pl['fly']['takeoff_J_per_m']:.0f} J/m, landing {pl['fly']['land_J']:.0f} J + "
          f"{pl['fly']['land_J_per_m']:.0f} J/m); morph {pl['switches']['drive->fly']['energy_J']:.0f} / "
          f"{pl['switches']['fly->drive']['energy_J']:.0f} J")
    for k, e in doc["errors"].items():
        print(f"  {k:16s} fit max |err| {e['fit_max_abs_pct']:6.2f} %   held-out max |err| {e['held_out_max_abs_pct']:6.2f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())

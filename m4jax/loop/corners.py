"""What a corner of a ground path costs the follower: energy and time of driving a two-leg path with a turn of
``angle_deg`` between its legs, minus those of the straight path of the same length.

The robot starts at rest, yaw 0, on a plane (flat, or tilted: :func:`tilted`) and runs one ``drive`` task of the loop's own
:class:`~m4jax.loop.follow.Follower`, with the headings a plan of the heading lattice gives it (0 on the first
leg, ``a`` on the second: it turns in place at the vertex), along ``(0, 0) -> (L, 0) -> (L + L/2 cos a, L/2 sin a)`` (``L = leg_m``; the second leg is half as long so that a
U-turn does not end where it started),
metered with the physical power model; the straight path (``a = 0``) run the same way is the baseline. What
the difference holds is everything a corner makes the follower do: slow down before the vertex, brake, turn on
the spot, accelerate again. :func:`fit_corners` fits ``E(a) = turn_J_per_rad |a|`` and the same line for the time:
the turn prices of the planner's heading states, which turn in steps of 45 deg, each priced in proportion to its
angle (:mod:`m4jax.loop.calibrate`). On tilted planes the same corners cost more (the skid-steer wheels scrub
against gravity and the turn slows): :func:`fit_slope_corners` fits the growth with the grade,
``turn_J_per_rad + turn_J_per_rad_per_grade tan(slope)``, over the corners' angles and the slope's directions; on
ground with a few centimetres of relief (:data:`RELIEF_M`) they cost more again (the MJCF's sphere wheels scrub on
several contact points at once): :func:`fit_rough_corners` fits that extra, ``turn_J_per_rad_rough``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from m4jax.grid import GridSpec
from m4jax.loop.control import wrap
from m4jax.loop.follow import Follower, FollowerConfig, Task
from m4jax.loop.metrics import EnergyMeter
from m4jax.loop.world import WorldConfig, build_world, reset
from m4jax.terrain import Terrain

LEG_M = 3.0
"""Length of a corner rollout's first leg, m (the second is half of it); long enough to reach cruise speed."""
FIT_ANGLES_DEG = (45.0, 135.0)
"""Corners the turn line is fitted to (multiples of the planner's 45 deg heading step). A U-turn (180 deg) is not
measured: the follower aims along the polyline by its closest point, which a path folded back on itself leaves
ambiguous; the line is extrapolated to it."""
HELD_OUT_ANGLES_DEG = (90.0,)
"""Corners predicted by the fit and compared (the calibration's held-out rows)."""
SLOPE_FIT = tuple((s, u, a) for s in (5.0, 10.0) for u in (0.0, 90.0, 180.0, 270.0) for a in FIT_ANGLES_DEG)
"""Corners on tilted planes the grade term is fitted to: ``(slope_deg, uphill_deg, angle_deg)``, the slope rising
ahead of, left of, behind and right of the first leg (a left turn; a right turn mirrors the left one)."""
SLOPE_HELD_OUT = ((7.5, 45.0, 90.0), (7.5, 225.0, 90.0), (10.0, 135.0, 90.0))
"""Corners on tilted planes predicted by the fit (other grades, directions and angles)."""
RELIEF_M = 0.03
"""Relief of the rough-ground corners (noise amplitude, m): centimetres, as on any generated world or real DEM; the
rollouts find the turn's extra price the same from about 1 cm of noise up (it saturates: ``ROUGH_FULL_M``)."""
ROUGH_FIT = tuple((n, a) for n in (1, 2, 3) for a in FIT_ANGLES_DEG)
"""Corners on rough flat ground the rough term is fitted to: ``(seed, angle_deg)``."""
ROUGH_HELD_OUT = ((4, 90.0), (5, 90.0))
"""Rough-ground corners predicted by the fit (other noise, another angle)."""


class MeteredSim:
    """A :class:`~m4jax.loop.world.World` on ``terrain`` with the physical energy meter: one rollout of the calibration."""

    def __init__(self, terrain: Terrain, flight: bool = False, timestep_s: float = 0.005):
        """Build the world, reset the robot at the terrain's start (yaw 0, flight posture if ``flight``)."""
        self.w = build_world(terrain, WorldConfig(timestep_s=timestep_s))
        reset(self.w, flight_posture=flight, yaw=0.0)
        self.meter = EnergyMeter(self.w, "physical")
        self.dt = float(self.w.model.opt.timestep)
        self.t = 0.0

    def step(self, mode: str) -> None:
        """One physics step, metered as ``mode``."""
        mujoco.mj_step(self.w.model, self.w.data)
        self.meter.step(self.dt, mode)
        self.t += self.dt


def plane(slope_deg: float, length_m: float, width_m: float = 4.0, res: float = 0.1) -> Terrain:
    """A plane rising along +x at ``slope_deg`` (start at x = 1 m, heading +x)."""
    w, h = int(round(length_m / res)), int(round(width_m / res))
    grid = GridSpec(res, (h, w), (0.0, -width_m / 2))
    x = (np.arange(w) + 0.5) * res
    height = np.broadcast_to(np.tan(np.radians(slope_deg)) * x, (h, w)).astype(np.float32)
    return Terrain(f"plane{slope_deg:g}", np.ascontiguousarray(height), grid, (1.0, 0.0), (length_m - 1.0, 0.0))


def tilted(side_m: float, slope_deg: float = 0.0, uphill_deg: float = 0.0, res: float = 0.1, relief_m: float = 0.0,
           seed: int = 0) -> Terrain:
    """A square plane of side ``side_m`` centred on the origin (height 0 there), rising at ``slope_deg`` toward the
    world direction ``uphill_deg`` (0: +x), with ``relief_m`` of fractal noise on top (:func:`m4jax.terrain.generate`'s
    noise alone, amplitude ``relief_m``, ``seed``; 0: an ideal plane); start at the origin."""
    n = int(round(side_m / res))
    grid = GridSpec(res, (n, n), (-side_m / 2, -side_m / 2))
    x, y = grid.cell_centers()
    a = np.radians(uphill_deg)
    h = np.tan(np.radians(slope_deg)) * (x * np.cos(a) + y * np.sin(a))
    if relief_m > 0.0:
        from m4jax.terrain.generate import generate

        off = dict(bumps=False, holes=False, steps=False, rails=False, bars=False, walls=False)
        noise = generate(seed, (n, n), res, noise_amplitude=relief_m, **off)
        h = h + noise - noise[n // 2, n // 2]
    return Terrain("tilted", np.ascontiguousarray(h, np.float32), grid, (0.0, 0.0), (1.0, 0.0))


def corner_path(angle_deg: float, leg_m: float = LEG_M) -> np.ndarray:
    """``(3, 3)`` waypoints (x, y, underside height 0) of the corner rollout with a turn of ``angle_deg``."""
    a, b = np.radians(angle_deg), leg_m / 2
    return np.array([[0.0, 0.0, 0.0], [leg_m, 0.0, 0.0], [leg_m + b * np.cos(a), b * np.sin(a), 0.0]])


def corner_rollout(angle_deg: float, leg_m: float = LEG_M, settle_s: float = 0.5, limit_s: float = 40.0,
                   slope_deg: float = 0.0, uphill_deg: float = 0.0, relief_m: float = 0.0, seed: int = 0) -> dict:
    """Run the follower along :func:`corner_path` on :func:`tilted` ground (``slope_deg`` rising toward
    ``uphill_deg``, relative to the first leg's direction +x; ``relief_m`` of noise, ``seed``); energy (J), time (s, from the first command to the
    task's end), driven distance (m, chassis x-y), yaw turned (rad, summed |increments|) and whether it ended in
    time."""
    sim = MeteredSim(tilted(3 * leg_m + 4.0, slope_deg, uphill_deg, relief_m=relief_m, seed=seed))
    w, d = sim.w, sim.w.data
    for _ in range(int(settle_s / sim.dt)):  # settle on the wheels, at rest
        sim.step("drive")
    d.qpos[:2] = 0.0
    f = Follower(w, FollowerConfig())
    a = np.radians(angle_deg)
    f.set_tasks([Task("drive", corner_path(angle_deg, leg_m), headings=np.array([0.0, a, a]))])
    e0, t0 = sim.meter.total_J, sim.t
    yaw_prev, turned, dist = w.yaw(), 0.0, 0.0
    while not f.done and sim.t - t0 < limit_s:
        p0 = d.qpos[:2].copy()
        f.step(sim.dt)
        sim.step(f.mode)
        dist += float(np.linalg.norm(d.qpos[:2] - p0))
        y = w.yaw()
        turned += abs(float(wrap(y - yaw_prev)))
        yaw_prev = y
    return {"E_J": sim.meter.total_J - e0, "T_s": sim.t - t0, "dist_m": dist, "turned_rad": turned,
            "ok": bool(f.done), "upright": float(w.rotation()[2, 2])}


def _slope_through_origin(x, y) -> float:
    """Least-squares ``k`` of ``y = k x`` (a price: clipped at 0)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    return max(float(x @ y / (x @ x)), 0.0)


def fit_corners(results: dict[float, dict]) -> dict:
    """Fit the corner line through the origin to ``{angle_deg: corner_rollout(...)}`` (0 deg must be among them:
    the baseline).

    Returns ``{"turn_J_per_rad", "turn_s_per_rad"}``, least squares over :data:`FIT_ANGLES_DEG` of the corner's
    energy and time beyond the straight path against the turn in radians (clipped at 0), and ``"rows"``: per angle
    the measured and predicted corner energy and time."""
    base = results[0.0]
    fit = [a for a in FIT_ANGLES_DEG if a in results]
    if not fit:
        raise ValueError(f"fit_corners needs one of {FIT_ANGLES_DEG} beside 0 deg, got {sorted(results)}")
    x = np.radians(fit)
    e = np.array([results[a]["E_J"] - base["E_J"] for a in fit])
    t = np.array([results[a]["T_s"] - base["T_s"] for a in fit])
    out = {"turn_J_per_rad": _slope_through_origin(x, e), "turn_s_per_rad": _slope_through_origin(x, t)}
    rows = []
    for a, res in sorted(results.items()):
        if a == 0.0:
            continue
        r = np.radians(a)
        rows.append({"angle_deg": a, "held_out": a not in FIT_ANGLES_DEG,
                     "E_J": res["E_J"] - base["E_J"], "E_pred_J": out["turn_J_per_rad"] * r,
                     "T_s": res["T_s"] - base["T_s"], "T_pred_s": out["turn_s_per_rad"] * r})
    return out | {"rows": rows}


def path_climb_m(angle_deg: float, slope_deg: float, uphill_deg: float, leg_m: float = LEG_M) -> float:
    """Height the legs of a corner path (:func:`corner_path`; 0 deg: the straight path) gain on :func:`tilted`
    ground, summed over rising legs only (what the planner's moves charge ``climb_J_per_m`` for), m."""
    p = corner_path(angle_deg, leg_m)[:, :2] if angle_deg else np.array([[0.0, 0.0], [1.5 * leg_m, 0.0]])
    u = np.radians(uphill_deg)
    z = np.tan(np.radians(slope_deg)) * (p[:, 0] * np.cos(u) + p[:, 1] * np.sin(u))
    return float(np.maximum(np.diff(z), 0.0).sum())


def fit_slope_corners(flat: dict, results: dict[tuple[float, float, float], dict], climb_J_per_m: float) -> dict:
    """Fit the grade term of the turn price to corners on tilted planes.

    ``flat``: :func:`fit_corners`'s result (the flat line, kept); ``results``: ``{(slope_deg, uphill_deg,
    angle_deg): corner_rollout(...)}``, with the straight baselines ``angle_deg = 0`` of every ``(slope, uphill)``.
    Each corner's energy beyond its straight baseline, less the difference in climbing the two paths' legs do
    (``climb_J_per_m`` x the height their rising legs gain: the planner's moves charge that, not its turns), is
    modelled as ``(turn_J_per_rad + k tan(slope)) a`` (``a``: the turn, rad) and ``k`` fitted by least squares
    (through zero: on flat ground the flat line holds) over the rows in :data:`SLOPE_FIT`; the same for the time
    (both paths have the same length). Returns ``{"turn_J_per_rad_per_grade",
    "turn_s_per_rad_per_grade", "rows"}`` (rows: measured and predicted, fit and held out); a corner that did not
    end in time is refused (the fit would price a stall)."""
    xs, es, ts, rows = [], [], [], []
    for (s, u, a), res in sorted(results.items()):
        if a == 0.0:
            continue
        base = results.get((s, u, 0.0))
        if base is None:
            raise ValueError(f"corner on a {s:g} deg slope uphill {u:g} deg has no straight baseline")
        if not (res["ok"] and base["ok"]):
            raise ValueError(f"corner {a:g} deg on a {s:g} deg slope uphill {u:g} deg did not end in time")
        r, g = np.radians(a), np.tan(np.radians(s))
        climb = climb_J_per_m * (path_climb_m(a, s, u) - path_climb_m(0.0, s, u))
        de = res["E_J"] - base["E_J"] - climb - flat["turn_J_per_rad"] * r
        dt = res["T_s"] - base["T_s"] - flat["turn_s_per_rad"] * r
        rows.append((s, u, a, r, g, de, dt, res, base, climb))
        if (s, u, a) in SLOPE_FIT:
            xs.append(r * g)
            es.append(de)
            ts.append(dt)
    if not xs:
        raise ValueError(f"fit_slope_corners needs the corners of SLOPE_FIT, got {sorted(results)}")
    k_e, k_t = _slope_through_origin(xs, es), _slope_through_origin(xs, ts)
    out = []
    for s, u, a, r, g, _, _, res, base, climb in rows:
        out.append({"slope_deg": s, "uphill_deg": u, "angle_deg": a, "held_out": (s, u, a) not in SLOPE_FIT,
                    "E_J": res["E_J"] - base["E_J"] - climb, "E_pred_J": (flat["turn_J_per_rad"] + k_e * g) * r,
                    "T_s": res["T_s"] - base["T_s"], "T_pred_s": (flat["turn_s_per_rad"] + k_t * g) * r})
    return {"turn_J_per_rad_per_grade": k_e, "turn_s_per_rad_per_grade": k_t, "rows": out}


def fit_rough_corners(flat: dict, results: dict[tuple[int, float], dict]) -> dict:
    """Fit the rough-ground term of the turn price to corners on rough flat ground.

    ``results``: ``{(seed, angle_deg): corner_rollout(..., relief_m=RELIEF_M, seed=seed)}`` with the straight
    baseline ``angle_deg = 0`` of every seed. Each corner's energy beyond its baseline is modelled as
    ``(turn_J_per_rad + k) a`` and ``k`` fitted by least squares over :data:`ROUGH_FIT`; the same for the time.
    Returns ``{"turn_J_per_rad_rough", "turn_s_per_rad_rough", "rows"}``; a corner that did not end in time is
    refused."""
    xs, es, ts, rows = [], [], [], []
    for (n, a), res in sorted(results.items()):
        if a == 0.0:
            continue
        base = results.get((n, 0.0))
        if base is None:
            raise ValueError(f"rough corner seed {n} has no straight baseline")
        if not (res["ok"] and base["ok"]):
            raise ValueError(f"rough corner {a:g} deg, seed {n}, did not end in time")
        r = np.radians(a)
        rows.append((n, a, r, res, base))
        if (n, a) in ROUGH_FIT:
            xs.append(r)
            es.append(res["E_J"] - base["E_J"] - flat["turn_J_per_rad"] * r)
            ts.append(res["T_s"] - base["T_s"] - flat["turn_s_per_rad"] * r)
    if not xs:
        raise ValueError(f"fit_rough_corners needs the corners of ROUGH_FIT, got {sorted(results)}")
    k_e, k_t = _slope_through_origin(xs, es), _slope_through_origin(xs, ts)
    out = [{"seed": n, "angle_deg": a, "held_out": (n, a) not in ROUGH_FIT, "E_J": res["E_J"] - base["E_J"],
            "E_pred_J": (flat["turn_J_per_rad"] + k_e) * r, "T_s": res["T_s"] - base["T_s"],
            "T_pred_s": (flat["turn_s_per_rad"] + k_t) * r} for n, a, r, res, base in rows]
    return {"turn_J_per_rad_rough": k_e, "turn_s_per_rad_rough": k_t, "rows": out}

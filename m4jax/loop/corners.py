"""What a corner of a ground path costs the follower: energy and time of driving a two-leg path with a turn of
``angle_deg`` between its legs, minus those of the straight path of the same length.

The robot starts at rest, yaw 0, on a flat plane and runs one ``drive`` task of the loop's own
:class:`~m4jax.loop.follow.Follower`, with the headings a plan of the heading lattice gives it (0 on the first
leg, ``a`` on the second: it turns in place at the vertex), along ``(0, 0) -> (L, 0) -> (L + L/2 cos a, L/2 sin a)`` (``L = leg_m``; the second leg is half as long so that a
U-turn does not end where it started),
metered with the physical power model; the straight path (``a = 0``) run the same way is the baseline. What
the difference holds is everything a corner makes the follower do: slow down before the vertex, brake, turn on
the spot, accelerate again. :func:`fit_corners` fits ``E(a) = turn_J_per_rad |a|`` and the same line for the time:
the turn prices of the planner's heading states, which turn in steps of 45 deg, each priced in proportion to its
angle (:mod:`m4jax.loop.calibrate`).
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


def _flat(side_m: float, res: float = 0.1) -> Terrain:
    n = int(round(side_m / res))
    grid = GridSpec(res, (n, n), (-side_m / 2, -side_m / 2))
    return Terrain("flat", np.zeros((n, n), np.float32), grid, (0.0, 0.0), (1.0, 0.0))


def corner_path(angle_deg: float, leg_m: float = LEG_M) -> np.ndarray:
    """``(3, 3)`` waypoints (x, y, underside height 0) of the corner rollout with a turn of ``angle_deg``."""
    a, b = np.radians(angle_deg), leg_m / 2
    return np.array([[0.0, 0.0, 0.0], [leg_m, 0.0, 0.0], [leg_m + b * np.cos(a), b * np.sin(a), 0.0]])


def corner_rollout(angle_deg: float, leg_m: float = LEG_M, settle_s: float = 0.5, limit_s: float = 40.0) -> dict:
    """Run the follower along :func:`corner_path`; energy (J), time (s, from the first command to the task's end),
    driven distance (m, chassis x-y), yaw turned (rad, summed |increments|) and whether it ended in time."""
    sim = MeteredSim(_flat(3 * leg_m + 4.0))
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
    out = {"turn_J_per_rad": max(float(x @ e / (x @ x)), 0.0), "turn_s_per_rad": max(float(x @ t / (x @ x)), 0.0)}
    rows = []
    for a, res in sorted(results.items()):
        if a == 0.0:
            continue
        r = np.radians(a)
        rows.append({"angle_deg": a, "held_out": a not in FIT_ANGLES_DEG,
                     "E_J": res["E_J"] - base["E_J"], "E_pred_J": out["turn_J_per_rad"] * r,
                     "T_s": res["T_s"] - base["T_s"], "T_pred_s": out["turn_s_per_rad"] * r})
    return out | {"rows": rows}

"""The closed loop: MuJoCo -> cameras -> elevation map -> traversability -> costmap -> plan -> follower.

One :func:`run` drives one robot (``"m4"`` or ``"drone"``) on one terrain until the task queue is done or the
time limit passes, and returns its summary. Everything is deterministic for a seed (C MuJoCo, seeded sensor
noise, the CPU planner); the seed only enters the sensor noise and the log's cloud subsampling.

Replanning (M4): at a fixed rate (``replan_s``) and at once when the path becomes invalid, i.e. when the
remaining ground path crosses a cell that the current map forbids (traversability below the threshold, inflated
by the robot radius). A plan always starts on the ground, so the M4 replans only while driving; flight hops are
short and their altitude follows the map (see :mod:`m4jax.loop.follow`). The drone plans once at the start and
then only adjusts its altitude to the map (raise-only).

Unknown cells: the optimistic policy of :mod:`m4jax.loop.sensing`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Literal

import jax.numpy as jnp
import mujoco
import numpy as np

from m4jax._filters import disc_max
from m4jax.loop.control import closest_on_path
from m4jax.loop.follow import Follower, FollowerConfig, Task, tasks_from_plan
from m4jax.loop.log import RunRecorder
from m4jax.loop.metrics import EnergyMeter, model_energy, path_length
from m4jax.loop.sensing import RayCameras, SensedMap, SensorConfig, TruthMap
from m4jax.loop.world import World, WorldConfig, build_world, reset
from m4jax.planning import drone_plan, plan
from m4jax.planning.modes import EnergyModel, thesis_modes
from m4jax.terrain import Terrain, scenario
from m4jax.traversability import classical_traversability


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Settings of one closed-loop run."""

    robot: Literal["m4", "drone"] = "m4"
    """``m4`` drives, morphs and flies; ``drone`` is the same body folded into its flight posture, flight only."""
    map: Literal["truth", "sensed"] = "sensed"
    """``truth``: the planner sees the terrain; ``sensed``: only what the cameras mapped (optimistic unknowns)."""
    seed: int = 0
    replan_s: float = 2.0
    """Fixed replanning period (s of simulated time) while driving."""
    keep_margin_m: float | None = 1.0
    """Hysteresis of the periodic replan (None: off, every periodic plan is taken): while the robot drives the
    plan's first ground segment, the current plan is kept if its whole remaining ground path is still allowed on
    the map, the robot advanced at least ``keep_progress_m`` along it since the last replan (a stuck or circling
    robot always takes the new plan), and the new plan would save less than this many metres of driving (in the
    planner's energy). A replan forced by an invalid path is always taken."""
    keep_progress_m: float = 0.3
    log_hz: float = 10.0
    flush_s: float = 5.0
    """Rewrite the log file every this many simulated seconds."""
    max_time_s: float | None = None
    """Give up after this long (default: 2.5 x (truth) or 4 x (sensed) the true-map plan's time, + 30 s)."""
    plan_drive_W: float | None = 15.0
    """Drive power the M4's loop planner uses (W at the drive speed); ``None``: the energy model's (1 W). 15 W is
    what the wheels measurably spend per driven metre on the four true-map runs (14 J/m overall: ~5 J/m on
    straight runs, 13-22 J/m with the maze's turns and the hills), so the planner weighs exploring on the ground
    against flying with the costs the robot pays. The metrics and the reference plan always use the energy model."""
    goal_tol_m: float = 0.35
    snap_tolerance_m: float = 0.8
    """Start/goal cells the current map forbids snap to the nearest allowed cell within this (m)."""
    world: WorldConfig = WorldConfig()
    follower: FollowerConfig = FollowerConfig()
    sensors: SensorConfig = SensorConfig()


def _forbidden(height: np.ndarray, res: float, energy: EnergyModel) -> np.ndarray:
    """Cells a ground mode may not enter on this map (classical score < threshold, inflated by the radius)."""
    trav = classical_traversability(height, res)
    bad = (trav < energy.traversability_threshold).astype(jnp.float32)
    return np.asarray(disc_max(bad, energy.robot_radius_m / res) >= 0.5)


def _path_blocked(path_xy: np.ndarray, xy: np.ndarray, forbidden: np.ndarray, grid, skip_m: float = 0.4,
                  horizon_m: float = 3.0) -> bool:
    """Whether the polyline ahead of ``xy`` (from ``skip_m`` to ``horizon_m`` along it) enters a forbidden cell.
    Farther changes wait for the periodic replan, so map noise far away does not make the robot dither."""
    pts = [xy]
    pts += list(path_xy[np.argmin(np.linalg.norm(path_xy - xy, axis=1)):])
    pts = np.asarray(pts)
    samples, run = [], 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(int(np.linalg.norm(b - a) / 0.05), 1)
        for f in np.arange(n) / n:
            p = a + f * (b - a)
            if skip_m <= run <= horizon_m:
                samples.append(p)
            run += np.linalg.norm(b - a) / n
    if not samples:
        return False
    rc = grid.world_to_cell(np.asarray(samples))
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < grid.shape[0]) & (rc[:, 1] >= 0) & (rc[:, 1] < grid.shape[1])
    rc = rc[ok]
    return bool(forbidden[rc[:, 0], rc[:, 1]].any())


def _length_left(path_xy: np.ndarray, xy: np.ndarray) -> float:
    """Polyline length from the point closest to ``xy`` to the end."""
    if len(path_xy) < 2:
        return 0.0
    i, t, _ = closest_on_path(path_xy, xy)
    seg = np.linalg.norm(np.diff(path_xy, axis=0), axis=1)
    return float((1 - t) * seg[i] + seg[i + 1:].sum())


def _footprint_max_fn(mapper, radius_m: float, ahead_m: float = 1.5):
    """xy -> highest mapped terrain within ``radius_m`` of xy (for the fly altitude floor)."""
    grid = mapper.grid
    k = int(np.ceil(radius_m / grid.resolution))

    def fn(xy, direction=None, ahead=ahead_m):
        h = mapper.height()
        pts = [np.asarray(xy, float)]
        if direction is not None and np.linalg.norm(direction[:2]) > 1e-6:
            u = direction[:2] / np.linalg.norm(direction[:2])
            pts += [pts[0] + u * s for s in np.arange(0.2, ahead + 1e-9, 0.2)]
        best = -np.inf
        for p in pts:
            r, c = grid.world_to_cell(p)
            r0, r1 = max(r - k, 0), min(r + k + 1, grid.shape[0])
            c0, c1 = max(c - k, 0), min(c + k + 1, grid.shape[1])
            if r0 < r1 and c0 < c1:
                best = max(best, float(h[r0:r1, c0:c1].max()))
        return best

    return fn


def _landing_spot_fn(mapper, radius_m: float, search_m: float = 1.0, step_m: float = 0.15):
    """xy -> the nearest cell within ``search_m`` of xy whose disc of ``radius_m`` holds no terrain more than
    ``step_m`` above the lowest terrain at that cell (so the rotors clear the walls while landing); None if none."""
    from scipy import ndimage

    grid = mapper.grid
    k = int(np.ceil(radius_m / grid.resolution))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    disc = yy**2 + xx**2 <= k * k

    def fn(xy):
        h = mapper.height()
        clear = ndimage.maximum_filter(h, footprint=disc, mode="nearest") - ndimage.minimum_filter(h, size=3) <= step_m
        r, c = grid.world_to_cell(np.asarray(xy, float))
        s = int(np.ceil(search_m / grid.resolution))
        r0, r1 = max(r - s, 0), min(r + s + 1, grid.shape[0])
        c0, c1 = max(c - s, 0), min(c + s + 1, grid.shape[1])
        rr, cc = np.nonzero(clear[r0:r1, c0:c1])
        if len(rr) == 0:
            return None
        dist = np.hypot(rr + r0 - r, cc + c0 - c)
        i = int(np.argmin(dist))
        if dist[i] > s:
            return None
        return np.asarray(grid.cell_to_world(np.array([rr[i] + r0, cc[i] + c0])), float)

    return fn


def run(terrain: Terrain | str, cfg: LoopConfig = LoopConfig(), energy: EnergyModel | None = None,
        log_path=None, progress: Callable[[dict], None] | None = None) -> dict:
    """Run the closed loop once; return the summary dict (also stored in the log). See the module docstring."""
    terrain = scenario(terrain) if isinstance(terrain, str) else terrain
    energy = energy or thesis_modes()
    drone = cfg.robot == "drone"
    if cfg.robot not in ("m4", "drone") or cfg.map not in ("truth", "sensed"):
        raise ValueError(f"robot must be 'm4' or 'drone' and map 'truth' or 'sensed', got {cfg.robot!r}, {cfg.map!r}")
    grid = terrain.grid
    world = build_world(terrain, cfg.world)
    reset(world, flight_posture=drone)
    rec = RunRecorder(log_path, terrain, seed=cfg.seed)
    wall0 = time.perf_counter()

    loop_energy = energy if cfg.plan_drive_W is None else dataclasses.replace(energy, modes=tuple(
        dataclasses.replace(md, power_W=float(cfg.plan_drive_W)) if md.ground else md for md in energy.modes))

    def make_plan(height, xy, *, snap, model=loop_energy):
        if drone:
            return drone_plan(height, grid, xy, terrain.goal, energy=model)
        trav = {"drive": classical_traversability(height, grid.resolution)}
        return plan(height, grid, xy, terrain.goal, energy=model, traversability=trav, snap_tolerance_m=snap)

    truth_plan = make_plan(terrain.height, terrain.start, snap=cfg.snap_tolerance_m, model=energy)
    if not truth_plan.reachable:
        raise ValueError(f"scenario {terrain.name!r}: the goal is unreachable even on the true map")
    rec.truth_plan = (np.asarray(truth_plan.waypoints, np.float32), list(truth_plan.modes))
    mapper = TruthMap(terrain.height, grid) if cfg.map == "truth" else SensedMap(
        grid, RayCameras(cfg.sensors, cfg.seed), ground_z=world.ground_z(terrain.start))
    follower = Follower(world, cfg.follower, flight_posture=drone)
    follower.height_map = _footprint_max_fn(mapper, cfg.follower.footprint_m)
    follower.landing_spot = _landing_spot_fn(mapper, cfg.follower.footprint_m + 0.1)
    meter = EnergyMeter(world, energy)
    m, d = world.model, world.data
    dt = float(m.opt.timestep)
    z_floor = float(np.min(terrain.height)) - 1.0  # below every ground point: the robot has left the world
    t_max = cfg.max_time_s or (2.5 if cfg.map == "truth" else 4.0) * truth_plan.time_s + 30.0
    st = dict(t=0.0, plans=0, plan_failures=0, invalid_replans=0, e_model=0.0, last_frame=None, pending_pts=None,
              first_plan=None, morphs=0, forbidden=None, plan_wall_s=0.0, kept=0, cur_E=None, cur_task=None, cur_L0=0.0, cur_left=0.0,
              path_pts=[], final_approach=False)
    drive_J_per_m = next(md.power_W / md.speed_mps for md in loop_energy.modes if md.ground)

    def replan(reason: str) -> bool:
        xy = d.qpos[:2].copy()
        t0 = time.perf_counter()
        try:
            p = make_plan(mapper.height(), xy, snap=cfg.snap_tolerance_m)
        except (ValueError, RuntimeError) as err:  # start/goal forbidden on this map, extraction stall
            st["plan_failures"] += 1
            st["last_plan_error"] = str(err)[:200]
            return False
        finally:
            st["plan_wall_s"] += time.perf_counter() - t0
        if not p.reachable:
            st["plan_failures"] += 1
            return False
        task = follower.task
        if cfg.keep_margin_m is not None and reason == "periodic" and task is not None and task is st["cur_task"]:
            path = task.waypoints[:, :2]
            left = _length_left(path, xy)
            progress = st["cur_left"] - left
            st["cur_left"] = left
            forb = _forbidden(mapper.height(), grid.resolution, energy)
            valid = not _path_blocked(path, xy, forb, grid, horizon_m=np.inf)
            remaining = st["cur_E"] - drive_J_per_m * (st["cur_L0"] - left)
            if valid and progress >= cfg.keep_progress_m and p.energy_J > remaining - cfg.keep_margin_m * drive_J_per_m:
                st["kept"] += 1
                return True
        st["plans"] += 1
        st["first_plan"] = st["first_plan"] or p
        rec.plan(st["t"], p)
        if mapper.kind == "sensed":
            rec.map_snapshot(st["t"], mapper.height(), mapper.known())
        follower.set_tasks(tasks_from_plan(p, energy, drone=drone))
        st["cur_E"], st["cur_task"] = float(p.energy_J), follower.task
        if follower.task is not None and follower.task.kind == "drive":
            st["cur_L0"] = st["cur_left"] = _length_left(follower.task.waypoints[:, :2], xy)
        return True

    def log_frame(t):
        pose = world.pose7()
        mode = follower.mode
        # The model's ground climb is the terrain's ascent along the path: on the ground, use the terrain under the
        # robot (+ ride height, continuous with the chassis at take-off), not the chassis, whose bobbing on slopes
        # and when braking would count as climbing.
        p = pose[:3].copy()
        if mode == "drive":
            p[2] = world.ground_z(p[:2]) + world.ride_height_m
        last = st["last_frame"]
        if last is not None:
            seg = model_energy(np.array([last[0], t]), np.stack([last[1], p]), [last[2], mode], energy)
            st["e_model"] += seg["total_J"]
        st["last_frame"] = (t, p, mode)
        st["path_pts"].append(p)
        rec.frame(t, pose, mode, follower.kind, meter.total_J, st["e_model"])
        if st["pending_pts"] is not None:
            rec.points(st["pending_pts"])
            st["pending_pts"] = None

    sense_dt = 1.0 / cfg.sensors.rate_hz
    next_sense = next_plan = next_log = 0.0
    next_flush = cfg.flush_s
    need_plan = True
    prev_kind = follower.kind
    try:
        while st["t"] < t_max:
            t = st["t"]
            if mapper.kind == "sensed" and t >= next_sense - 1e-9:
                st["pending_pts"] = mapper.observe(world, t)
                next_sense += sense_dt
                if follower.kind == "drive" and not drone:
                    forb = _forbidden(mapper.height(), grid.resolution, energy)
                    if _path_blocked(follower.task.waypoints[:, :2], d.qpos[:2], forb, grid):
                        need_plan = True
                        st["invalid_replans"] += 1
            can_replan = (follower.kind in ("drive", "idle") and follower.posture == ("fly" if drone else "drive")
                          and not (drone and st["plans"] > 0))
            if can_replan and (need_plan or (not drone and t >= next_plan)) and not (follower.done and st["plans"]):
                replan("invalid" if need_plan else "periodic")
                need_plan = False
                next_plan = t + cfg.replan_s
            if t >= next_log - 1e-9:
                log_frame(t)
                next_log += 1.0 / cfg.log_hz
            if follower.done and st["plans"]:
                # The last plan may end short of the goal: when the sensed map forbids the goal cell, the planner
                # snaps the goal to the nearest allowed cell (<= snap_tolerance_m). The M4 then drives the rest
                # straight, once, on the ground (the scenario's goal is on drivable ground by construction).
                gap = np.asarray(terrain.goal) - d.qpos[:2]
                if (not drone and not st["final_approach"] and follower.posture == "drive"
                        and cfg.goal_tol_m < float(np.hypot(*gap)) <= cfg.snap_tolerance_m + 0.2):
                    st["final_approach"] = True
                    z = world.ground_z(d.qpos[:2]) + world.ride_height_m
                    goal3 = [terrain.goal[0], terrain.goal[1], world.ground_z(terrain.goal) + world.ride_height_m]
                    follower.set_tasks([Task("drive", np.array([[d.qpos[0], d.qpos[1], z], goal3]))])
                else:
                    break
            follower.step(dt)
            mujoco.mj_step(m, d)
            meter.step(dt)
            st["t"] = t + dt
            if follower.kind != prev_kind:
                st["morphs"] += prev_kind == "morph"
                prev_kind = follower.kind
            if not np.isfinite(d.qpos).all():
                raise FloatingPointError(f"simulation diverged at t = {st['t']:.2f} s")
            if d.qpos[2] < z_floor:  # off the height field's edge: nothing below but a fall for the rest of the run
                st["fell"] = f"fell off the terrain at t = {st['t']:.2f} s near ({d.qpos[0]:.2f}, {d.qpos[1]:.2f}) m"
                break
            if st["t"] >= next_flush:
                rec.summary = _summary(terrain, cfg, energy, world, rec, meter, truth_plan, st, follower, wall0)
                rec.flush()
                next_flush += cfg.flush_s
                if progress:
                    progress(rec.summary)
        log_frame(st["t"])
        rec.status = f"failed: {st['fell']}" if st.get("fell") else "done"
    except Exception as err:
        rec.status = f"crashed: {type(err).__name__}: {err}"
        rec.summary = _summary(terrain, cfg, energy, world, rec, meter, truth_plan, st, follower, wall0)
        rec.flush()
        raise
    rec.summary = _summary(terrain, cfg, energy, world, rec, meter, truth_plan, st, follower, wall0)
    rec.flush()
    if progress:
        progress(rec.summary)
    return rec.summary


def _summary(terrain, cfg, energy, world: World, rec: RunRecorder, meter, truth_plan, st, follower, wall0) -> dict:
    times = np.asarray(rec.times)
    pos = np.asarray(rec.poses).reshape(-1, 7)[:, :3]
    modes = rec.modes
    path = np.asarray(st["path_pts"]).reshape(-1, 3) if len(st["path_pts"]) == len(times) else pos
    me = model_energy(times, path, modes, energy) if len(times) else {"total_J": 0.0, "J": {}, "m": {}, "s": {}}
    xy = world.data.qpos[:2]
    R = world.rotation()
    goal_dist = float(np.hypot(*(np.asarray(terrain.goal) - xy)))
    on_ground = follower.posture == ("fly" if cfg.robot == "drone" else "drive") and follower.done
    success = bool(rec.status == "done" and follower.done and goal_dist <= cfg.goal_tol_m and R[2, 2] > 0.8 and on_ground)
    fp = st["first_plan"]
    return {
        "scenario": terrain.name, "robot": cfg.robot, "map": cfg.map, "seed": cfg.seed, "status": rec.status,
        "success": success, "goal_dist_m": round(goal_dist, 3), "time_s": round(float(st["t"]), 2),
        "distance_m": round(path_length(pos), 2),
        "distance_by_mode_m": {k: round(v, 2) for k, v in me["m"].items()},
        "time_by_mode_s": {k: round(v, 2) for k, v in me["s"].items()},
        "morphs": int(st["morphs"]),
        "energy_actuator_J": round(meter.total_J, 1),
        "energy_actuator_by_group_J": {k: round(v, 1) for k, v in meter.J.items()},
        "energy_model_J": round(me["total_J"], 1),
        "energy_model_by_mode_J": {k: round(v, 1) for k, v in me["J"].items()},
        "planned": {"energy_J": round(truth_plan.energy_J, 1), "time_s": round(truth_plan.time_s, 2),
                    "length_m": round(truth_plan.length_m, 2), "switches": truth_plan.mode_switches,
                    "modes": sorted({s.mode for s in truth_plan.segments})},
        "first_loop_plan_energy_J": round(fp.energy_J, 1) if fp is not None else None,
        "plans": st["plans"], "plan_failures": st["plan_failures"], "invalid_replans": st["invalid_replans"],
        "fly_timeouts": follower.fly_timeouts, "plans_kept": st["kept"],
        "modes_used": sorted(set(modes)), "wall_s": round(time.perf_counter() - wall0, 1),
        "plan_wall_s": round(st["plan_wall_s"], 1),
    }

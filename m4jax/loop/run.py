"""The closed loop: MuJoCo -> cameras -> elevation map -> traversability -> costmap -> plan -> follower.

One :func:`run` drives one robot (``"m4"`` or ``"drone"``) on one terrain until the task queue is done or the
time limit passes, and returns its summary. Everything is deterministic for a seed (C MuJoCo, seeded sensor
noise, the CPU planner); the seed only enters the sensor noise and the log's cloud subsampling.

Each physics step runs, in order: :func:`_sense` (cameras into the map at ``SensorConfig.rate_hz``, and the
path-validity test), the replan (:func:`_replan_due`, :func:`_replan`, :func:`_take_plan`), :func:`_maybe_log`,
:func:`_goal_reached` (stop, the final straight approach, or a replan after an escape hop), :func:`_physics_step`
(follower, ``mj_step``, energy meter, blocked spots into the map), :func:`_check_fall`, :func:`_check_stuck` (the
watchdog, at the log rate) and :func:`_maybe_flush`. The loop's own bookkeeping is a :class:`LoopState`,
replaced (never mutated) by those steps; the simulation objects of :class:`_Run` (MuJoCo data, follower, map,
meter, recorder) change in place.

Replanning (M4): at a fixed rate (``replan_s``) and at once when the path becomes invalid, i.e. when the
remaining ground path crosses a cell that the current map forbids (traversability below the threshold, inflated
by the robot radius). A plan always starts on the ground, so the M4 replans only while driving; flight hops are
short and their altitude follows the map (see :mod:`m4jax.loop.follow`). The drone plans once at the start and
then only adjusts its altitude to the map (raise-only).

Where the map and the physics disagree: a drive the robot cannot make (wheels turning, chassis still) makes the
follower back off and the loop forbid the spot and the raised feature there (``_Run.blocked``), then replan; when
no plan can start where the robot stands, an escape hop flies it to the nearest allowed cell
(:func:`m4jax.loop.escape.escape_hop`). A band of ``edge_margin_m`` along the map's edge is forbidden to the loop's planner.

Unknown cells: the policy ``LoopConfig.unknown`` of :mod:`m4jax.planning.unknown` (default optimistic). Ground
scores (``LoopConfig.traversability``: classical by default, or the shipped net) and forbidden cells: :mod:`m4jax.loop.queries`.
"""

from __future__ import annotations

import dataclasses
import inspect
import time
from collections.abc import Callable
from typing import Literal

import mujoco
import numpy as np

from m4jax.loop.escape import escape_hop
from m4jax.loop.follow import Follower, FollowerConfig, Task, tasks_from_plan
from m4jax.loop.log import RunRecorder
from m4jax.loop.metrics import EnergyMeter, model_energy
from m4jax.loop.postures import forbidden_for, ground_scores, start_in_posture
from m4jax.loop.queries import (
    footprint_max_fn,
    landing_spot_fn,
    length_left,
    mark_blocked,
    path_blocked,
    unseen_ahead,
)
from m4jax.loop.sensing import RayCameras, SensedMap, SensorConfig, TruthMap
from m4jax.loop.summary import predicted_curve, summary
from m4jax.loop.world import World, WorldConfig, build_world, reset
from m4jax.planning import drone_plan, plan
from m4jax.planning.calibrated import calibrated_modes
from m4jax.planning.modes import EnergyModel
from m4jax.planning.unknown import DEFAULT_POLICY, check_policy
from m4jax.terrain import Terrain, scenario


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
    plan_drive_W: float | None = None
    """Experiment only: drive power (W at the drive speed) the M4's loop planner uses instead of the energy
    model's. Default ``None``: the loop plans with the same energy model as ``m4jax plan``, the metrics and the
    reference plan."""
    power: Literal["physical", "thesis"] = "physical"
    """Parameter set of the energy meter's power model (:func:`m4jax.energy.power.params`): ``physical`` (DC
    motors, momentum-theory rotors, avionics) or ``thesis`` (1 W drive, 60 W fly, 30 W morph)."""
    goal_tol_m: float = 0.35
    stuck_s: float | None = 60.0
    """Stop the run as stuck once the robot has not come ``stuck_progress_m`` closer to the goal (its best distance
    so far) for this long (simulated s); None: run to the time limit."""
    stuck_progress_m: float = 0.5
    tipped_rad: float = 1.3
    """A chassis tilted more than this (rad; 1.3 is about 75 deg) lies on its side or upside down: the M4 cannot
    right itself, in any mode."""
    tipped_s: float | None = 2.0
    """Stop the run as fallen once the chassis has been tilted past ``tipped_rad`` for this long (simulated s), rather
    than waiting for the stuck watchdog; None: never."""
    edge_margin_m: float = 0.3
    """The loop's planner treats this band along the map's edge as forbidden ground (the costmap already keeps the
    robot radius from the edge): beyond the height field there is nothing, and a robot that overshoots a corner
    of a path along the edge drives off it."""
    snap_tolerance_m: float = 0.8
    """Start/goal cells the current map forbids snap to the nearest allowed cell within this (m)."""
    world: WorldConfig = WorldConfig()
    follower: FollowerConfig = FollowerConfig()
    sensors: SensorConfig = SensorConfig()
    traversability: Literal["net", "classical"] = "classical"
    """Ground score of the loop's plans and path checks (:func:`m4jax.loop.queries.drive_score`): ``classical``
    (default) or ``net`` (the shipped net at the map's resolution through resolution-aware inference, where weights
    exist for ``drive``; else classical). The default stays classical while the net fails sensed runs that the
    classical score completes (docs/loop.md)."""
    unknown: str = DEFAULT_POLICY
    """Unknown-cell policy of the sensed map, a name of :data:`m4jax.planning.unknown.POLICIES`."""
    valid_margin: float = 0.0
    """Path-validity hysteresis: the current path becomes invalid only where the score falls below the planner's
    threshold minus this (:func:`m4jax.loop.queries.forbidden_cells`), so cells near the threshold, which sensor
    noise moves across it, do not force a replan at every camera frame."""


@dataclasses.dataclass(frozen=True)
class LoopState:
    """The loop's bookkeeping between two physics steps; each step returns a new one."""

    t: float = 0.0
    """Simulated time, s."""
    # -- schedule (simulated s) ------------------------------------------------------------------------------
    next_sense: float = 0.0
    next_plan: float = 0.0
    next_log: float = 0.0
    next_flush: float = 0.0
    need_plan: bool = True
    """A replan is due at the next chance (start, or the path ahead became invalid)."""
    prev_kind: str = "idle"
    """The follower's task kind after the previous step (to count finished morphs)."""
    # -- counters (the summary's) ----------------------------------------------------------------------------
    plans: int = 0
    plan_failures: int = 0
    invalid_replans: int = 0
    kept: int = 0
    """Periodic replans that kept the current plan (hysteresis)."""
    morphs: int = 0
    plan_wall_s: float = 0.0
    last_plan_error: str = ""
    last_failed: bool = False
    """The latest replan failed (no plan, or the planner raised)."""
    first_plan: object = None
    """The loop's first accepted plan."""
    # -- the current plan's progress (hysteresis) ------------------------------------------------------------
    cur_E: float | None = None
    """Planner energy of the current plan, J."""
    cur_task: Task | None = None
    """The follower's task when the current plan was taken."""
    cur_L0: float = 0.0
    """Length of the current plan's first drive task when it was taken, m."""
    cur_left: float = 0.0
    """Length of that task left at the last replan, m."""
    # -- logging -----------------------------------------------------------------------------------------------
    e_model: float = 0.0
    """Energy model's cumulative joules along the logged frames."""
    last_frame: tuple | None = None
    """``(t, (3,) position, mode)`` of the last logged frame."""
    path_pts: tuple = ()
    """``(3,)`` positions of the logged frames, ground frames at the terrain + ride height."""
    pending_pts: np.ndarray | None = None
    """``(n, 3)`` camera points waiting for the next logged frame."""
    final_approach: bool = False
    escape_pending: bool = False
    """An escape hop (:func:`m4jax.loop.escape.escape_hop`) is under way: when its queue is done, replan instead of stopping."""
    escapes: int = 0
    invalid_streak: bool = False
    """The replan under way was forced (path invalid, blocked, unseen ground ahead, or the first plan)."""
    backed_off: bool = False
    """The robot backed off once since the last plan it took (a failed forced replan)."""
    unseen_blocks: int = 0
    """Times the drive path just ahead crossed cells the cameras should have seen and had not (then forbidden)."""
    best_goal_m: float = float("inf")
    """Least distance to the goal so far, m (the stuck watchdog)."""
    best_t: float = 0.0
    """When ``best_goal_m`` last improved by ``stuck_progress_m``."""
    stuck: bool = False
    timed_out: bool = False
    fell: str = ""
    """Why the run stopped off the terrain or tipped over ("" while it has not)."""
    tipped_since: float | None = None
    """Since when the chassis has been tilted past ``LoopConfig.tipped_rad`` (None while it is not)."""


@dataclasses.dataclass(frozen=True)
class _Run:
    """What one run holds fixed: its settings and the simulation objects the steps act on."""

    terrain: Terrain
    cfg: LoopConfig
    energy: EnergyModel
    """The energy model of the metrics and of the reference plan."""
    plan_energy: EnergyModel
    """The energy model the loop's planner uses (``LoopConfig.plan_drive_W``)."""
    world: World
    rec: RunRecorder
    truth_plan: object
    mapper: object
    follower: Follower
    meter: EnergyMeter
    t_max: float
    z_floor: float
    """Below every ground point: a chassis under it has left the world."""
    blocked: np.ndarray
    """``(H, W)`` bool, changed in place: cells where the robot was blocked while driving (forbidden from then on)."""
    wall0: float

    @property
    def drone(self) -> bool:
        return self.cfg.robot == "drone"

    @property
    def drive_J_per_m(self) -> float:
        return next(md.power_W / md.speed_mps for md in self.plan_energy.modes if md.ground)


_PLAN_TAKES_HEADING = "start_heading_rad" in inspect.signature(plan).parameters
"""Whether the planner plans over headings from a start yaw (then the loop passes the robot's yaw)."""


def _make_plan(terrain: Terrain, drone: bool, height, xy, *, snap: float, model: EnergyModel, source: str = "net",
               closed=None, yaw: float | None = None):
    """The robot's plan on ``height`` from ``xy`` (heading ``yaw``, where the planner takes one) to the terrain's
    goal (the drone's, or the M4's on the loop's ground score by ``source``, 0 on the ``closed`` cells)."""
    if drone:
        return drone_plan(height, terrain.grid, xy, terrain.goal, energy=model)
    trav = ground_scores(height, terrain.grid.resolution, model, source, closed)  # per ground posture
    kw = {"start_heading_rad": float(yaw)} if yaw is not None and _PLAN_TAKES_HEADING else {}
    return plan(height, terrain.grid, xy, terrain.goal, energy=model, traversability=trav, snap_tolerance_m=snap, **kw)


def check_task(height, grid, start, goal, robot: str = "m4", energy: EnergyModel | None = None,
               source: str = "classical"):
    """The robot's plan on the true ``(H, W)`` map ``height`` from ``start`` to ``goal``, with no snapping, as the
    loop makes it: ``ValueError`` (the planner's message) when the start or goal is off the map, not finite, or in a
    cell the loop's ground score forbids. The plan may be unreachable (``Plan.reachable``); :func:`run` refuses
    such a task."""
    energy = energy or calibrated_modes()
    if robot == "drone":
        return drone_plan(height, grid, start, goal, energy=energy)
    return plan(height, grid, start, goal, energy=energy,
                traversability=ground_scores(height, grid.resolution, energy, source))


def _closed(r) -> np.ndarray:
    """``(H, W)`` bool: the cells closed to ground modes: the unknown-cell policy's and where the robot was blocked
    (plus the edge band)."""
    c = r.mapper.closed()
    return r.blocked if c is None else (np.asarray(c, bool) | r.blocked)


def _start(terrain: Terrain, cfg: LoopConfig, energy: EnergyModel, log_path) -> _Run:
    """Build the world, the reference plan on the true map, the map, the follower and the meters."""
    drone = cfg.robot == "drone"
    grid = terrain.grid
    world = build_world(terrain, cfg.world)
    reset(world, flight_posture=drone)
    rec = RunRecorder(log_path, terrain, seed=cfg.seed)
    wall0 = time.perf_counter()
    plan_energy = energy if cfg.plan_drive_W is None else dataclasses.replace(energy, modes=tuple(
        dataclasses.replace(md, power_W=float(cfg.plan_drive_W)) if md.ground else md for md in energy.modes))
    truth_plan = _make_plan(terrain, drone, terrain.height, terrain.start, snap=cfg.snap_tolerance_m, model=energy,
                            source=cfg.traversability, yaw=world.yaw())
    if not truth_plan.reachable:
        raise ValueError(f"scenario {terrain.name!r}: the goal is unreachable even on the true map")
    rec.truth_plan = (np.asarray(truth_plan.waypoints, np.float32), list(truth_plan.modes))
    rec.predicted = predicted_curve(truth_plan)
    mapper = TruthMap(terrain.height, grid) if cfg.map == "truth" else SensedMap(
        grid, RayCameras(cfg.sensors, cfg.seed), ground_z=world.ground_z(terrain.start), unknown=cfg.unknown)
    follower = Follower(world, cfg.follower, flight_posture=drone)
    follower.height_map = footprint_max_fn(mapper, cfg.follower.footprint_m)
    follower.landing_spot = landing_spot_fn(mapper, cfg.follower.footprint_m + 0.1)
    meter = EnergyMeter(world, cfg.power)
    t_max = cfg.max_time_s or (2.5 if cfg.map == "truth" else 4.0) * truth_plan.time_s + 30.0
    return _Run(terrain=terrain, cfg=cfg, energy=energy, plan_energy=plan_energy, world=world, rec=rec,
                truth_plan=truth_plan, mapper=mapper, follower=follower, meter=meter, t_max=t_max,
                z_floor=float(np.min(terrain.height)) - 1.0, wall0=wall0,
                blocked=_edge_band(grid, cfg.edge_margin_m))


def _edge_band(grid, margin_m: float) -> np.ndarray:
    """``(H, W)`` bool: the cells within ``margin_m`` of the map's edge."""
    k = int(np.ceil(margin_m / grid.resolution - 1e-9))
    band = np.zeros(grid.shape, bool)
    if k > 0:
        band[:k], band[-k:], band[:, :k], band[:, -k:] = True, True, True, True
    return band


def _sense(r: _Run, s: LoopState) -> LoopState:
    """On a sensed map at the camera rate: observe, and flag a replan when the drive path ahead became forbidden."""
    if r.mapper.kind != "sensed" or s.t < s.next_sense - 1e-9:
        return s
    s = dataclasses.replace(s, pending_pts=r.mapper.observe(r.world, s.t),
                            next_sense=s.next_sense + 1.0 / r.cfg.sensors.rate_hz)
    if r.follower.kind == "drive" and not r.drone:
        forb = forbidden_for(r.mapper.height(), r.terrain.grid.resolution, r.energy, r.follower.mode,
                             r.cfg.traversability, _closed(r), r.cfg.valid_margin)
        if path_blocked(r.follower.task.waypoints[:, :2], r.world.data.qpos[:2], forb, r.terrain.grid):
            s = dataclasses.replace(s, need_plan=True, invalid_replans=s.invalid_replans + 1)
        # Never drive into what the cameras should see by now and do not: the shadow beyond a drop-off, which the
        # optimistic map fills at the robot's level.
        hidden = unseen_ahead(r.follower.task.waypoints[:, :2], r.world.data.qpos[:2], r.world.yaw(),
                              r.mapper.known(), r.terrain.grid)
        if len(hidden):
            r.blocked[hidden[:, 0], hidden[:, 1]] = True
            s = dataclasses.replace(s, need_plan=True, unseen_blocks=s.unseen_blocks + 1)
    return s


def _replan_due(r: _Run, s: LoopState) -> bool:
    """Whether to plan now: one is due (flagged, or the period passed while driving, and not while the robot turns,
    on the spot or finishing a stalled turn while driving) and the robot is where a plan may start (on the ground;
    the drone only before its one plan), and the last plan is not finished.

    A periodic replan waits for a turn on the spot to end: planned from a yaw between two of the lattice's headings,
    the next plan may turn the robot back, and a replan every period then holds it turning to and fro."""
    f = r.follower
    can_replan = (f.kind in ("drive", "idle") and (f.posture == "fly") == r.drone
                  and not (r.drone and s.plans > 0))
    due = s.need_plan or (not r.drone and s.t >= s.next_plan and not f.turning)
    return bool(can_replan and due and not (f.done and s.plans and not s.need_plan))


def _replan(r: _Run, s: LoopState, reason: str):
    """``(state, plan or None)``: plan on the current map from the robot's position; the plan to take, or None
    when planning failed or the hysteresis keeps the current plan (``LoopConfig.keep_margin_m``, periodic
    replans only)."""
    cfg, d = r.cfg, r.world.data
    xy = d.qpos[:2].copy()
    t0 = time.perf_counter()
    try:
        p, err = _make_plan(r.terrain, r.drone, r.mapper.height(), xy, snap=cfg.snap_tolerance_m,
                            model=r.plan_energy, source=cfg.traversability, closed=_closed(r),
                            yaw=r.world.yaw()), None
    except (ValueError, RuntimeError) as e:  # start/goal forbidden on this map, extraction stall
        p, err = None, e
    s = dataclasses.replace(s, plan_wall_s=s.plan_wall_s + (time.perf_counter() - t0))
    if err is not None:
        return dataclasses.replace(s, plan_failures=s.plan_failures + 1, last_plan_error=str(err)[:200],
                                   last_failed=True), None
    if not p.reachable:
        return dataclasses.replace(s, plan_failures=s.plan_failures + 1, last_failed=True), None
    s = dataclasses.replace(s, last_failed=False)
    task = r.follower.task
    if cfg.keep_margin_m is not None and reason == "periodic" and task is not None and task is s.cur_task:
        path = task.waypoints[:, :2]
        left = length_left(path, xy)
        advanced = s.cur_left - left
        s = dataclasses.replace(s, cur_left=left)
        forb = forbidden_for(r.mapper.height(), r.terrain.grid.resolution, r.energy, r.follower.mode,
                             cfg.traversability, _closed(r), cfg.valid_margin)
        valid = not path_blocked(path, xy, forb, r.terrain.grid, horizon_m=np.inf)
        per_m = r.drive_J_per_m
        remaining = s.cur_E - per_m * (s.cur_L0 - left)
        if valid and advanced >= cfg.keep_progress_m and p.energy_J > remaining - cfg.keep_margin_m * per_m:
            return dataclasses.replace(s, kept=s.kept + 1), None
    return s, p


def _take_plan(r: _Run, s: LoopState, p) -> LoopState:
    """Record plan ``p`` (and the map it was made on) and hand its tasks to the follower; ``s`` already counts it."""
    f, xy = r.follower, r.world.data.qpos[:2].copy()
    r.rec.plan(s.t, p)
    if r.mapper.kind == "sensed":
        r.rec.map_snapshot(s.t, r.mapper.height(), r.mapper.known())
    f.set_tasks(start_in_posture(tasks_from_plan(p, r.energy, drone=r.drone), f.posture, r.energy,
                                 r.mapper.height(), r.terrain.grid))
    s = dataclasses.replace(s, cur_E=float(p.energy_J), cur_task=f.task, backed_off=False)
    if f.task is not None and f.task.kind == "drive":
        left = length_left(f.task.waypoints[:, :2], xy)
        s = dataclasses.replace(s, cur_L0=left, cur_left=left)
    return s


def _log_frame(r: _Run, s: LoopState, t: float) -> LoopState:
    """Record a frame at ``t`` and add the energy model's cost since the last one."""
    world, mode = r.world, r.follower.mode
    pose = world.pose7()
    # The model's ground climb is the terrain's ascent along the path: on the ground, use the terrain under the
    # robot (+ ride height, continuous with the chassis at take-off), not the chassis, whose bobbing on slopes
    # and when braking would count as climbing.
    p = pose[:3].copy()
    if mode in ("drive", "crouch"):
        p[2] = world.ground_z(p[:2]) + world.ride_height_m
    e_model = s.e_model
    if s.last_frame is not None:
        last = s.last_frame
        e_model += model_energy(np.array([last[0], t]), np.stack([last[1], p]), [last[2], mode], r.energy)["total_J"]
    r.rec.frame(t, pose, mode, r.follower.kind, r.meter.total_J, e_model, r.meter.J)
    if s.pending_pts is not None:
        r.rec.points(s.pending_pts)
    return dataclasses.replace(s, e_model=e_model, last_frame=(t, p, mode), path_pts=(*s.path_pts, p),
                               pending_pts=None)


def _maybe_log(r: _Run, s: LoopState) -> LoopState:
    if s.t < s.next_log - 1e-9:
        return s
    s = _log_frame(r, s, s.t)
    return dataclasses.replace(s, next_log=s.next_log + 1.0 / r.cfg.log_hz)


def _goal_reached(r: _Run, s: LoopState) -> tuple[LoopState, bool]:
    """``(state, stop)``: stop once the task queue of a plan is done, unless the final approach starts.

    The last plan may end short of the goal: when the sensed map forbids the goal cell, the planner snaps the goal
    to the nearest allowed cell (<= ``snap_tolerance_m``). The M4 then drives the rest straight, once, on the
    ground (the scenario's goal is on drivable ground by construction)."""
    f, cfg = r.follower, r.cfg
    if not (f.done and s.plans):
        return s, False
    if s.escape_pending:  # the escape hop landed: plan on from here
        return dataclasses.replace(s, escape_pending=False, need_plan=True), False
    world, d, goal = r.world, r.world.data, r.terrain.goal
    gap = np.asarray(goal) - d.qpos[:2]
    if (not r.drone and not s.final_approach and f.posture != "fly"
            and cfg.goal_tol_m < float(np.hypot(*gap)) <= cfg.snap_tolerance_m + 0.2):
        z = world.ground_z(d.qpos[:2]) + world.ride_height_m
        goal3 = [goal[0], goal[1], world.ground_z(goal) + world.ride_height_m]
        f.set_tasks([Task("drive", np.array([[d.qpos[0], d.qpos[1], z], goal3]))])
        return dataclasses.replace(s, final_approach=True), False
    return s, True


def _physics_step(r: _Run, s: LoopState, dt: float) -> LoopState:
    """One control + physics step: follower, ``mj_step``, energy meter; time and the morph count advance."""
    f = r.follower
    f.step(dt)
    mujoco.mj_step(r.world.model, r.world.data)
    r.meter.step(dt, f.mode)
    s = dataclasses.replace(s, t=s.t + dt)
    for xy, yaw in f.pop_blocked():  # the robot could not drive on: forbid the spot ahead, replan after backing off
        mark_blocked(r.blocked, r.terrain.grid, xy, yaw, height=r.mapper.height())
        s = dataclasses.replace(s, need_plan=True)
    if f.kind != s.prev_kind:
        s = dataclasses.replace(s, morphs=s.morphs + (s.prev_kind == "morph"), prev_kind=f.kind)
    return s


def _check_fall(r: _Run, s: LoopState) -> LoopState:
    """Sets ``fell`` once the chassis is below the terrain's lowest point (off the height field's edge, nothing
    below but a fall for the rest of the run), or has been tilted past ``LoopConfig.tipped_rad`` for
    ``LoopConfig.tipped_s``. Raises ``FloatingPointError`` if the simulation diverged."""
    d, cfg = r.world.data, r.cfg
    if not np.isfinite(d.qpos).all():
        raise FloatingPointError(f"simulation diverged at t = {s.t:.2f} s")
    if d.qpos[2] < r.z_floor:
        return dataclasses.replace(s, fell=f"fell off the terrain at t = {s.t:.2f} s near ({d.qpos[0]:.2f}, "
                                           f"{d.qpos[1]:.2f}) m")
    if cfg.tipped_s is None or r.world.rotation()[2, 2] >= np.cos(cfg.tipped_rad):  # the chassis' z axis, up
        return s if s.tipped_since is None else dataclasses.replace(s, tipped_since=None)
    if s.tipped_since is None:
        return dataclasses.replace(s, tipped_since=s.t)
    if s.t - s.tipped_since >= cfg.tipped_s:
        return dataclasses.replace(s, fell=f"tipped over at t = {s.tipped_since:.2f} s near ({d.qpos[0]:.2f}, "
                                           f"{d.qpos[1]:.2f}) m (tilted past {np.degrees(cfg.tipped_rad):.0f} deg "
                                           f"for {cfg.tipped_s:g} s)")
    return s


def _check_stuck(r: _Run, s: LoopState) -> LoopState:
    """The stuck watchdog (``LoopConfig.stuck_s``): sets ``stuck`` when the best distance to the goal has not
    improved by ``stuck_progress_m`` for ``stuck_s``."""
    cfg = r.cfg
    dist = float(np.hypot(*(np.asarray(r.terrain.goal) - r.world.data.qpos[:2])))
    if dist < s.best_goal_m - cfg.stuck_progress_m or not np.isfinite(s.best_goal_m):
        return dataclasses.replace(s, best_goal_m=dist, best_t=s.t)
    if cfg.stuck_s is not None and s.t - s.best_t > cfg.stuck_s:
        return dataclasses.replace(s, stuck=True)
    return s


def _maybe_flush(r: _Run, s: LoopState, progress) -> LoopState:
    """Every ``flush_s`` of simulated time: rewrite the log with the summary so far, and report it."""
    if s.t < s.next_flush:
        return s
    r.rec.summary = summary(r, s)
    r.rec.flush()
    s = dataclasses.replace(s, next_flush=s.next_flush + r.cfg.flush_s)
    if progress:
        progress(r.rec.summary)
    return s


def run(terrain: Terrain | str, cfg: LoopConfig = LoopConfig(), energy: EnergyModel | None = None,
        log_path=None, progress: Callable[[dict], None] | None = None) -> dict:
    """Run the closed loop once; return the summary dict (also stored in the log). See the module docstring.

    Args:
        terrain: a :class:`~m4jax.terrain.Terrain` or a scenario name.
        cfg: the run's settings.
        energy: the energy model of the plans, the metrics and the reference plan (default: the calibrated M4,
            :func:`~m4jax.planning.calibrated.calibrated_modes`).
        log_path: where the run log (``.npz``, :mod:`m4jax.loop.log`) is rewritten while the loop runs; None: no file.
        progress: called with the summary so far at every flush and at the end.
    """
    terrain = scenario(terrain) if isinstance(terrain, str) else terrain
    energy = energy or calibrated_modes()
    if cfg.robot not in ("m4", "drone") or cfg.map not in ("truth", "sensed"):
        raise ValueError(f"robot must be 'm4' or 'drone' and map 'truth' or 'sensed', got {cfg.robot!r}, {cfg.map!r}")
    if cfg.traversability not in ("net", "classical"):
        raise ValueError(f"traversability must be 'net' or 'classical', got {cfg.traversability!r}")
    check_policy(cfg.unknown)
    r = _start(terrain, cfg, energy, log_path)
    dt = float(r.world.model.opt.timestep)
    s = LoopState(next_flush=cfg.flush_s, prev_kind=r.follower.kind)
    try:
        while s.t < r.t_max:
            s = _sense(r, s)
            if _replan_due(r, s):
                s = dataclasses.replace(s, invalid_streak=s.need_plan)
                s, p = _replan(r, s, "invalid" if s.need_plan else "periodic")
                if p is not None:
                    s = dataclasses.replace(s, plans=s.plans + 1, first_plan=s.first_plan or p)
                    s = _take_plan(r, s, p)
                elif not r.drone and s.last_failed and r.follower.posture != "fly" and s.invalid_streak:
                    # The path ahead is invalid and no new plan starts here: back away from what made it invalid
                    # once (do not drive on along it); if planning still fails from there, hop out.
                    if not s.backed_off and r.follower.kind == "drive":
                        r.follower.back_off()
                        s = dataclasses.replace(s, backed_off=True)
                    elif s.last_plan_error.startswith("start cell"):
                        s = escape_hop(r, s)
                s = dataclasses.replace(s, need_plan=False, next_plan=s.t + cfg.replan_s)
            s = _maybe_log(r, s)
            s, stop = _goal_reached(r, s)
            if stop:
                break
            s = _physics_step(r, s, dt)
            s = _check_fall(r, s)
            if s.fell:
                break
            if s.t >= s.next_log - 1e-9:  # at the log rate
                s = _check_stuck(r, s)
                if s.stuck:
                    break
            s = _maybe_flush(r, s, progress)
        else:
            s = dataclasses.replace(s, timed_out=True)
        s = _log_frame(r, s, s.t)
        r.rec.status = (f"failed: {s.fell}" if s.fell else
                        f"failed: stuck (no {cfg.stuck_progress_m:g} m closer to the goal in {cfg.stuck_s:g} s) at "
                        f"t = {s.t:.2f} s" if s.stuck else "failed: time limit" if s.timed_out else "done")
    except Exception as err:
        r.rec.status = f"crashed: {type(err).__name__}: {err}"
        r.rec.summary = summary(r, s)
        r.rec.flush()
        raise
    r.rec.summary = summary(r, s)
    r.rec.flush()
    if progress:
        progress(r.rec.summary)
    return r.rec.summary

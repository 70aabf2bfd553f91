"""The mode-aware follower: a plan becomes a queue of tasks, each run by a controller until its end is reached.

Tasks (``kind``):

* ``drive``   - ground segment: unicycle controller on the wheels (:func:`m4jax.loop.control.ground_command`; a
  segment with planned headings: :func:`m4jax.loop.control.heading_command`, turns in place where the plan turns),
  hips held at the rover posture; done within ``reach_m`` of the segment's last waypoint.
* ``morph``   - hips ramp linearly between the rover posture (0) and the flight posture (+-pi/2) over the
  energy model's switch time, wheels braked, rotors off (drive -> fly), or rotors off after landing (fly -> drive).
* ``takeoff`` - vertical climb above the take-off point to the first flight waypoint.
* ``fly``     - a reference point moves along the 3-D flight polyline at the fly speed (it waits when the robot
  lags by more than ``lag_m``); on a sensed map its height never drops below the mapped terrain under the
  footprint plus the clearance (raise-only, so a wall seen late is cleared).
* ``back``    - blocked while driving (wheels turning, chassis not moving: high-centred on a rail, pressed
  against a step the map scored drivable): reverse straight for ``backoff_s``, then resume the queue; the blocked
  spot is reported (:meth:`Follower.pop_blocked`) so the loop can forbid it and replan.
* ``land``    - vertical descent at ``descent_mps`` above the landing point until the wheels or belly touch the
  ground, then the thrust is ramped out.

Waypoint heights are the robot's underside (the planner's ground height or flight altitude); the chassis origin
flies :data:`m4jax.robot.UNDERSIDE_M` above them.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from m4jax.loop import control as C
from m4jax.loop.world import World
from m4jax.planning.modes import EnergyModel
from m4jax.robot import FLIGHT_HIP, HIP_SIGN, POSTURE_HIP, SPIN, UNDERSIDE_M, wheel_spin_scale


@dataclasses.dataclass
class Task:
    """One entry of the follower's queue."""

    kind: str
    """``drive``, ``morph``, ``takeoff``, ``fly`` or ``land`` (the module docstring)."""
    waypoints: np.ndarray | None = None
    """``(k, 3)`` for drive / fly; ``(1, 3)`` target for takeoff / land."""
    duration_s: float = 0.0
    """Morph time."""
    to_mode: str = ""
    """Posture after a morph (``"drive"``, ``"crouch"`` or ``"fly"``); for a drive task the ground mode it runs in
    (empty: ``"drive"``)."""
    headings: np.ndarray | None = None
    """``(k,)`` planned yaw leaving each drive waypoint (a plan with headings), or None: the follower picks its own
    (drive straight at the next vertex, turn on the spot beyond ``GroundGains.turn_start_rad``)."""


def tasks_from_plan(plan, energy: EnergyModel, drone: bool = False) -> list[Task]:
    """The task queue of a solved plan (an M4 plan, or a ``drone_plan`` with ``drone=True``)."""
    if not plan.reachable:
        return []
    if drone:
        w = np.asarray(plan.segments[0].waypoints, float)
        return [Task("takeoff", w[1:2]), Task("fly", w[1:-1]), Task("land", w[-1:])]
    names = {m.name: m for m in energy.modes}
    tasks: list[Task] = []
    segs = plan.segments
    for i, seg in enumerate(segs):
        w = np.asarray(seg.waypoints, float)
        ground = names[seg.mode].ground
        # Headings are followed only where the mode plans with heading states; a heading-free mode's plan carries
        # the geometry's headings too, but its turns were never priced, so the follower picks its own.
        h = getattr(seg, "headings", None) if getattr(names[seg.mode], "headings", False) else None
        h = np.asarray(h, float) if h is not None and len(h) == len(w) and np.isfinite(h).all() else None
        tasks.append(Task("drive", w, to_mode=seg.mode, headings=h) if ground else Task("fly", w))
        if i + 1 < len(segs):
            src, dst = seg.mode, segs[i + 1].mode
            sw = next(s for s in energy.switches if s.src == src and s.dst == dst)
            nxt = np.asarray(segs[i + 1].waypoints, float)
            if ground and not names[dst].ground:
                tasks += [Task("morph", duration_s=sw.time_s, to_mode="fly"), Task("takeoff", nxt[:1])]
            elif not ground and names[dst].ground:
                tasks += [Task("land", nxt[:1]), Task("morph", duration_s=sw.time_s, to_mode=dst)]
            elif ground:  # between ground postures (drive <-> crouch), in place
                tasks.append(Task("morph", duration_s=sw.time_s, to_mode=dst))
    return tasks


MODE_OF_TASK = {"drive": "drive", "back": "drive", "morph": "morph", "takeoff": "fly", "fly": "fly", "land": "fly"}
"""The energy model's mode that each task kind runs in."""


@dataclasses.dataclass(frozen=True)
class FollowerConfig:
    """Gains, rates and tolerances of the task controllers."""

    ground: C.GroundGains = C.GroundGains()
    air: C.AirGains = C.AirGains()
    ground_every: int = 4
    """Physics steps per ground control tick (4 x 5 ms = 50 Hz)."""
    accel_mps2: float = 2.0
    """Forward acceleration limit of the ground follower."""
    wheel_ki: float = 4.0
    """Integral gain (1/s) of the wheel speed loop around the MJCF's velocity servos (``kv`` 1 N m s/rad): the
    servo alone leaves a speed error of torque / kv, so on a slope a slow command (braking, the last centimetres
    of a leg, a turn on the spot) stalls; the integral, added to the command, removes it (0: the servo alone)."""
    wheel_i_max: float = 2.0
    """Bound (rad/s) on that integral: the servo's force range (2 N m) over kv, so it cannot wind up beyond what
    the motor gives."""
    wheel_i_below_mps: float = 0.35
    """The integral acts only while the forward command is at most this (turning on the spot, braking, creeping to
    a waypoint) and is dropped above it: at cruise the servo's small lag is what the calibration measured, and a
    robot pressed against a step must stall into the blocked-while-driving back-off, not climb it at full torque."""
    reach_m: float = 0.15
    """A drive or fly task ends within this of its last waypoint (x-y)."""
    fly_speed_mps: float = 1.0
    climb_mps: float = 1.0
    climb_margin_m: float = 0.2
    """The flight reference holds while the floor 0.8 m ahead (terrain + clearance) is more than this above the
    robot (it still clears the terrain itself by clearance - margin)."""
    descent_mps: float = 0.4
    """Touchdown descent rate (the last ``land_slow_m``)."""
    fast_descent_mps: float = 1.0
    """Landing descent rate while the underside is more than ``land_slow_m`` above the highest mapped terrain
    under the footprint."""
    land_slow_m: float = 0.4
    arc_back_after_m: float = 1.0
    """A stalled turn's arc backs up (``GroundGains.arc_back``) only once the robot has driven at least this far
    forward since it last landed, morphed or backed off (the ground behind it is then ground it drove)."""
    respot_s: float = 0.5
    """While more than ``land_slow_m`` above the mapped spot, a landing looks for its spot again this often (s)."""
    lag_m: float = 0.35
    clearance_m: float = 0.5
    """Flight clearance above the mapped terrain (the energy model's)."""
    footprint_m: float = 0.45
    """Radius of terrain under the flying robot that must be cleared (rotor tips at 0.35 m, plus margin)."""
    floor_ahead_m: float = 2.0
    floor_near_m: float = 0.8
    settle_s: float = 0.3
    """Pause after a morph or touchdown before the next task."""
    yaw_torque_m: float = 0.02
    blocked_s: float = 2.5
    """A drive task whose forward command stays at least ``blocked_cmd_mps`` for this long while the chassis moves
    less than ``blocked_m`` is blocked (a ``back`` task follows)."""
    blocked_cmd_mps: float = 0.25
    blocked_m: float = 0.15
    backoff_mps: float = 0.3
    backoff_s: float = 1.5
    fly_timeout_s: float = 15.0
    """A fly task that has not reached its end after (path length / fly speed) x 2 + this gives up and lands where
    it is (the loop replans on the ground), so a flight blocked by terrain the map did not show cannot hover for
    ever."""


class Follower:
    """Runs a task queue on a :class:`World`. Call :meth:`step` once per physics step (before ``mj_step``)."""

    def __init__(self, world: World, cfg: FollowerConfig = FollowerConfig(), flight_posture: bool = False):
        self.w, self.cfg = world, cfg
        self.tasks: list[Task] = []
        self.task: Task | None = None
        self.t_task = 0.0
        self.hip = FLIGHT_HIP if flight_posture else 0.0
        self._hip0 = self.hip
        self.posture = "fly" if flight_posture else "drive"
        self._err = 0.0
        self._turn = ("drive", 0.0)
        self._hturn: tuple[str, float, int] = ("drive", 0.0, -1)
        self._v = 0.0
        self._k = 0
        self._s = 0.0
        self._sv = 0.0
        self._touch = 0.0
        self._yaw_hold = world.yaw()
        self._z_ref = None
        self._land_at = np.zeros(3)
        self._forward_m = 0.0
        self._respot_t = 0.0
        self.height_map = None  # callable xy -> footprint max (sensed map) for the fly clearance rule
        self.landing_spot = None  # callable xy -> nearest xy whose footprint is clear of higher terrain (or None)
        m = world.model
        mujoco.mj_forward(m, world.data)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, world.data, M)
        self.inertia = np.diag(M)[3:6].copy()
        self.done = False
        self.failed = ""
        self.fly_timeouts = 0
        self._blocked_t = 0.0
        self._blocked_xy: np.ndarray | None = None
        self._back_dir = 1.0
        self._blocked: list[tuple[np.ndarray, float]] = []
        self.blocked_events = 0
        self._wheel_dof = m.jnt_dofadr[m.actuator_trnid[world.wheel, 0]]
        self._wheel_i = np.zeros(len(world.wheel))

    # -- queue -------------------------------------------------------------------------------------------------
    def set_tasks(self, tasks: list[Task]) -> None:
        self.tasks = list(tasks)
        self.task = None
        self._next()

    def _next(self) -> None:
        self.task = self.tasks.pop(0) if self.tasks else None
        self.t_task = 0.0
        self._s = self._sv = self._touch = 0.0
        self._z_ref = None
        self._respot_t = 0.0
        if self.task is not None and self.task.kind != "drive":
            self._forward_m = 0.0
        self._hturn = ("drive", 0.0, -1)
        self._wheel_i[:] = 0.0
        if self.task is None:
            self.done = True
            return
        self.done = False
        if self.task.kind == "takeoff":
            self._yaw_hold = self.w.yaw()
            self._z_ref = float(self.w.data.qpos[2])
        if self.task.kind == "land":
            self._z_ref = float(self.w.data.qpos[2])
            self._land_at = self.task.waypoints[0].copy()
            self._respot()

    def _respot(self) -> None:
        """Move the land task's spot (in place: the task stays the same object) to the landing spot nearest the
        planned one on the map as it is now."""
        if self.landing_spot is None or self.task is None:
            return
        spot = self.landing_spot(self._land_at[:2])
        if spot is not None:
            self.task.waypoints = np.array([[spot[0], spot[1], self._land_at[2]]])

    def back_off(self) -> None:
        """Interrupt a drive task with a ``back`` task (reverse against the last direction of travel for
        ``backoff_s``); the drive task resumes after it."""
        if self.task is None or self.task.kind != "drive":
            return
        if self._v:
            self._back_dir = 1.0 if self._v > 0 else -1.0
        self.tasks.insert(0, self.task)
        self.task, self.t_task, self._v = Task("back", duration_s=self.cfg.backoff_s), 0.0, 0.0
        self._forward_m = 0.0
        self._turn = ("drive", 0.0)
        self._wheel_i[:] = 0.0
        self.w.data.ctrl[self.w.wheel] = 0.0

    def pop_blocked(self) -> list[tuple[np.ndarray, float]]:
        """``[(xy, yaw), ...]``: where the robot was blocked since the last call (chassis position and heading)."""
        out, self._blocked = self._blocked, []
        return out

    @property
    def mode(self) -> str:
        """Mode name of the current task (``drive``, ``morph``, ``fly``), or the posture when idle."""
        if self.task is None:
            return self.posture
        return self.task.to_mode or "drive" if self.task.kind == "drive" else MODE_OF_TASK[self.task.kind]

    @property
    def kind(self) -> str:
        """Kind of the current task, or ``idle``."""
        return self.task.kind if self.task else "idle"

    @property
    def turning(self) -> bool:
        """Whether a drive task is turning now: on the spot (a planned turn, or one that realigns after a drift), or
        finishing a stalled turn while driving (between two of the lattice's headings until it ends)."""
        if self.kind != "drive":
            return False
        if self.task.headings is not None:
            return self._hturn[0] in ("turn", "align", "arc")
        return self._turn[0] in ("spin", "arc")

    # -- control -----------------------------------------------------------------------------------------------
    def _wheels(self, v: float, om: float, dt: float) -> None:
        """Wheel commands for the unicycle ``(v, om)``: the target speeds plus the speed loop's integral."""
        w, cfg = self.w, self.cfg
        target = C.wheel_speeds(v, om, w.wheel_radius_m, cfg.ground) * wheel_spin_scale(self.hip)
        if cfg.wheel_ki > 0.0 and abs(v) <= cfg.wheel_i_below_mps:
            err = target - w.data.qvel[self._wheel_dof]
            self._wheel_i = np.clip(self._wheel_i + cfg.wheel_ki * dt * err, -cfg.wheel_i_max, cfg.wheel_i_max)
        else:
            self._wheel_i[:] = 0.0
        w.data.ctrl[w.wheel] = target + self._wheel_i

    def step(self, dt: float) -> None:
        w, d = self.w, self.w.data
        d.ctrl[w.hip] = HIP_SIGN * self.hip
        task = self.task
        if task is None:
            d.ctrl[w.wheel] = 0.0
            d.ctrl[w.thrust] = 0.0
            return
        self.t_task += dt
        getattr(self, "_" + task.kind)(task, dt)

    def _drive(self, task: Task, dt: float) -> None:
        w, cfg = self.w, self.cfg
        self._k += 1
        if (self._k - 1) % cfg.ground_every:
            return
        xy = w.data.qpos[:2].copy()
        path = task.waypoints[:, :2]
        speed = float(np.hypot(*w.data.qvel[:2]))
        tilt = float(np.arccos(np.clip(w.rotation()[2, 2], -1.0, 1.0)))
        if task.headings is not None:
            v, om, err, end, self._hturn = C.heading_command(path, task.headings, xy, w.yaw(), self._err,
                                                             dt * cfg.ground_every, cfg.ground, self._hturn, speed,
                                                             float(w.data.qvel[5]), tilt,
                                                             back_ok=self._forward_m >= cfg.arc_back_after_m)
        else:
            v, om, err, end, self._turn = C.ground_command(path, xy, w.yaw(), self._err, dt * cfg.ground_every,
                                                           cfg.ground, self._turn, speed, float(w.data.qvel[5]), tilt)
        self._err = err
        if end < cfg.reach_m or (end < 2 * cfg.reach_m and _short_of_finish(path, xy) < cfg.reach_m / 2):
            w.data.ctrl[w.wheel] = 0.0
            self._v = 0.0
            self._next()
            return
        # Forward speed ramps up at accel_mps2 (a step to cruise speed spins the wheels up faster than the
        # ground can take: they slip and that slip costs energy); slowing down is immediate.
        step = cfg.accel_mps2 * dt * cfg.ground_every
        v = min(v, max(self._v, 0.0) + step) if v >= 0 else max(v, min(self._v, 0.0) - step)
        self._v = v
        if v > 0.0:
            self._forward_m += speed * dt * cfg.ground_every
        # Blocked: commanded forward for blocked_s and the chassis moved less than blocked_m (it may vibrate in
        # place at a few cm/s, high-centred on a rail or pressed against a step).
        pushing = abs(v) >= cfg.blocked_cmd_mps
        if not pushing or self._blocked_xy is None or np.linalg.norm(xy - self._blocked_xy) > cfg.blocked_m:
            self._blocked_t, self._blocked_xy = 0.0, (xy if pushing else None)
        else:
            self._blocked_t += dt * cfg.ground_every
        if self._blocked_t > cfg.blocked_s:
            self._blocked_t, self._blocked_xy = 0.0, None
            self._blocked.append((xy, w.yaw() + (np.pi if v < 0 else 0.0)))  # the spot in the direction of travel
            self.blocked_events += 1
            self._back_dir = 1.0 if v >= 0 else -1.0
            self.back_off()
            return
        self._wheels(v, om, dt * cfg.ground_every)
        w.data.ctrl[w.thrust] = 0.0

    def _back(self, task: Task, dt: float) -> None:
        w = self.w
        v = -np.sign(self._back_dir) * self.cfg.backoff_mps if self.t_task < task.duration_s else 0.0
        self._wheels(v, 0.0, dt)
        w.data.ctrl[w.thrust] = 0.0
        if self.t_task >= task.duration_s + self.cfg.settle_s:
            self._next()

    def _morph(self, task: Task, dt: float) -> None:
        w = self.w
        w.data.ctrl[w.wheel] = 0.0
        w.data.ctrl[w.thrust] = 0.0
        a = min(self.t_task / max(task.duration_s, 1e-6), 1.0)
        if self.t_task <= dt:
            self._hip0 = self.hip
        self.hip = self._hip0 + a * (POSTURE_HIP[task.to_mode] - self._hip0)
        w.data.ctrl[w.hip] = HIP_SIGN * self.hip
        if self.t_task >= task.duration_s + self.cfg.settle_s:
            self.posture = task.to_mode
            self._next()

    def _air(self, p_ref, v_ref) -> None:
        w, d = self.w, self.w.data
        R = w.rotation()
        vel, om = w.velocity()
        thrust, tau = C.air_wrench(R, om, d.qpos[:3].copy(), vel, p_ref, v_ref, np.zeros(3), self._yaw_hold,
                                   w.mass_kg, self.inertia, self.cfg.air)
        rel = d.site_xpos[w.rotor_site] - d.xipos[w.chassis]
        rb = rel @ R
        A = C.mixer(rb[:, :2], SPIN * self.cfg.yaw_torque_m)
        d.ctrl[w.thrust] = C.mix(A, thrust, tau, w.thrust_max_N)
        d.ctrl[w.wheel] = 0.0

    def _takeoff(self, task: Task, dt: float) -> None:
        d, cfg = self.w.data, self.cfg
        target = float(task.waypoints[0, 2]) + UNDERSIDE_M
        self._z_ref = min(self._z_ref + cfg.climb_mps * dt, target)
        xy = task.waypoints[0, :2]
        self._air(np.array([*xy, self._z_ref]), np.array([0.0, 0.0, cfg.climb_mps if self._z_ref < target else 0.0]))
        if self._z_ref >= target and abs(d.qpos[2] - target) < 0.08 and abs(d.qvel[2]) < 0.25:
            self._next()

    def _fly(self, task: Task, dt: float) -> None:
        d, cfg = self.w.data, self.cfg
        pts = task.waypoints.copy()
        pts[:, 2] += UNDERSIDE_M
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        total = float(seg.sum())
        pos = d.qpos[:3].copy()
        if self._z_ref is None:
            self._z_ref = float(pos[2])
        p_ref = _along(pts, seg, self._s)
        tangent = _tangent(pts, seg, self._s)
        # Altitude: the plan's, raised (never lowered) to clear the mapped terrain under the footprint from here
        # to ``floor_ahead_m`` along the path; the height reference moves at the climb / descent rates.
        z_goal = p_ref[2]
        blocked = False
        if self.height_map is not None:
            floor = self.height_map(p_ref[:2], tangent, cfg.floor_ahead_m) + cfg.clearance_m + UNDERSIDE_M
            near = self.height_map(p_ref[:2], tangent, cfg.floor_near_m) + cfg.clearance_m + UNDERSIDE_M
            z_goal = max(z_goal, floor)
            blocked = near > pos[2] + cfg.climb_margin_m  # terrain just ahead is above us: climb before moving on
        self._z_ref += float(np.clip(z_goal - self._z_ref, -cfg.descent_mps * dt, cfg.climb_mps * dt))
        p_ref[2] = self._z_ref
        lagging = np.linalg.norm(pos - p_ref) > cfg.lag_m or blocked
        # Speed profile: accelerate at 1 m/s^2, brake to stop at the end, hold while lagging.
        v_goal = 0.0 if lagging else min(cfg.fly_speed_mps, np.sqrt(max(2 * 0.8 * (total - self._s), 0.0)))
        self._sv += np.clip(v_goal - self._sv, -1.5 * dt, 1.0 * dt)
        self._s = min(self._s + self._sv * dt, total)
        v_ref = tangent * self._sv
        v_ref[2] = 0.0
        self._air(p_ref, v_ref)
        if self.t_task > 2.0 * total / cfg.fly_speed_mps + cfg.fly_timeout_s:
            self._give_up_flight(pos)
            return
        if self._s >= total and np.linalg.norm(pos[:2] - pts[-1, :2]) < cfg.reach_m and np.linalg.norm(d.qvel[:3]) < 0.3:
            self._next()

    def _give_up_flight(self, pos: np.ndarray) -> None:
        """Fly timeout: land here instead of at the planned point (the rest of the queue is kept; the loop replans
        once the robot drives again)."""
        self.fly_timeouts += 1
        while self.tasks and self.tasks[0].kind == "fly":
            self.tasks.pop(0)
        if self.tasks and self.tasks[0].kind == "land":
            self.tasks[0] = Task("land", np.array([[pos[0], pos[1], 0.0]]))
        else:
            self.tasks.insert(0, Task("land", np.array([[pos[0], pos[1], 0.0]])))
        self._next()

    def _land(self, task: Task, dt: float) -> None:
        w, d, cfg = self.w, self.w.data, self.cfg
        xy = task.waypoints[0, :2]
        touching = _touches_ground(w)
        if self._touch > 0 or (touching and self.t_task > 0.5):
            # Touchdown: ramp the thrust out over 0.5 s.
            self._touch += dt
            frac = max(1.0 - self._touch / 0.5, 0.0)
            self._air(np.array([*xy, d.qpos[2] - 0.3]), np.zeros(3))
            d.ctrl[w.thrust] *= frac
            if self._touch >= 0.5 + cfg.settle_s:
                d.ctrl[w.thrust] = 0.0
                self._next()
            return
        floor = None if self.height_map is None else self.height_map(xy) + UNDERSIDE_M
        # The map fills in while the robot comes down (the belly camera sees the spot closer): the spot is checked
        # again every respot_s until the last land_slow_m.
        if (floor is None or self._z_ref - floor > cfg.land_slow_m) and self.t_task - self._respot_t >= cfg.respot_s:
            self._respot_t = self.t_task
            self._respot()
            if not np.array_equal(task.waypoints[0, :2], xy):
                xy = task.waypoints[0, :2]
                floor = None if self.height_map is None else self.height_map(xy) + UNDERSIDE_M
        # Move over the landing spot at altitude, then descend until touchdown, whatever the map said the ground
        # height was (a sensed map may be wrong).
        over = np.linalg.norm(d.qpos[:2] - xy) < 0.15
        rate = cfg.descent_mps
        if floor is not None and self._z_ref - floor > cfg.land_slow_m:
            rate = cfg.fast_descent_mps
        if over:
            self._z_ref = max(self._z_ref - rate * dt, float(d.qpos[2]) - 0.3)
        elif self.height_map is not None:
            # On the way to the spot, already descend to the clearance over the terrain between here and there.
            pos = d.qpos[:2].copy()
            way = self.height_map(pos, np.array([*(xy - pos), 0.0]), float(np.linalg.norm(xy - pos)))
            self._z_ref = max(self._z_ref - rate * dt, min(self._z_ref, way + cfg.clearance_m + UNDERSIDE_M))
        self._air(np.array([*xy, self._z_ref]), np.array([0.0, 0.0, -rate if over else 0.0]))


def _short_of_finish(path_xy: np.ndarray, xy: np.ndarray) -> float:
    """How far ``xy`` is short of the finish line of a ground path (the line through its last waypoint, square to
    its last leg), m; negative past it. A robot that slid sideways (on a slope) may stop beside its last waypoint,
    aiming at it at right angles and creeping no nearer: within ``2 reach_m`` and on the finish line, it has
    arrived."""
    if len(path_xy) < 2:
        return float("inf")
    u = path_xy[-1] - path_xy[-2]
    n = float(np.linalg.norm(u))
    return float("inf") if n < 1e-9 else float((path_xy[-1] - xy) @ u) / n


def _along(pts, seg, s):
    if len(pts) == 1:
        return pts[0].copy()
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
    f = 0.0 if seg[i] < 1e-9 else (s - cum[i]) / seg[i]
    return pts[i] + np.clip(f, 0.0, 1.0) * (pts[i + 1] - pts[i])


def _tangent(pts, seg, s):
    if len(pts) == 1:
        return np.zeros(3)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
    return (pts[i + 1] - pts[i]) / max(seg[i], 1e-9)


def _touches_ground(w: World) -> bool:
    d = w.data
    ground = w.terrain_geom
    for i in range(d.ncon):
        c = d.contact[i]
        if c.geom1 == ground or c.geom2 == ground:
            return True
    return False

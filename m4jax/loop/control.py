"""Low-level controllers: a unicycle path follower on the differential drive and a quadrotor position +
attitude controller on the four thrusters.

Both are plain functions of the measured state and a small gain record; the follower (:mod:`m4jax.loop.follow`)
decides which runs and feeds them references.

Ground (~50 Hz): pure pursuit on the remaining polyline. Heading error ``e`` to a look-ahead point gives
``w = kp e + kd de/dt`` (a PD on heading) and ``v = v_max * max(cos e, 0)`` (turn on the spot when the
target is behind), slowed near the end of the segment (``v <= k_stop * distance``). Skid-steer wheel speeds
are ``(v -+ w B / 2) / r`` for the left/right pair, with ``B`` an effective track width.

Air (every physics step): geometric control after Lee, Leok & McClamroch (2010), "Geometric tracking control
of a quadrotor UAV on SE(3)". A PD on position plus the reference acceleration gives the force
``F = m (a_ref + kp e_p + kd e_v + g z)``; its direction (tilt-limited) is the desired body z, the desired yaw
fixes the rest of ``R_d``; ``T = F . R z`` and ``tau = J (-k_R e_R - k_w w)`` with
``e_R = vee(R_d^T R - R^T R_d) / 2``. A 4x4 mixer turns (T, tau) into rotor forces using the rotors' current
positions in the body frame and their drag torque (``SPIN * k_yaw``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

G = 9.81


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# ----------------------------------------------------------------------------------------------------------
# Ground
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GroundGains:
    speed_mps: float = 1.0
    """Cruise speed (the energy model's drive speed)."""
    switch_m: float = 0.2
    """Aim at the polyline's next vertex once the current one is closer than this."""
    kp_heading: float = 3.0
    kd_heading: float = 0.3
    max_turn_rad_s: float = 2.0
    min_turn_rad_s: float = 1.0
    """Least turn-on-the-spot command: below ~0.5 rad/s the skid-steer wheels slip without turning the body."""
    k_stop: float = 1.5
    """Speed limit ``k_stop * distance-to-end`` (1/s) so the robot stops on the segment's last waypoint."""
    track_m: float = 0.7
    """Effective skid-steer track (geometric 0.22 m between wheel centres; skid makes it act wider)."""
    turn_start_rad: float = 0.45
    """A heading error above this stops the robot and turns it on the spot..."""
    turn_done_rad: float = 0.05
    """...until the error is below this; then it drives straight again."""
    trim_max_rad_s: float = 0.0
    """Turn-rate trim while driving, ``kp e`` clipped to this (0: drive straight, correct by turning on the spot)."""
    spin_below_mps: float = 0.1
    """A turn on the spot waits (wheels braked) until the robot is slower than this: spinning wheels leave little
    friction to stop a sliding robot, which then drifts on (over a plateau's edge, once)."""
    stall_rad_s: float = 0.3
    """A turn on the spot that turns slower than this for ``stall_s`` falls back to turning while driving
    (``v = arc_mps cos e``) until the heading error is below ``turn_done_rad``. On a slope, or where the ground under
    the footprint is twisted, the rigid chassis rests on two diagonal wheels: the loaded pair stalls at its torque
    limit, the other pair spins, and the body turns at a tenth of the command (0.1-0.25 rad/s instead of about
    0.6) for seconds, at stall power; moving off the spot unloads it."""
    stall_s: float = 0.5
    arc_mps: float = 0.3
    """Most forward speed, on level ground, while a stalled turn is finished by turning while driving
    (``v = arc cos e``). At cruise speed the arc swept the footprint up to a metre off the leg before the heading
    came right, into what the plan kept clear of (in the loop benchmark a rail beside the path, climbed at an angle:
    the robot tipped over)..."""
    arc_level_rad: float = 0.07
    """...where the chassis is tilted less than this. On a slope the arc keeps cruise speed: a slow arc there stalls
    like the turn on the spot it replaces (on a 10 deg plane a 45 deg corner then took 28 s and 783 J, against 10 s
    and 346 J at cruise speed)."""
    arc_stall_s: float = 0.5
    """An arc that itself turns slower than ``stall_rad_s`` for this long (rough ground that holds the slow arc as it
    held the turn on the spot) goes on at cruise speed too."""
    arc_back: bool = True
    """Plans with headings: the arc that finishes a stalled turn backs up (against the leg's direction of travel)
    where the robot has just driven forward (``FollowerConfig.arc_back_after_m``): behind it lies ground it drove;
    ahead of a planned turn lies what the plan turned away from (in the loop benchmark a cruise-speed arc ahead
    swept the footprint into a hole and the robot rolled over). After a landing or a back-off nothing is known
    behind it (backing down a side slope rolled it over), and the arc goes ahead."""
    corner_mps: float = 0.3
    """Speed when reaching a vertex where the robot will stop to turn (``v <= corner + k_stop (d - switch)``)."""
    heading_switch_m: float = 0.08
    """Plans with headings: the next leg starts (and its turn in place) once the robot is this close to its vertex."""
    heading_realign_m: float = 0.5
    """Plans with headings: a drift above ``turn_start_rad`` stops the robot for an unplanned turn in place only while
    the leg's end is farther than this (closer, the bearing to it swings with a few cm of offset)."""
    heading_turn_rad: float = 0.1
    """Plans with headings: a leg whose planned heading differs from the robot's yaw by more than this starts with a
    turn in place, at ``min_turn_rad_s`` (the on-the-spot command the energy calibration measures)."""
    track_lookahead_m: float = 1.0
    """Plans with headings: while driving a leg, aim at the point this far ahead of the robot's projection on the
    leg's line (the leg's end once closer) instead of at the leg's end (0: the leg's end)..."""
    track_trim_rad_s: float = 0.3
    """...steering toward it at ``kp_heading e`` clipped to this while driving. Without it the robot drives
    straight at the leg's end and ground that pushes it sideways builds an offset that ends in an unplanned turn in
    place near the vertex."""


def closest_on_path(path_xy: np.ndarray, p: np.ndarray) -> tuple[int, float, np.ndarray]:
    """Closest point of a polyline ``(n, 2)`` to ``p``: (segment index, fraction along it, point)."""
    if len(path_xy) == 1:
        return 0, 0.0, path_xy[0]
    a, b = path_xy[:-1], path_xy[1:]
    ab = b - a
    L2 = np.maximum((ab**2).sum(1), 1e-12)
    t = np.clip(((p - a) * ab).sum(1) / L2, 0.0, 1.0)
    q = a + t[:, None] * ab
    i = int(np.argmin(((q - p) ** 2).sum(1)))
    return i, float(t[i]), q[i]


def next_vertex(path_xy: np.ndarray, p: np.ndarray, switch_m: float, passed_m: float = 0.0) -> tuple[int, float]:
    """Index of the polyline vertex to aim at (the end of the segment closest to ``p``, or a later one while that
    is within ``switch_m``, or within ``passed_m`` and already behind ``p`` along the segment that ends there),
    and the path length left from the closest point to the end."""
    i, t, _ = closest_on_path(path_xy, p)
    if len(path_xy) == 1:
        return 0, float(np.linalg.norm(path_xy[0] - p))
    seg = np.linalg.norm(np.diff(path_xy, axis=0), axis=1)
    left = float((1 - t) * seg[i] + seg[i + 1:].sum())
    j = i + 1
    while j < len(path_xy) - 1:
        gap = float(np.linalg.norm(path_xy[j] - p))
        passed = gap < passed_m and float(np.dot(p - path_xy[j], path_xy[j] - path_xy[j - 1])) > 0.0
        if not (gap < switch_m or passed):
            break
        j += 1
    return j, left


def ground_command(path_xy: np.ndarray, xy: np.ndarray, yaw: float, prev_err: float, dt: float,
                   g: GroundGains, state: tuple[str, float] = ("drive", 0.0), speed_mps: float = 0.0,
                   yaw_rate: float | None = None, tilt_rad: float = 0.0) -> tuple[float, float, float, float, tuple[str, float]]:
    """Drive-straight / turn-on-the-spot command ``(v, w, heading_error, distance_left, state)`` along ``path_xy``.

    The robot aims at the next vertex of the polyline and drives straight at it (``w`` only the trim); a heading
    error above ``turn_start_rad`` stops it and turns it on the spot (PD on heading, at least ``min_turn_rad_s``)
    until the error is below ``turn_done_rad``. On these skid-steer wheels this is the cheap way to change
    heading: turning on the spot costs ~21 J/rad, while steering while driving at 1 m/s costs 40-110 J/rad (the
    wheel servos fight each other's slip; docs/loop.md).

    ``state`` is ``(mode, stall_s)`` of the previous tick, mode ``"drive"``, ``"spin"`` or ``"arc"``. A spin waits,
    wheels braked, until the ground speed ``speed_mps`` is below ``spin_below_mps``. A spin that is still moving
    or turns slower than ``stall_rad_s`` (measured ``yaw_rate``) for ``stall_s`` (on a slope the braked robot may
    slide and the wheels may not turn the body) becomes an ``"arc"``: turn while driving, the pure-pursuit law
    ``v = arc_mps cos e``, until the error is below ``turn_done_rad``; at cruise speed on a slope (``tilt_rad``, the
    chassis' tilt, at least ``arc_level_rad``) or once the arc itself stalls (:func:`_arc`)."""
    j, left = next_vertex(path_xy, xy, g.switch_m)
    target = path_xy[j]
    end_dist = float(np.linalg.norm(path_xy[-1] - xy))
    left = max(left, end_dist if left < 1e-6 else left)
    vec = target - xy
    if np.linalg.norm(vec) < 1e-3:
        return 0.0, 0.0, 0.0, end_dist, ("drive", 0.0)
    err = float(wrap(np.arctan2(vec[1], vec[0]) - yaw))
    near_end = np.linalg.norm(vec) < g.switch_m and abs(err) < np.pi / 2  # last few cm: no new turns
    mode, stall = state
    if mode in ("spin", "arc") and abs(err) < g.turn_done_rad:
        mode, stall = "drive", 0.0
    elif mode == "drive" and abs(err) > g.turn_start_rad and not near_end:
        mode, stall = "spin", 0.0
    pd = g.kp_heading * err + g.kd_heading * float(wrap(err - prev_err)) / dt
    if mode == "arc":
        v, w, stall = _arc(g, pd, err, left, stall, dt, yaw_rate, tilt_rad)
        return v, w, err, end_dist, ("arc", stall)
    if mode == "spin":
        # Braking (still moving) and turning slower than stall_rad_s both count toward the stall time: on a slope
        # the braked robot may keep sliding, and the spinning wheels may not turn the body.
        moving = speed_mps > g.spin_below_mps
        slow = yaw_rate is not None and abs(yaw_rate) < g.stall_rad_s
        stall = stall + dt if moving or slow else 0.0
        if stall > g.stall_s:
            return 0.0, 0.0, err, end_dist, ("arc", 0.0)
        if moving:
            return 0.0, 0.0, err, end_dist, ("spin", stall)
        if pd * err > 0:
            w = float(np.sign(err) * np.clip(abs(pd), g.min_turn_rad_s, g.max_turn_rad_s))
        else:
            w = float(np.clip(pd, -g.max_turn_rad_s, g.max_turn_rad_s))
        return 0.0, w, err, end_dist, ("spin", stall)
    w = float(np.clip(g.kp_heading * err, -g.trim_max_rad_s, g.trim_max_rad_s))
    v = min(g.speed_mps * max(np.cos(err), 0.0), g.k_stop * left)
    if j + 1 < len(path_xy):  # slow down for a vertex where the robot will stop to turn
        a_, b_ = path_xy[j] - xy, path_xy[j + 1] - path_xy[j]
        turn = abs(float(wrap(np.arctan2(b_[1], b_[0]) - np.arctan2(a_[1], a_[0]))))
        if turn > g.turn_start_rad:
            v = min(v, g.corner_mps + g.k_stop * max(float(np.linalg.norm(a_)) - g.switch_m, 0.0))
    return v, w, err, end_dist, ("drive", 0.0)


def heading_command(path_xy: np.ndarray, headings: np.ndarray, xy: np.ndarray, yaw: float, prev_err: float, dt: float,
                    g: GroundGains, state: tuple[str, float, int] = ("drive", 0.0, -1), speed_mps: float = 0.0,
                    yaw_rate: float | None = None, tilt_rad: float = 0.0,
                    back_ok: bool = True) -> tuple[float, float, float, float, tuple[str, float, int]]:
    """Command ``(v, w, heading_error, distance_left, state)`` that executes a plan with headings: at each waypoint
    where the planned heading changes, stop and turn in place to it, then drive straight along the leg.

    ``headings[i]`` is the yaw the plan holds leaving waypoint ``i`` toward ``i + 1`` (a leg whose heading points
    away from its direction is driven backward). A leg starts once the robot is within ``heading_switch_m`` of its
    first vertex, or has passed it (within ``heading_realign_m``: braking from ``corner_mps`` may overshoot); if
    its heading differs from the robot's yaw by more than ``heading_turn_rad``, the robot brakes
    until slower than ``spin_below_mps`` and turns in place at the constant command ``min_turn_rad_s`` (the rate
    the energy calibration measures, so a planned turn costs what the plan charged) until within
    ``turn_done_rad``. While driving, the robot keeps its front (or its back, on a backward leg) toward the leg and
    steers only to track the leg's line (toward the point ``track_lookahead_m`` ahead of its projection on it, at
    most ``track_trim_rad_s``); a bearing error to the leg's end above ``turn_start_rad`` farther than
    ``heading_realign_m`` from it stops the robot for a turn in place again. A turn that stalls (as in
    :func:`ground_command`, ``tilt_rad`` the same) falls back to turning while driving, backward with
    ``arc_back`` where ``back_ok`` (the caller knows the ground behind: the robot just drove it). ``state`` is
    ``(mode, stall_s, leg)``, mode ``"drive"``, ``"turn"`` (planned), ``"align"`` (after a drift) or ``"arc"``."""
    j, left = next_vertex(path_xy, xy, g.heading_switch_m, passed_m=g.heading_realign_m)
    j = min(max(j, state[2] + 1), len(path_xy) - 1)  # legs only advance (near a corner the closest leg may flip)
    end_dist = float(np.linalg.norm(path_xy[-1] - xy))
    left = max(left, end_dist if left < 1e-6 else left)
    leg = max(j - 1, 0)
    vec = path_xy[j] - xy
    if np.linalg.norm(vec) < 1e-3:
        return 0.0, 0.0, 0.0, end_dist, ("drive", 0.0, leg)
    seg = path_xy[min(leg + 1, len(path_xy) - 1)] - path_xy[leg]
    h = float(headings[leg])
    backward = bool(np.linalg.norm(seg) > 1e-9 and abs(float(wrap(h - np.arctan2(seg[1], seg[0])))) > np.pi / 2)
    aim = float(np.arctan2(vec[1], vec[0])) + (np.pi if backward else 0.0)
    err = float(wrap(aim - yaw))
    near_end = np.linalg.norm(vec) < g.heading_realign_m and abs(err) < np.pi / 2  # close: no new turns
    mode, stall, prev_leg = state
    # "turn": the planned turn at a leg's start, to the leg's heading h; "align": an unplanned turn to the bearing
    # of the leg's end after a drift; "arc": a stalled turn, turning while driving.
    if leg != prev_leg:
        mode, stall = ("turn", 0.0) if abs(float(wrap(h - yaw))) > g.heading_turn_rad else ("drive", 0.0)
    elif mode == "drive" and abs(err) > g.turn_start_rad and not near_end:
        mode, stall = "align", 0.0
    turn_err = float(wrap(h - yaw)) if mode == "turn" else err
    if mode in ("turn", "align", "arc") and abs(turn_err) < g.turn_done_rad:
        mode, stall = "drive", 0.0
    sign = -1.0 if backward else 1.0
    pd = g.kp_heading * err + g.kd_heading * float(wrap(err - prev_err)) / dt
    if mode in ("turn", "align"):
        moving = speed_mps > g.spin_below_mps
        slow = yaw_rate is not None and abs(yaw_rate) < g.stall_rad_s
        stall = stall + dt if moving or slow else 0.0
        if stall > g.stall_s:
            mode, stall = "arc", 0.0
        elif moving:
            return 0.0, 0.0, err, end_dist, (mode, stall, leg)
        else:
            return 0.0, float(np.sign(turn_err) * g.min_turn_rad_s), err, end_dist, (mode, stall, leg)
    if mode == "arc":
        back = g.arc_back and back_ok
        v, w, stall = _arc(g, pd, err, left, stall, dt, yaw_rate, tilt_rad, back=back)
        return (-sign if back else sign) * v, w, err, end_dist, ("arc", stall, leg)
    v = min(g.speed_mps * max(np.cos(err), 0.0), g.k_stop * left)
    if j + 1 < len(path_xy) and abs(float(wrap(float(headings[j]) - h))) > g.heading_turn_rad:
        v = min(v, g.corner_mps + g.k_stop * max(float(np.linalg.norm(vec)) - g.heading_switch_m, 0.0))
    w = 0.0
    if g.track_trim_rad_s > 0.0:
        track = _track_point(path_xy[leg], path_xy[j], xy, g.track_lookahead_m) - xy
        e = float(wrap(np.arctan2(track[1], track[0]) + (np.pi if backward else 0.0) - yaw))
        w = float(np.clip(g.kp_heading * e, -g.track_trim_rad_s, g.track_trim_rad_s))
    return sign * v, w, err, end_dist, ("drive", 0.0, leg)


def _track_point(a: np.ndarray, b: np.ndarray, p: np.ndarray, ahead_m: float) -> np.ndarray:
    """The point ``ahead_m`` along segment ``a -> b`` past the projection of ``p`` on it, ``b`` at most."""
    ab = b - a
    length = float(np.linalg.norm(ab))
    if length < 1e-9:
        return b
    s = float(np.dot(p - a, ab)) / length + ahead_m
    return a + ab * min(max(s, 0.0) / length, 1.0)


def _arc(g: GroundGains, pd: float, err: float, left: float, stall: float, dt: float, yaw_rate: float | None,
         tilt_rad: float, back: bool = False) -> tuple[float, float, float]:
    """One tick of finishing a stalled turn while driving: ``(v, w, stall)``, ``v >= 0`` the speed along the
    direction the caller picks. ``w`` is the heading law ``pd`` (clipped). Ahead: ``v = v_arc cos e`` (braked
    ``left`` from the vertex: pursuit, fastest once aligned). ``back``: ``v = v_arc |sin e|`` (``v_arc`` beyond 90
    deg): backing up unloads the stalled wheels while the error is large and stops as the heading comes right, so
    the footprint does not run on backward along the new heading. ``v_arc`` = ``arc_mps`` on level ground (chassis
    tilt ``tilt_rad`` below ``arc_level_rad``) until the arc itself has turned slower than ``stall_rad_s`` for
    ``arc_stall_s`` (``stall``, the time so far; it stops counting once past), else ``speed_mps``."""
    if stall <= g.arc_stall_s:
        stall = stall + dt if yaw_rate is not None and abs(yaw_rate) < g.stall_rad_s else 0.0
    v_arc = g.arc_mps if tilt_rad < g.arc_level_rad and stall <= g.arc_stall_s else g.speed_mps
    w = float(np.clip(pd, -g.max_turn_rad_s, g.max_turn_rad_s))
    if back:
        return v_arc * (1.0 if abs(err) >= np.pi / 2 else abs(float(np.sin(err)))), w, stall
    return min(v_arc * max(np.cos(err), 0.0), g.k_stop * left), w, stall


def wheel_speeds(v: float, w: float, radius_m: float, g: GroundGains) -> np.ndarray:
    """Wheel angular speeds (fl, rl, fr, rr) for a unicycle command."""
    left = (v - w * g.track_m / 2) / radius_m
    right = (v + w * g.track_m / 2) / radius_m
    return np.array([left, left, right, right])


# ----------------------------------------------------------------------------------------------------------
# Air
# ----------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class AirGains:
    kp_pos: np.ndarray = dataclasses.field(default_factory=lambda: np.array([2.0, 2.0, 4.0]))
    kd_pos: np.ndarray = dataclasses.field(default_factory=lambda: np.array([2.5, 2.5, 4.0]))
    max_tilt_rad: float = 0.35
    k_att: np.ndarray = dataclasses.field(default_factory=lambda: np.array([60.0, 60.0, 10.0]))
    """Attitude stiffness per body axis (1/s^2, multiplied by the inertia)."""
    k_rate: np.ndarray = dataclasses.field(default_factory=lambda: np.array([12.0, 12.0, 5.0]))
    max_acc: float = 3.0
    """Horizontal acceleration command limit (m/s^2)."""


def _vee(m: np.ndarray) -> np.ndarray:
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def air_wrench(R: np.ndarray, omega_body: np.ndarray, pos: np.ndarray, vel: np.ndarray, p_ref: np.ndarray,
               v_ref: np.ndarray, a_ref: np.ndarray, yaw_ref: float, mass: float, inertia: np.ndarray,
               g: AirGains) -> tuple[float, np.ndarray]:
    """Collective thrust (N) and body torque (N m) that track ``p_ref, v_ref, a_ref`` with heading ``yaw_ref``."""
    acc = a_ref + g.kp_pos * (p_ref - pos) + g.kd_pos * (v_ref - vel)
    h = np.hypot(acc[0], acc[1])
    if h > g.max_acc:
        acc[:2] *= g.max_acc / h
    f = mass * (acc + np.array([0.0, 0.0, G]))
    f[2] = max(f[2], 0.2 * mass * G)
    # Tilt limit: keep the horizontal part within tan(max_tilt) of the vertical part.
    hmax = f[2] * np.tan(g.max_tilt_rad)
    hf = np.hypot(f[0], f[1])
    if hf > hmax:
        f[:2] *= hmax / hf
    zd = f / np.linalg.norm(f)
    xc = np.array([np.cos(yaw_ref), np.sin(yaw_ref), 0.0])
    yd = np.cross(zd, xc)
    yd /= np.linalg.norm(yd)
    xd = np.cross(yd, zd)
    Rd = np.column_stack([xd, yd, zd])
    e_r = 0.5 * _vee(Rd.T @ R - R.T @ Rd)
    tau = inertia * (-g.k_att * e_r - g.k_rate * omega_body)
    thrust = float(f @ R[:, 2])
    return thrust, tau


def mixer(rotor_xy_body: np.ndarray, spin_k: np.ndarray) -> np.ndarray:
    """``(4, 4)`` matrix mapping rotor forces to (T, tau_x, tau_y, tau_z); invert it to mix."""
    x, y = rotor_xy_body[:, 0], rotor_xy_body[:, 1]
    return np.stack([np.ones(4), y, -x, spin_k])


def mix(A: np.ndarray, thrust: float, tau: np.ndarray, f_max: float) -> np.ndarray:
    """Rotor forces for the wrench, clipped to [0, f_max]; when clipping, keep roll/pitch over yaw and thrust."""
    f = np.linalg.solve(A, np.array([thrust, *tau]))
    if (f < 0).any() or (f > f_max).any():
        # Drop yaw authority first, then scale the attitude torques until the forces fit.
        f = np.linalg.solve(A, np.array([thrust, tau[0], tau[1], 0.0]))
        base = np.linalg.solve(A, np.array([thrust, 0.0, 0.0, 0.0]))
        base = np.clip(base, 0.0, f_max)
        d = f - base
        s = 1.0
        for i in range(4):
            if d[i] > 0 and base[i] + d[i] > f_max:
                s = min(s, (f_max - base[i]) / d[i])
            if d[i] < 0 and base[i] + d[i] < 0:
                s = min(s, base[i] / -d[i])
        f = base + max(s, 0.0) * d
    return np.clip(f, 0.0, f_max)

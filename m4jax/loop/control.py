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
    lookahead_m: float = 0.5
    kp_heading: float = 3.0
    kd_heading: float = 0.3
    max_turn_rad_s: float = 2.0
    k_stop: float = 1.5
    """Speed limit ``k_stop * distance-to-end`` (1/s) so the robot stops on the segment's last waypoint."""
    track_m: float = 0.7
    """Effective skid-steer track (geometric 0.22 m between wheel centres; skid makes it act wider)."""
    turn_in_place_rad: float = 0.9
    """Heading errors above this stop forward motion."""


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


def lookahead_point(path_xy: np.ndarray, p: np.ndarray, dist: float) -> tuple[np.ndarray, float]:
    """The point ``dist`` metres along the polyline past the closest point to ``p``, and the path length left."""
    i, t, q = closest_on_path(path_xy, p)
    seg = np.linalg.norm(np.diff(path_xy, axis=0), axis=1) if len(path_xy) > 1 else np.zeros(0)
    left = (1 - t) * seg[i] + seg[i + 1 :].sum() if len(seg) else 0.0
    d = dist
    cur, k = q, i
    while k < len(seg):
        rem = np.linalg.norm(path_xy[k + 1] - cur)
        if rem >= d:
            return cur + (path_xy[k + 1] - cur) * (d / max(rem, 1e-12)), float(left)
        d -= rem
        cur, k = path_xy[k + 1], k + 1
    return path_xy[-1], float(left)


def ground_command(path_xy: np.ndarray, xy: np.ndarray, yaw: float, prev_err: float, dt: float,
                   g: GroundGains) -> tuple[float, float, float, float]:
    """Unicycle command ``(v, w, heading_error, distance_left)`` towards the end of ``path_xy``."""
    target, left = lookahead_point(path_xy, xy, g.lookahead_m)
    end_dist = float(np.linalg.norm(path_xy[-1] - xy))
    left = max(left, end_dist if left < 1e-6 else left)
    vec = target - xy
    if np.linalg.norm(vec) < 1e-3:
        return 0.0, 0.0, 0.0, end_dist
    err = float(wrap(np.arctan2(vec[1], vec[0]) - yaw))
    w = g.kp_heading * err + g.kd_heading * float(wrap(err - prev_err)) / dt
    w = float(np.clip(w, -g.max_turn_rad_s, g.max_turn_rad_s))
    v = g.speed_mps * max(np.cos(err), 0.0) if abs(err) < g.turn_in_place_rad else 0.0
    v = min(v, g.k_stop * left)
    return v, w, err, end_dist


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

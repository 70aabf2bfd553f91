"""Loop pieces against independent references: mixer vs the wrench it must produce, model energy vs a hand
sum, hfield placement vs the terrain, ray cameras vs the known ground, plan -> task queue."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.loop import control as C
from m4jax.loop.follow import tasks_from_plan
from m4jax.loop.metrics import model_energy
from m4jax.loop.sensing import RayCameras
from m4jax.loop.world import build_world
from m4jax.planning.modes import thesis_modes
from m4jax.planning.unknown import inpaint_ground, inpaint_nearest
from m4jax.robot import SPIN
from m4jax.terrain import Terrain


def _terrain():
    grid = GridSpec(0.1, (30, 40))
    x, y = grid.cell_centers()
    h = (0.2 + 0.1 * np.sin(x) + 0.05 * y).astype(np.float32)
    return Terrain("bumps", h, grid, start=(1.0, 1.5), goal=(3.0, 1.5))


def test_mixer_forces_reproduce_the_wrench():
    rng = np.random.default_rng(0)
    xy = np.array([[0.26, 0.25], [-0.26, 0.25], [0.26, -0.25], [-0.26, -0.25]])
    A = C.mixer(xy, SPIN * 0.02)
    for _ in range(20):
        thrust, tau = rng.uniform(40, 70), rng.uniform(-0.5, 0.5, 3) * np.array([1, 1, 0.05])
        f = C.mix(A, thrust, tau, 40.0)
        # Independent sum over rotors: T = sum f, tau = sum r x f + drag torques.
        r = np.column_stack([xy, np.zeros(4)])
        torque = sum(np.cross(r[i], [0, 0, f[i]]) for i in range(4)) + np.array([0, 0, (SPIN * 0.02 * f).sum()])
        assert f.sum() == pytest.approx(thrust, rel=1e-9)
        np.testing.assert_allclose(torque, tau, atol=1e-9)


def test_model_energy_matches_a_hand_sum():
    e = thesis_modes()
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0.5], [2, 0, 0.5]], float)
    modes = ["drive", "morph", "fly", "fly", "fly"]
    out = model_energy(t, p, modes, e)
    climb = 6.0 * 9.81 / 0.5
    want_drive = 1.0 * 1.0
    want_morph = 30.0 * 1.0
    want_fly = 60.0 * 0.5 + climb * 0.5 + 60.0 * 1.0
    assert out["J"]["drive"] == pytest.approx(want_drive)
    assert out["J"]["morph"] == pytest.approx(want_morph)
    assert out["J"]["fly"] == pytest.approx(want_fly)
    assert out["total_J"] == pytest.approx(want_drive + want_morph + want_fly)


def test_hfield_sits_on_the_terrain_cells():
    t = _terrain()
    w = build_world(t)
    m, d = w.model, w.data
    # Cast vertical rays down at a few cell centres; the hit height must be the cell's terrain height.
    group = np.zeros(6, np.uint8)
    group[0] = 1
    gid = np.zeros(1, np.int32)
    for r, c in [(3, 5), (10, 20), (25, 33), (15, 2)]:
        x, y = t.grid.cell_to_world((r, c))
        dist = mujoco.mj_ray(m, d, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), group, 1, -1, gid)
        assert gid[0] == w.terrain_geom
        assert 5.0 - dist == pytest.approx(float(t.height[r, c]), abs=2e-3)
    # The robot spawns resting above the footprint and settles on the wheels without tipping.
    for _ in range(200):
        mujoco.mj_step(m, d)
    assert w.rotation()[2, 2] > 0.95
    assert d.qpos[2] - w.ground_z(d.qpos[:2]) == pytest.approx(w.ride_height_m, abs=0.05)


def test_ray_cameras_see_the_terrain_where_it_is():
    t = _terrain()
    w = build_world(t)
    cams = RayCameras(seed=0)
    clouds = cams.capture(w)
    total = 0
    for pts, pose7 in clouds:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, pose7[:4])
        world = pts @ R.reshape(3, 3).T + pose7[4:]
        inside = t.grid.contains(world[:, :2])
        world = world[inside]
        ground = np.array([w.ground_z(p[:2]) for p in world])
        assert np.abs(world[:, 2] - ground).max() < 0.06  # noise + bilinear vs triangulated hfield
        total += len(world)
    assert total > 500


def test_inpaint_nearest_copies_the_nearest_known_cell():
    h = np.array([[1.0, 0, 0, 5.0]])
    known = np.array([[True, False, False, True]])
    np.testing.assert_array_equal(inpaint_nearest(h, known, -1.0), [[1.0, 1.0, 5.0, 5.0]])
    np.testing.assert_array_equal(inpaint_nearest(h, ~np.ones_like(known), 0.25), np.full((1, 4), 0.25))


def test_plan_becomes_the_right_task_queue():
    from m4jax.planning import plan

    grid = GridSpec(0.1, (30, 60))
    x, _ = grid.cell_centers()
    h = np.where((x >= 2.8) & (x < 3.2), 0.6, 0.0).astype(np.float32)
    e = thesis_modes()
    p = plan(h, grid, (0.8, 1.5), (5.2, 1.5), energy=e)
    kinds = [k.kind for k in tasks_from_plan(p, e)]
    assert kinds == ["drive", "morph", "takeoff", "fly", "land", "morph", "drive"]
    morphs = [k for k in tasks_from_plan(p, e) if k.kind == "morph"]
    assert [k.to_mode for k in morphs] == ["fly", "drive"] and all(k.duration_s == 5.0 for k in morphs)


def test_ground_command_drives_straight_and_turns_on_the_spot():
    g = C.GroundGains()
    path = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 3.0]])
    # Small heading error to the vertex: drive straight at it, no steering (steering while driving is what the
    # skid-steer wheels pay most for).
    v, w, err, end, st = C.ground_command(path, np.array([0.0, 0.3]), 0.0, 0.0, 0.02, g)
    assert err == pytest.approx(np.arctan2(-0.3, 5.0)) and w == 0.0 and v > 0.9 and st[0] == "drive"
    # A vertex where the path turns by 90 deg: slow to corner_mps at switch_m before it, then aim past it.
    v, *_ = C.ground_command(path, np.array([5.0 - g.switch_m - 0.01, 0.0]), 0.0, 0.0, 0.02, g)
    assert v == pytest.approx(g.corner_mps + g.k_stop * 0.01, abs=1e-6)
    # Past the switch distance the target is (5, 3): 90 deg to the left, so stop and turn left on the spot ...
    v, w, err, end, st = C.ground_command(path, np.array([4.9, 0.0]), 0.0, 0.0, 0.02, g, speed_mps=0.0,
                                          yaw_rate=0.0)
    assert v == 0.0 and w >= g.min_turn_rad_s and st[0] == "spin" and err == pytest.approx(np.arctan2(3.0, 0.1))
    # ... but brake first while still moving, and fall back to turning while driving after a stall (on level
    # ground at most arc_mps forward).
    v, w, _, _, st = C.ground_command(path, np.array([4.9, 0.0]), 0.0, 0.0, 0.02, g, speed_mps=0.5)
    assert v == 0.0 and w == 0.0 and st == ("spin", 0.02)
    st = ("spin", g.stall_s)
    v, w, _, _, st = C.ground_command(path, np.array([4.9, 0.0]), 0.0, 0.0, 0.02, g, st, 0.0, 0.0)
    assert st[0] == "arc"
    e = np.arctan2(3.0, 0.1) - 1.0
    v, w, _, _, st = C.ground_command(path, np.array([4.9, 0.0]), 1.0, e, 0.02, g, st, 0.0, 0.0)
    assert st[0] == "arc" and w == pytest.approx(g.kp_heading * e) and v == pytest.approx(g.arc_mps * np.cos(e))
    # The spin ends below turn_done_rad; at the end of the path the speed limit stops the robot.
    *_, st = C.ground_command(path, np.array([5.0, 0.5]), np.pi / 2 - 0.01, 0.0, 0.02, g, ("spin", 0.0))
    assert st[0] == "drive"
    v, w, err, end, _ = C.ground_command(path, np.array([5.0, 2.98]), np.pi / 2, 0.0, 0.02, g)
    assert v <= g.k_stop * 0.03 and end == pytest.approx(0.02, abs=1e-9)
    left, right = C.wheel_speeds(0.0, 1.0, 0.09, g)[[0, 2]]
    assert left == pytest.approx(-right) and right > 0


def test_next_vertex_matches_a_brute_force_walk():
    """The vertex to aim at: the end of the nearest piece, then on past every vertex within ``switch_m``, or within
    ``passed_m`` and behind the robot along the piece that ends there (the angle at that vertex, seen from the
    robot, is obtuse: checked by the law of cosines, not the dot product the code uses)."""
    rng = np.random.default_rng(1)
    path = np.cumsum(rng.uniform(-1, 1, (8, 2)), axis=0)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    samples = [(i, t) for i in range(len(seg)) for t in np.linspace(0, 1, 2001)]
    pts = np.array([path[i] + t * (path[i + 1] - path[i]) for i, t in samples])
    advanced = 0
    for p in rng.uniform(-2, 4, (80, 2)):
        i, t = samples[int(np.argmin(np.linalg.norm(pts - p, axis=1)))]
        for passed_m in (0.0, 0.8):
            j, left = C.next_vertex(path, p, 0.3, passed_m=passed_m)
            ref = i + 1
            while ref < len(path) - 1:
                a, b, c = (np.linalg.norm(x) for x in (path[ref] - p, path[ref] - path[ref - 1], path[ref - 1] - p))
                behind = c**2 > a**2 + b**2  # the robot lies beyond the vertex, seen from the piece's start
                if not (a < 0.3 or (a < passed_m and behind)):
                    break
                ref += 1
            assert j == ref
            advanced += passed_m > 0 and j > C.next_vertex(path, p, 0.3)[0]
            assert left == pytest.approx((1 - t) * seg[i] + seg[i + 1:].sum(), abs=2e-3 * seg.max())
    assert advanced > 0  # the passed-vertex rule was exercised


def _flat_world(**cfg):
    from m4jax.loop.world import WorldConfig, reset

    grid = GridSpec(0.1, (120, 120))
    terrain = Terrain("flat", np.zeros((120, 120), np.float32), grid, start=(6.0, 6.0), goal=(9.0, 6.0))
    return build_world(terrain, WorldConfig(**cfg)), reset


def _turn_cost(world, reset, v, w, seconds=3.0, settle=1.0):
    """Wheel energy per radian and per metre of a constant (v, w) command on flat ground, after a settle."""
    m, d = world.model, world.data
    reset(world)
    g = C.GroundGains()
    E = turned = dist = 0.0
    for k in range(int((seconds + settle) / m.opt.timestep)):
        d.ctrl[world.wheel] = C.wheel_speeds(v, w, world.wheel_radius_m, g)
        yaw0, xy0 = world.yaw(), d.qpos[:2].copy()
        mujoco.mj_step(m, d)
        if k * m.opt.timestep >= settle:
            E += np.abs(d.actuator_force * d.actuator_velocity)[world.wheel].sum() * m.opt.timestep
            turned += abs(float(C.wrap(world.yaw() - yaw0)))
            dist += float(np.linalg.norm(d.qpos[:2] - xy0))
    return E / max(turned, 1e-9), E / max(dist, 1e-9)


def _wheel_damping(world):
    m = world.model
    return float(m.dof_damping[m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "wheel_fl")]])


def test_turning_on_the_spot_is_the_cheap_way_to_turn():
    """The follower's design rests on this measurement (C MuJoCo, models/m4.xml on flat ground)."""
    world, reset = _flat_world()
    spin_J_rad, _ = _turn_cost(world, reset, 0.0, 2.0)
    arc_J_rad, _ = _turn_cost(world, reset, 1.0, 1.0)
    # Coulomb reference for a 4-wheel skid-steer spinning about its centre: every wheel scrubs at mu N, so the
    # energy per radian is mu m g times the mean wheel distance from the centre.
    m = world.model
    fl = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wheel_fl")
    lever = float(np.hypot(*(world.data.geom_xpos[fl, :2] - world.data.qpos[:2])))
    coulomb = m.geom_friction[fl, 0] * world.mass_kg * 9.81 * lever
    assert 0.9 * coulomb < spin_J_rad < 1.6 * coulomb
    assert arc_J_rad > 2.5 * spin_J_rad


def test_wheel_damping_sets_the_straight_line_cost():
    """Straight at 1 m/s the wheels spend the joints' viscous loss 4 b (v / r)^2 plus a damping-independent
    contact loss: the MJCF's damping (0.02, the loop's default) and an in-memory 0.002 (experiment) differ by
    exactly the viscous term."""
    mjcf, reset = _flat_world()
    low, _ = _flat_world(wheel_damping=0.002)
    assert _wheel_damping(mjcf) == pytest.approx(0.02) and _wheel_damping(low) == 0.002
    r = mjcf.wheel_radius_m
    _, j_low = _turn_cost(low, reset, 1.0, 0.0)
    _, j_mjcf = _turn_cost(mjcf, reset, 1.0, 0.0)
    speed = 1.0 / r  # wheel rad/s at 1 m/s (the robot rolls at ~0.99 m/s)
    assert j_mjcf - j_low == pytest.approx(4 * (0.02 - 0.002) * speed**2, rel=0.05)
    assert 0.0 < j_low - 4 * 0.002 * speed**2 < 1.0  # contact / rolling loss, J/m


def test_the_loop_simulates_the_mjcf_robot():
    """One robot: the loop's compiled model has the MJCF's damping, armature, friction, gears, gains, limits and
    masses (only the height field, the geom groups and the timestep differ), and the follower's mixer assumes
    the MJCF's rotor drag torque."""
    from m4jax import robot
    from m4jax.loop.follow import FollowerConfig

    loop = _flat_world()[0].model
    ref = robot.spec().compile()
    assert (loop.nbody, loop.njnt, loop.nu, loop.ngeom) == (ref.nbody, ref.njnt, ref.nu, ref.ngeom)
    for f in ("dof_damping", "dof_armature", "dof_frictionloss", "jnt_range", "body_mass", "body_inertia",
              "actuator_gear", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "actuator_ctrlrange",
              "actuator_trntype", "actuator_trnid"):
        np.testing.assert_array_equal(getattr(loop, f), getattr(ref, f), err_msg=f)
    robot_geoms = [i for i in range(ref.ngeom) if ref.geom_type[i] != mujoco.mjtGeom.mjGEOM_HFIELD]
    for f in ("geom_friction", "geom_solref", "geom_solimp", "geom_size", "geom_condim", "geom_margin"):
        np.testing.assert_array_equal(getattr(loop, f)[robot_geoms], getattr(ref, f)[robot_geoms], err_msg=f)
    np.testing.assert_array_equal(loop.numeric_data, ref.numeric_data)  # the rotor radius of the power model
    # the thrust gear carries the drag torque the follower's mixer assumes, with the robot's spin signs
    thrust = ref.actuator_gear[range(12)[robot.THRUST]]
    np.testing.assert_allclose(thrust[:, 5], SPIN * FollowerConfig().yaw_torque_m)
    np.testing.assert_array_equal(thrust[:, :5], np.tile([0, 0, 1, 0, 0], (4, 1)))


def test_meter_charges_the_actuators_by_hand_formulas():
    """The meter reads the right actuators: rotors at hover thrust draw momentum theory's power, the wheels
    what a DC motor draws for MuJoCo's actuator torque and speed (hand formulas, not the power module)."""
    from m4jax.loop.metrics import EnergyMeter

    world, reset = _flat_world()
    m, d = world.model, world.data
    meter = EnergyMeter(world)
    T = world.mass_kg * 9.81 / 4
    for _ in range(40):  # thrust at hover, wheels driving
        d.ctrl[world.thrust] = T
        d.ctrl[world.wheel] = 8.0
        mujoco.mj_step(m, d)
    p = meter.power("drive")
    f = d.actuator_force
    assert f[world.thrust] == pytest.approx(np.full(4, T))
    climb = d.site_xmat[world.rotor_site].reshape(-1, 3, 3)[:, :, 2] @ d.qvel[:3]
    vh2 = T / (2 * 1.225 * np.pi * 0.09**2)
    ideal = T * (np.maximum(climb, 0) / 2 + np.sqrt(np.maximum(climb, 0) ** 2 / 4 + vh2))
    assert p["rotors"] == pytest.approx(ideal.sum() / (0.6 * 0.85 * 0.95), rel=1e-9)
    tau, w = f[world.wheel], d.actuator_velocity[world.wheel]
    assert np.abs(tau).max() > 0.05  # the wheels are working
    wheels = np.maximum(tau * w + (tau / (20 * 0.025)) ** 2 * 0.6, 0.0).sum() / 0.95
    assert p["wheels"] == pytest.approx(wheels, rel=1e-9)
    assert p["avionics"] == 10.0
    meter.step(0.01, "drive")
    assert meter.J_by_mode["drive"] == pytest.approx(sum(p.values()) * 0.01)


def test_inpaint_ground_never_carries_a_wall_into_the_unseen_space():
    # Gentle ground (1 cm per row), a 1 m wall one cell thick at column 9, seen from the left; columns 10+ unseen.
    from m4jax.traversability import classical_traversability

    H, W = 16, 20
    h = np.repeat((0.01 * np.arange(H))[:, None], W, axis=1).astype(np.float32)
    h[:, 9] = 1.0
    known = np.zeros((H, W), bool)
    known[:, :10] = True
    out = inpaint_ground(np.where(known, h, 0.0), known, 0.0, 0.1)
    # Brute-force reference: every unknown cell copies the Euclidean-nearest known cell that scores >= 0.5.
    nn = inpaint_nearest(np.where(known, h, 0.0), known, 0.0)
    free = known & (np.asarray(classical_traversability(nn, 0.1)) >= 0.5)
    fr, fc = np.nonzero(free)
    ref = h.copy()
    for r in range(H):
        for c in range(10, W):
            d2 = (fr - r) ** 2 + (fc - c) ** 2
            ref[r, c] = h[fr[np.argmin(d2)], fc[np.argmin(d2)]]
    np.testing.assert_array_equal(out[known], h[known])
    assert out[:, 10:].max() < 0.2  # ground level behind the wall, not a plateau at wall height
    np.testing.assert_allclose(out, ref, atol=0.011)  # ties between equidistant sources differ by one row's 1 cm


def test_inpaint_ground_scores_sources_against_robot_level_unknowns():
    # Flat ground known on the left (columns 0-2); a wall face seen from afar only up to the cameras' height
    # (0.29 m, one cell thick, column 12, no ground seen near it); a lone low hit (0.10 m) out in the unknown.
    from m4jax.traversability import classical_traversability

    H, W = 20, 30
    h = np.zeros((H, W), np.float32)
    known = np.zeros((H, W), bool)
    known[:, :3] = True
    h[4:16, 12], known[4:16, 12] = 0.29, True
    h[10, 24], known[10, 24] = 0.10, True
    plain = inpaint_ground(h, known, 0.0, 0.1)
    out = inpaint_ground(h, known, 0.0, 0.1, source_fill=0.0)
    # The nearest-neighbour scoring takes the face for a drivable ledge and carries it behind the wall ...
    assert plain[:, 13:].max() > 0.2
    # ... scored against robot-level unknowns, neither the face nor the lone hit is a source.
    np.testing.assert_array_equal(out[known], h[known])
    assert out[~known].max() < 0.01
    # Brute-force reference for the sources: traversable on the robot-level map, and near the robot's level
    # unless at least 3 of the 8 neighbours are known.
    trav = np.asarray(classical_traversability(np.where(known, h, 0.0), 0.1))
    ref = np.zeros_like(known)
    for r in range(H):
        for c in range(W):
            nb = sum(known[rr, cc] for rr in range(r - 1, r + 2) for cc in range(c - 1, c + 2)
                     if (rr, cc) != (r, c) and 0 <= rr < H and 0 <= cc < W)
            ref[r, c] = known[r, c] and trav[r, c] >= 0.5 and (h[r, c] <= 0.08 or nb >= 3)
    fr, fc = np.nonzero(ref)
    for r, c in zip(*np.nonzero(~known)):
        i = int(np.argmin((fr - r) ** 2 + (fc - c) ** 2))
        assert out[r, c] == pytest.approx(h[fr[i], fc[i]], abs=1e-6)


def _brute_landing(h, res, xy, radius_m, search_m, step_m=0.15):
    """Landing spot by brute force: per cell, the disc of ``radius_m`` (on the map) against the 3x3 around it."""
    H, W = h.shape
    k = int(np.ceil(radius_m / res))
    r0, c0 = int(np.floor(xy[1] / res)), int(np.floor(xy[0] / res))
    s = int(np.ceil(search_m / res))
    best = None
    for r in range(k, H - k):
        for c in range(k, W - k):
            d = np.hypot(r - r0, c - c0)
            if d > s:
                continue
            disc = [h[r + a, c + b] for a in range(-k, k + 1) for b in range(-k, k + 1) if a * a + b * b <= k * k]
            near = h[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2]
            excess = max(max(disc) - near.min(), near.max() - min(disc))
            key = (excess > step_m, excess if excess > step_m else 0.0, d)
            if best is None or key < best[0]:
                best = (key, ((c + 0.5) * res, (r + 0.5) * res))
    return best[1]


def test_landing_spot_is_the_nearest_clear_one_else_the_flattest():
    """The follower's landing spot (``landing_spot_fn``) against a brute-force search: the nearest cell whose footprint
    disc is clear of steps, searched up to ``search_m`` (a planned spot on a block's edge moves off it); where nothing
    in reach is clear, the flattest cell, never the planned spot for want of a clear one."""
    from types import SimpleNamespace

    from m4jax.loop.queries import landing_spot_fn

    res = 0.1
    y, x = np.mgrid[0:40, 0:50] * res
    h = np.where((x > 1.0) & (x < 3.2) & (y > 0.8) & (y < 3.2), 0.7, 0.0).astype(np.float32)  # a 0.7 m block
    h += np.where(x > 4.4, 0.3, 0.0).astype(np.float32)  # and a 0.3 m ledge
    mapper = SimpleNamespace(grid=GridSpec(res, h.shape, (0.0, 0.0)), height=lambda: h)
    for xy, search in (((3.2, 2.0), 3.0), ((2.1, 2.0), 3.0), ((4.4, 0.6), 0.3), ((3.2, 2.0), 0.2)):
        got = landing_spot_fn(mapper, 0.55, search_m=search)(np.array(xy))
        np.testing.assert_allclose(got, _brute_landing(h.astype(np.float64), res, xy, 0.55, search), atol=1e-9)

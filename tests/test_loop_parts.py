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
from m4jax.loop.sensing import RayCameras, inpaint_ground, inpaint_nearest
from m4jax.loop.world import SPIN, build_world
from m4jax.planning.modes import thesis_modes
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


def test_ground_command_turns_toward_the_path_and_stops_at_the_end():
    g = C.GroundGains()
    path = np.array([[0.0, 0.0], [5.0, 0.0]])
    v, w, err, end = C.ground_command(path, np.array([0.0, 0.5]), 0.0, 0.0, 0.02, g)
    assert w < 0 and err < 0 and v > 0  # left of the path heading +x: turn right (clockwise)
    v, w, err, end = C.ground_command(path, np.array([4.98, 0.0]), 0.0, 0.0, 0.02, g)
    assert v <= g.k_stop * 0.03 and end == pytest.approx(0.02, abs=1e-9)
    v, *_ = C.ground_command(path, np.array([2.0, 0.0]), np.pi, 0.0, 0.02, g)
    assert v == 0.0  # facing away: turn on the spot
    left, right = C.wheel_speeds(0.0, 1.0, 0.09, g)[[0, 2]]
    assert left == pytest.approx(-right) and right > 0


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

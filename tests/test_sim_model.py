"""models/m4.xml in C MuJoCo: size, mass, MJX-safe collision geoms, flight thrust; crop geometry."""

import jax.numpy as jnp
import mujoco
import numpy as np

from m4jax.sim.model import ModelConfig, hfield_xy, load_model
from m4jax.sim.modes import MODES, mode_ctrl
from m4jax.terrain import patches as C


def _posed(hip):
    m = load_model()
    d = mujoco.MjData(m)
    d.qpos[2] = 1.0
    d.qpos[[7, 9, 11, 13]] = np.array([1, 1, -1, -1]) * hip
    mujoco.mj_forward(m, d)
    return m, d


def test_mass_and_envelope():
    m, d = _posed(0.0)
    assert abs(m.body_subtreemass[1] - 6.0) < 0.05
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in range(1, m.ngeom):  # every geom but the terrain, with its bounding sphere
        r = m.geom_rbound[g] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else 0.0
        lo, hi = np.minimum(lo, d.geom_xpos[g] - r), np.maximum(hi, d.geom_xpos[g] + r)
    size = hi - lo
    assert 0.65 < size[0] < 0.75 and 0.35 < size[1] < 0.45, size


def test_ground_contacts_are_spheres_with_zero_margin():
    m = load_model()
    touching = [g for g in range(m.ngeom) if m.geom_contype[g] & m.geom_conaffinity[0]]
    assert len(touching) == 6  # 4 wheels + 2 belly spheres
    for g in touching:
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert m.geom_margin[g] == 0 and m.geom_gap[g] == 0
    assert m.geom_margin[0] == 0 and m.geom_gap[0] == 0
    # wheels do not collide with each other
    wheels = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"wheel_{k}") for k in ("fl", "rl", "fr", "rr")]
    for a in wheels:
        for b in wheels:
            assert not (m.geom_contype[a] & m.geom_conaffinity[b])


def test_flight_posture_rotors_point_up_and_hover():
    m, d = _posed(np.pi / 2)
    for k in ("fl", "rl", "fr", "rr"):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"rotor_{k}")
        np.testing.assert_allclose(d.site_xmat[sid].reshape(3, 3)[:, 2], [0, 0, 1], atol=1e-6)
    mass = m.body_subtreemass[1]
    d.ctrl[:4] = np.array([1, 1, -1, -1]) * np.pi / 2
    d.ctrl[8:] = mass * 9.81 / 4  # thrust = m g hovers
    for _ in range(50):
        mujoco.mj_step(m, d)
    assert abs(d.qpos[2] - 1.0) < 0.01 and abs(d.qvel[2]) < 0.02


def test_mode_ctrl_layout():
    c = mode_ctrl(MODES["crouch"])
    np.testing.assert_allclose(c[:4], np.array([1, 1, -1, -1]) * np.pi / 4)
    assert np.all(c[4:8] > 0) and np.all(c[8:] == 0)


def test_crop_rotation_and_patch_convention():
    cfg = ModelConfig()
    res = cfg.resolution_m
    ys = (np.arange(120) + 0.5) * res
    terrain = np.repeat((0.1 * ys)[:, None], 120, axis=1)  # rises along world +y (rows)
    xs = hfield_xy(cfg)
    crop = C.crop_np(terrain, res, 3.0, 3.0, np.pi / 2, xs)  # heading +y
    patch = C.patch_from_crop(crop, 32)
    assert abs(patch[15:17, 15:17].mean()) < 1e-9
    np.testing.assert_allclose(np.diff(patch, axis=1), 0.1 * res, atol=1e-9)  # rises forward (axis 1)
    np.testing.assert_allclose(np.diff(patch, axis=0), 0.0, atol=1e-9)
    cj = np.asarray(C.crop_jax(jnp.asarray(terrain, jnp.float32), res, 3.0, 3.0, np.pi / 2, xs))
    np.testing.assert_allclose(cj, crop, atol=2e-5)
    # heading -x: the plane is seen sideways, rising to the right (axis 0 decreasing = y left is downhill)
    crop = C.crop_np(terrain, res, 3.0, 3.0, np.pi, xs)
    assert np.all(np.diff(crop, axis=0) < 0)

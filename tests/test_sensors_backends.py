"""One camera model, two backends: the height-map ray march (m4jax.sensors.render_depth) and MuJoCo rays
(m4jax.sensors.mujoco_rays) give the same points as the analytic ray/plane intersection on flat ground and on a
ramp, and the same noise law."""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.robot import CAMERA_MOUNTS
from m4jax.sensors import DepthCamera, body_pose, depth_sigma, down_mount, render_depth, robot_mount
from m4jax.sensors.mujoco_rays import render_depth_mujoco

CAM = DepthCamera(width=32, height=20, noise_coeff=0.0, noise_floor_m=0.0, max_depth=6.0)  # as the mapping tests
GRID = GridSpec(0.1, (60, 60), (-3.0, -3.0))
TOL_M = 1e-3
"""Both backends and the analytic intersection agree within 1 mm (the march's bisection resolves ~1e-5 m)."""


def _mujoco_plane(a: float, c: float):
    """A MuJoCo height field with samples at GRID's cell centres on the plane z = a x + c (an hfield triangulates a
    plane exactly)."""
    xs, _ = GRID.cell_centers()
    z = a * xs + c
    lo, hi = float(z.min()), float(z.max())
    span = max(hi - lo, 1e-3)
    h, w = GRID.shape
    spec = mujoco.MjSpec()
    hf = spec.add_hfield(name="t", nrow=h, ncol=w, size=[(w - 1) * GRID.resolution / 2, (h - 1) * GRID.resolution / 2,
                                                          span, 0.1])
    hf.userdata = ((z - lo) / span).reshape(-1).tolist()
    cx, cy = GRID.center
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="t", pos=[cx, cy, lo])
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return z.astype(np.float32), m, d


def _analytic(pose, a: float, c: float, cam: DepthCamera) -> tuple[np.ndarray, np.ndarray]:
    """Depth of each pixel's ray on the plane z = a x + c (o_z + t d_z = a (o_x + t d_x) + c, d at unit depth), NaN
    off the map's interior or out of range; and which pixels see no plane at all inside the depth range."""
    R = np.asarray(pose.rotation().as_matrix(), np.float64)
    o = np.asarray(pose.translation(), np.float64)
    d = cam.pixel_rays().astype(np.float64) @ R.T
    with np.errstate(divide="ignore"):
        t = (a * o[0] + c - o[2]) / (d[:, 2] - a * d[:, 0])
    p = o + t[:, None] * d
    in_range = (t > cam.min_depth) & (t < cam.max_depth)
    inside = in_range & (np.abs(p[:, 0]) < 2.9) & (np.abs(p[:, 1]) < 2.9)
    return np.where(inside, t, np.nan), ~in_range


@pytest.mark.parametrize("a, c", [(0.0, 0.0), (0.25, 0.1)], ids=["flat", "ramp"])
@pytest.mark.parametrize("camera", ["front", "left", "down"])
def test_backends_agree_with_the_plane(a, c, camera):
    height, m, d = _mujoco_plane(a, c)
    body = body_pose(-0.5, 0.2, 0.3 + a * -0.5 + c + (1.0 if camera == "down" else 0.0), 0.3)
    pose = body @ robot_mount(camera)
    ref, sky = _analytic(pose, a, c, CAM)
    ok = np.isfinite(ref)
    assert ok.sum() > 100
    march = np.asarray(render_depth(CAM, height, GRID, pose, jax.random.PRNGKey(0))).reshape(-1)
    R = np.asarray(pose.rotation().as_matrix(), np.float64)
    o = np.asarray(pose.translation(), np.float64)
    rays = render_depth_mujoco(CAM, m, d, R, o).reshape(-1)
    np.testing.assert_allclose(march[ok], ref[ok], atol=TOL_M)
    np.testing.assert_allclose(rays[ok], ref[ok], atol=TOL_M)
    # the same points in the world frame, from either backend
    pts = CAM.pixel_rays().astype(np.float64) @ R.T
    np.testing.assert_allclose(o + pts[ok] * march[ok, None], o + pts[ok] * rays[ok, None], atol=TOL_M)
    # pixels whose ray meets no ground inside the depth range return nothing in both
    assert np.isnan(march[sky]).all() and np.isnan(rays[sky]).all()


def test_both_backends_follow_the_noise_law():
    """Flat ground 2 m below the belly camera: (noisy - exact) / sigma(z) has unit spread and no bias in both."""
    noisy = DepthCamera(width=64, height=40, noise_coeff=0.01, noise_floor_m=0.01, max_depth=6.0)
    height, m, d = _mujoco_plane(0.0, 0.0)
    pose = body_pose(0.0, 0.0, 2.0 - CAMERA_MOUNTS["down"][0][2], 0.0) @ down_mount()
    ref, _ = _analytic(pose, 0.0, 0.0, noisy)
    sigma = depth_sigma(noisy, ref)
    march = np.asarray(render_depth(noisy, height, GRID, pose, jax.random.PRNGKey(3))).reshape(-1)
    R = np.asarray(pose.rotation().as_matrix(), np.float64)
    rays = render_depth_mujoco(noisy, m, d, R, np.asarray(pose.translation()), np.random.default_rng(3)).reshape(-1)
    for depth in (march, rays):
        z = (depth - ref) / sigma
        z = z[np.isfinite(z)]
        assert len(z) > 2000
        assert abs(np.std(z) - 1.0) < 0.08 and abs(np.mean(z)) < 0.1

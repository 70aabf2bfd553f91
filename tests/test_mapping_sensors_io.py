"""Simulated cameras against closed-form geometry; bag / npz readers; the CLI; post-processing filters."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jaxlie
import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.mapping.filters import fill_holes, for_planning, smooth
from m4jax.mapping.io import decode_pointcloud2, read_bag, read_npz_sequence
from m4jax.robot import CAMERA_MOUNTS
from m4jax.sensors import (
    DepthCamera,
    body_pose,
    down_mount,
    forward_mount,
    height_at,
    mount,
    render_depth,
    simulate_cloud,
)

DATA = Path(__file__).parent / "data"
CAM = DepthCamera(width=32, height=20, noise_coeff=0.0, noise_floor_m=0.0, max_depth=6.0)
GRID = GridSpec(0.1, (60, 60), (-3.0, -3.0))


def test_down_camera_over_a_plane_matches_closed_form():
    """Flat ground z = 0, camera 1.2 m up looking straight down: depth is 1.2 m for every pixel."""
    height = np.zeros(GRID.shape, np.float32)
    pose = body_pose(0.1, -0.2, 1.2 - CAMERA_MOUNTS["down"][0][2], 0.4) @ down_mount()
    depth = np.asarray(render_depth(CAM, height, GRID, pose, jax.random.PRNGKey(0)))
    np.testing.assert_allclose(depth, 1.2, atol=1e-4)


def test_forward_camera_over_a_slope_matches_ray_plane_intersection():
    """Tilted plane z = a x + b y + c: each pixel's depth equals the analytic ray/plane intersection."""
    a, b, c = 0.2, -0.1, 0.05
    xs, ys = GRID.cell_centers()
    height = (a * xs + b * ys + c).astype(np.float32)  # bilinear of a plane is the plane
    pose = body_pose(-1.0, 0.3, 0.6, 0.2) @ forward_mount()
    depth = np.asarray(render_depth(CAM, height, GRID, pose, jax.random.PRNGKey(0))).reshape(-1)
    rays = CAM.pixel_rays().astype(np.float64)
    R = np.asarray(pose.rotation().as_matrix(), np.float64)
    o = np.asarray(pose.translation(), np.float64)
    d = rays @ R.T
    # o_z + t d_z = a (o_x + t d_x) + b (o_y + t d_y) + c
    t = (a * o[0] + b * o[1] + c - o[2]) / (d[:, 2] - a * d[:, 0] - b * d[:, 1])
    p = o + t[:, None] * d
    inside = (t > CAM.min_depth) & (t < CAM.max_depth) & (np.abs(p[:, 0]) < 2.95) & (np.abs(p[:, 1]) < 2.95)
    assert inside.sum() > 100
    np.testing.assert_allclose(depth[inside], t[inside], atol=2e-4)
    assert np.isnan(depth[(t < 0) | (t > CAM.max_depth + 0.1)]).all()


def test_mounts_and_noise():
    fwd = np.asarray(forward_mount().rotation().as_matrix())
    # optical z (depth) points forward and 25 degrees down; optical x points to the robot's right (-y)
    np.testing.assert_allclose(fwd[:, 2], [math.cos(math.radians(25)), 0.0, -math.sin(math.radians(25))], atol=1e-6)
    np.testing.assert_allclose(fwd[:, 0], [0.0, -1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(down_mount().rotation().as_matrix())[:, 2], [0, 0, -1], atol=1e-6)
    with pytest.raises(ValueError, match="facing"):
        mount(facing="up")
    # noise: sigma = c z^2 (flat ground, down camera, 2 m): sample std matches
    noisy = DepthCamera(width=64, height=40, noise_coeff=0.01, noise_floor_m=0.0, max_depth=6.0)
    pose = body_pose(0.0, 0.0, 2.0 - CAMERA_MOUNTS["down"][0][2], 0.0) @ down_mount()
    depth = np.asarray(render_depth(noisy, np.zeros(GRID.shape, np.float32), GRID, pose, jax.random.PRNGKey(1)))
    assert abs(np.nanstd(depth) - 0.01 * 4) < 0.004 and abs(np.nanmean(depth) - 2.0) < 0.005
    pts = np.asarray(simulate_cloud(CAM, np.zeros(GRID.shape, np.float32), GRID, pose, jax.random.PRNGKey(0)))
    world = np.asarray(pose.apply(pts[np.isfinite(pts).all(1)]))
    np.testing.assert_allclose(world[:, 2], 0.0, atol=1e-4)


def test_bag_and_npz_sequence_hold_the_same_frames():
    frames, report = read_bag(DATA / "mapping_bag", "/camera/depth/points", "/odom")
    seq, truth = read_npz_sequence(DATA / "mapping_sequence.npz")
    assert report == {"clouds": 6, "poses": 6, "matched": 6, "skipped": 0}
    assert len(frames) == len(seq) == 6 and truth["grid"].shape == (80, 80)
    for a, b in zip(frames, seq):
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-6)
        assert abs(a.stamp - b.stamp) < 1e-6
    # each cloud lies on the recorded terrain once posed (the bag carries the optical frame's pose)
    f = frames[2]
    w = np.asarray(jaxlie.SE3(f.pose).apply(f.points))
    z = height_at(truth["height"], truth["grid"], w[:, 0], w[:, 1])
    assert np.nanmean(np.abs(w[:, 2] - z)) < 0.01
    with pytest.raises(ValueError, match="no topic"):
        read_bag(DATA / "mapping_bag", "/nope", "/odom")
    with pytest.raises(FileNotFoundError):
        read_bag(DATA / "missing_bag", "/a", "/b")


def test_pointcloud2_decoder_handles_padding_and_float64():
    class F:
        def __init__(self, name, offset, datatype):
            self.name, self.offset, self.datatype, self.count = name, offset, datatype, 1

    class M:
        pass

    pts = np.random.default_rng(0).normal(size=(7, 3))
    rec = np.zeros(7, dtype=[("x", "<f8"), ("pad", "<f4"), ("y", "<f8"), ("z", "<f8"), ("i", "<f4")])
    rec["x"], rec["y"], rec["z"] = pts.T
    m = M()
    m.fields = [F("x", 0, 8), F("y", 12, 8), F("z", 20, 8)]
    m.is_bigendian, m.point_step, m.width, m.height = False, rec.itemsize, 7, 1
    m.row_step, m.data = rec.itemsize * 7, np.frombuffer(rec.tobytes(), np.uint8)
    np.testing.assert_allclose(decode_pointcloud2(m), pts.astype(np.float32))


def test_cli_maps_the_bag_and_the_sequence(tmp_path, capsys):
    from m4jax.mapping.cli import main

    assert main(["--sequence", str(DATA / "mapping_sequence.npz"), "--json", "--resolution", "0.05",
                 "--out", str(tmp_path / "seq")]) == 0
    seq = json.loads(capsys.readouterr().out)
    assert seq["rmse_m"] < 0.01 and seq["observed_cells"] > 1000
    assert (tmp_path / "seq.npz").exists() and (tmp_path / "seq.png").exists()
    with np.load(tmp_path / "seq.npz", allow_pickle=False) as z:
        assert np.isfinite(z["elevation_world"]).sum() == seq["observed_cells"]
    assert main(["--bag", str(DATA / "mapping_bag"), "--cloud-topic", "/camera/depth/points", "--pose-topic", "/odom",
                 "--json", "--resolution", "0.05", "--out", str(tmp_path / "bag")]) == 0
    bag = json.loads(capsys.readouterr().out)
    assert bag["observed_cells"] == seq["observed_cells"] and bag["points_timed"] == seq["points_timed"]
    assert main(["--json"]) == 64 and main(["--scenario", "nowhere"]) == 64  # m4jax._exit.USAGE
    assert main(["--bag", str(DATA / "mapping_bag"), "--cloud-topic", "/odom", "--pose-topic", "/odom"]) == 65  # DATA


def test_fill_holes_and_smooth_match_numpy():
    rng = np.random.default_rng(3)
    h = rng.normal(size=(12, 15)).astype(np.float32)
    known = rng.random((12, 15)) > 0.6
    # numpy reference: ring by ring, each new cell = min of its known 8-neighbours
    ref_h, ref_k = h.copy(), known.copy()
    while not ref_k.all():
        nh, nk = ref_h.copy(), ref_k.copy()
        for r in range(12):
            for c in range(15):
                if ref_k[r, c]:
                    continue
                nb = [ref_h[i, j] for i in range(max(r - 1, 0), min(r + 2, 12)) for j in range(max(c - 1, 0), min(c + 2, 15))
                      if (i, j) != (r, c) and ref_k[i, j]]
                if nb:
                    nh[r, c], nk[r, c] = min(nb), True
        ref_h, ref_k = nh, nk
    got_h, got_k = fill_holes(h, known)
    np.testing.assert_array_equal(np.asarray(got_k), ref_k)
    np.testing.assert_allclose(np.asarray(got_h), ref_h)
    sm = np.asarray(smooth(h, known))
    r, c = 5, 7
    win = [(i, j) for i in range(r - 1, r + 2) for j in range(c - 1, c + 2) if known[i, j]]
    if known[r, c]:
        np.testing.assert_allclose(sm[r, c], np.mean([h[i, j] for i, j in win]), rtol=1e-5)
    np.testing.assert_array_equal(sm[~known], h[~known])


def test_for_planning_export():
    from m4jax.mapping import MapParams, init_state, update

    p = MapParams(shape=(40, 40), noise_factor=0.002)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.7, 0.0, (3000, 2))  # only one quadrant observed
    s = update(init_state(p), np.c_[xy, np.full(3000, 0.1)] - [0, 0, 0.6], np.r_[1.0, 0, 0, 0, 0, 0, 0.6], p)
    fill, known, grid = for_planning(s, smoothing=False)
    assert np.isfinite(fill).all() and 0.2 < known.mean() < 0.3 and grid.shape == (40, 40)
    np.testing.assert_allclose(fill[known], np.asarray(s.world_elevation())[known])
    assert np.allclose(fill[~known], 0.1, atol=0.02)  # min-filter: unknown ground ~ the lowest ground nearby

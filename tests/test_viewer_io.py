"""Viewer file formats (plan files, run logs, maps with extras) and run playback frames."""

import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.viewer import io
from m4jax.viewer.playback import run_frame
from m4jax.viewer.scene import segments_from_waypoints


def _map(tmp_path, **extra):
    h = np.arange(12 * 15, dtype=np.float32).reshape(12, 15) / 100
    path = tmp_path / "m.npz"
    np.savez(path, height=h, resolution=0.25, origin=np.array([1.0, -2.0]), **extra)
    return path, h


def test_load_map_reads_variance_start_goal(tmp_path):
    path, h = _map(tmp_path, variance=np.full((12, 15), 0.01), start=np.array([1.5, -1.0]), goal=np.array([4.0, 0.5]))
    m = io.load_map(path)
    np.testing.assert_array_equal(m.height, h)
    assert m.grid == GridSpec(0.25, (12, 15), (1.0, -2.0))
    assert m.start == (1.5, -1.0) and m.goal == (4.0, 0.5) and m.variance.shape == (12, 15)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (dict(variance=np.zeros((15, 12))), "variance.*shape"),
        (dict(goal=np.array([100.0, 0.0])), "goal.*outside the map"),
        (dict(start=np.zeros(3)), "start must be"),
    ],
)
def test_load_map_rejects_bad_extras(tmp_path, extra, match):
    path, _ = _map(tmp_path, **extra)
    with pytest.raises(ValueError, match=match):
        io.load_map(path)


def test_load_map_rejects_wrong_shape_and_pickles(tmp_path):
    p3 = tmp_path / "cube.npz"
    np.savez(p3, height=np.zeros((4, 5, 6)), resolution=0.1)
    with pytest.raises(ValueError, match="dimension"):
        io.load_map(p3)
    p1 = tmp_path / "thin.npz"
    np.savez(p1, height=np.zeros((1, 50)), resolution=0.1)
    with pytest.raises(ValueError, match="too small"):
        io.load_map(p1)
    pk = tmp_path / "obj.npz"
    np.savez(pk, height=np.array([{"a": 1}], dtype=object), resolution=0.1)
    with pytest.raises(ValueError, match="pickle"):
        io.load_map(pk)
    with pytest.raises(FileNotFoundError):
        io.load_map(tmp_path / "nope.npz")


def test_plan_file_round_trip(tmp_path):
    grid = GridSpec(0.5, (8, 10))
    wps = np.array([[0.2, 0.2, 0.0], [2.0, 0.2, 0.0], [2.0, 0.2, 1.0], [4.0, 3.0, 1.0], [4.0, 3.0, 0.0]])
    segs = segments_from_waypoints(wps, ["drive", "drive", "fly", "fly", "drive"])
    plan = io.PlanData(segs, energy_J=123.0, time_s=9.5, length_m=7.25)
    path = tmp_path / "p.npz"
    io.save_plan(path, plan, np.ones(grid.shape), grid, (0.2, 0.2), (4.0, 3.0))
    m, back = io.load_plan(path)
    assert m.grid == grid and m.start == (0.2, 0.2) and m.goal == (4.0, 3.0)
    assert [s[0] for s in back.segments] == ["drive", "fly", "drive"]
    np.testing.assert_allclose(back.waypoints, wps, atol=1e-6)
    assert (back.energy_J, back.time_s, back.length_m, back.reachable) == (123.0, 9.5, 7.25, True)
    assert back.modes == ("drive", "drive", "fly", "fly", "drive")


def _run(t=20, clouds=True):
    times = np.linspace(0.0, 1.9, t)
    poses = np.zeros((t, 7))
    poses[:, 0] = np.linspace(0, 3, t)
    poses[:, 3] = 1.0
    modes = tuple("drive" if i < 8 else "fly" for i in range(t))
    kw = {}
    if clouds:
        rng = np.random.default_rng(0)
        frame = np.repeat(np.arange(t), 5)
        kw = dict(cloud_points=rng.uniform(0, 1, (5 * t, 3)).astype(np.float32), cloud_frame=frame)
    return io.RunLog(times, poses, modes, **kw)


def test_run_log_round_trip_and_int_modes(tmp_path):
    run = _run()
    path = tmp_path / "run.npz"
    io.save_run(path, run)
    back = io.load_run(path)
    np.testing.assert_array_equal(back.poses, run.poses)
    assert back.modes == run.modes
    np.testing.assert_array_equal(back.cloud_frame, run.cloud_frame)
    p2 = tmp_path / "run_int.npz"
    np.savez(p2, times=run.times, poses=run.poses, modes=np.array([0] * 8 + [1] * 12), mode_names=np.array(["drive", "fly"]))
    assert io.load_run(p2).modes == run.modes


@pytest.mark.parametrize(
    ("arrays", "match"),
    [
        (dict(times=np.arange(3.0), poses=np.zeros((3, 6)), modes=np.array(["a"] * 3)), "poses has shape"),
        (dict(times=np.arange(3.0), poses=np.zeros((3, 7)), modes=np.array(["a"] * 2)), "one mode per frame"),
        (dict(times=np.array([0.0, 2.0, 1.0]), poses=np.zeros((3, 7)), modes=np.array(["a"] * 3)), "non-decreasing"),
        (dict(times=np.arange(3.0), poses=np.zeros((3, 7))), "no 'modes'"),
        (dict(times=np.arange(3.0), poses=np.zeros((3, 7)), modes=np.array(["a"] * 3), cloud_points=np.zeros((4, 3)),
              cloud_frame=np.array([0, 1, 2, 3])), "cloud_frame values"),
    ],
)
def test_run_log_rejects_bad_layouts(tmp_path, arrays, match):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=match):
        io.load_run(path)


def test_run_frame_matches_brute_force():
    run = _run()
    for i in (0, 5, 8, 19, 40):
        f = run_frame(run, i)
        k = min(i, 19)
        assert f.index == k and f.mode == run.modes[k] and f.time_s == run.times[k]
        np.testing.assert_array_equal(f.position, run.poses[k, :3])
        np.testing.assert_array_equal(f.cloud, run.cloud_points[run.cloud_frame == k])
        # Trail: edge j -> j+1 in frame j's mode; total drawn length per mode equals the brute-force sum.
        for mode in ("drive", "fly"):
            ref = sum(np.linalg.norm(run.poses[j + 1, :3] - run.poses[j, :3]) for j in range(k) if run.modes[j] == mode)
            seg = f.trail.get(mode, np.zeros((0, 2, 3)))
            assert np.linalg.norm(seg[:, 1] - seg[:, 0], axis=-1).sum() == pytest.approx(ref, abs=1e-5)
    assert run.frame_at(0.55) == 5 and run.frame_at(-1) == 0 and run.frame_at(99) == 19


def _mapping_file(tmp_path):
    """An elevation map written by the mapping area's own writer (m4jax.mapping.io.save_map)."""
    import dataclasses

    import jax.numpy as jnp

    from m4jax.mapping.io import save_map
    from m4jax.mapping.state import MapParams, init_state

    state = init_state(MapParams(resolution=0.1, shape=(20, 30)), center=(1.0, 2.0, 0.5))
    elev = np.tile(np.linspace(0.0, 0.3, 30, dtype=np.float32), (20, 1))
    valid = np.ones((20, 30), np.float32)
    valid[:, 20:] = 0.0  # the right third was never seen
    state = dataclasses.replace(state, elevation=jnp.asarray(elev), is_valid=jnp.asarray(valid),
                                variance=jnp.asarray(np.where(valid > 0, 0.002, 10.0).astype(np.float32)))
    path = save_map(tmp_path / "emap.npz", state)
    return path, state, elev, valid > 0


def test_load_map_reads_the_mapping_output(tmp_path):
    path, state, elev, valid = _mapping_file(tmp_path)
    m = io.load_map(path)
    assert m.grid == state.grid()
    np.testing.assert_array_equal(m.valid, valid)
    np.testing.assert_allclose(m.height[valid], (elev + 0.5)[valid], atol=1e-6)  # world heights
    assert (m.height[~valid] == m.height[valid].min()).all()
    np.testing.assert_allclose(m.variance[valid], 0.002, rtol=1e-6)
    assert np.isnan(m.variance[~valid]).all()


def test_load_run_reads_the_closed_loop_recorder(tmp_path):
    """A log written by the loop's own RunRecorder (m4jax.loop.log) loads with its map, plan and extras."""
    from m4jax.loop.log import RunRecorder
    from m4jax.terrain.scenarios import scenario

    terrain = scenario("step")
    rec = RunRecorder(tmp_path / "run.npz", terrain, cloud_per_frame=4)
    for i in range(6):
        rec.frame(0.1 * i, np.array([2.0 + 0.1 * i, 6.0, 0.1, 1.0, 0.0, 0.0, 0.0]), "drive" if i < 4 else "fly",
                  "drive" if i < 4 else "takeoff", 2.0 * i, 1.5 * i)
        rec.points(np.random.default_rng(i).uniform(0, 5, (10, 3)))
    rec.status = "done"
    rec.flush()
    run = io.load_run(tmp_path / "run.npz")
    assert len(run.times) == 6 and run.modes[-1] == "fly" and run.status == "done"
    assert run.map.grid == terrain.grid and run.map.start == terrain.start
    np.testing.assert_array_equal(np.bincount(run.cloud_frame), [4] * 6)
    assert list(run.per_frame["tasks"][-2:]) == ["takeoff", "takeoff"]
    np.testing.assert_allclose(run.per_frame["energy_model_J"], 1.5 * np.arange(6))

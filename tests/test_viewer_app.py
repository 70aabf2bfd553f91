"""The viewer server without a browser: what it holds after GUI events (sliders, Plan, clicks, bad input)."""

import time

import numpy as np
import pytest

from m4jax.planning import calibrated_modes
from m4jax.planning import plan as plan_fn
from m4jax.planning.modes import thesis_modes
from m4jax.terrain.scenarios import scenario
from m4jax.viewer import io, show
from m4jax.viewer import scene as sc
from m4jax.viewer.cli import ViewConfig, build_app, main


@pytest.fixture(scope="module")
def step():
    return scenario("step")


@pytest.fixture(scope="module")
def app(step):
    a = show(step, energy=thesis_modes())  # the slider tests compare with thesis_modes(...) plans
    yield a
    a.stop()


def test_default_energy_model_is_the_calibrated_one(step):
    """m4jax view plans like m4jax plan and m4jax run: with calibrated_modes() (models/energy_m4.json), and its
    untouched sliders keep that model's numbers."""
    a = show(step)
    try:
        assert a.energy == calibrated_modes()
        assert a.energy_from_sliders() == calibrated_modes()
        ref = plan_fn(step.height, step.grid, step.start, step.goal, traversability=a.traversability)
        assert a.plan.energy_J == pytest.approx(ref.energy_J, rel=1e-9)
    finally:
        a.stop()


def _reset(app, step):
    for handle, v in ((app.gui_fly, 60.0), (app.gui_drive, 1.0), (app.gui_morph, 150.0), (app.gui_clear, 0.5)):
        handle.value = v
    app.set_endpoint("start", step.start, replan=False)
    app.set_endpoint("goal", step.goal)


def _drawn_length(app, mode):
    seg = app.path.get(mode, np.zeros((0, 2, 3)))
    return float(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=-1).sum())


def test_path_per_mode_matches_the_plan_waypoints(app, step):
    _reset(app, step)
    p = app.plan
    assert p.reachable and set(app.path) == {"drive", "fly"}
    # Brute force over the plan's waypoints: the drawn length per mode is the length of consecutive pairs
    # inside each same-mode segment.
    wps, modes = np.asarray(p.waypoints), p.modes
    seg_id = np.concatenate([[i] * len(s.waypoints) for i, s in enumerate(p.segments)])
    for mode in ("drive", "fly"):
        ref = sum(np.linalg.norm(wps[i + 1] - wps[i]) for i in range(len(wps) - 1)
                  if seg_id[i] == seg_id[i + 1] and modes[i] == mode)
        assert _drawn_length(app, mode) == pytest.approx(ref, rel=1e-5)
    # One marker per mode change, placed where the next mode's first waypoint is.
    changes = [i for i in range(1, len(modes)) if modes[i] != modes[i - 1]]
    assert len(app.switches) == len(changes) == p.mode_switches
    np.testing.assert_allclose(app.switches[:, :2], wps[changes, :2], atol=1e-5)


def test_sliders_replan_with_the_energy_model_they_show(app, step):
    _reset(app, step)
    before = {m: s.copy() for m, s in app.path.items()}
    count = app.plan_count
    app.gui_fly.value = 5.0  # cheap flight: fly over the whole plateau instead of driving on top
    assert app.plan_count == count + 1 and app.plan_ms is not None
    ref = plan_fn(step.height, step.grid, step.start, step.goal, energy=thesis_modes(fly_W=5.0), traversability=app.traversability)
    assert app.plan.energy_J == pytest.approx(ref.energy_J, rel=1e-9)
    assert any(m not in before or before[m].shape != s.shape or not np.allclose(before[m], s) for m, s in app.path.items())
    app.gui_morph.value = 400.0  # 80 W for the thesis's 5 s morph
    app.gui_clear.value = 1.0
    ref = plan_fn(step.height, step.grid, step.start, step.goal,
                  energy=thesis_modes(fly_W=5.0, morph_W=80.0).replace(clearance_m=1.0), traversability=app.traversability)
    assert app.plan.energy_J == pytest.approx(ref.energy_J, rel=1e-9)
    assert app.energy.clearance_m == 1.0 and {s.energy_J for s in app.energy.switches} == {400.0}
    _reset(app, step)


def test_layers_elevation_cost_value(app, step):
    _reset(app, step)
    assert {"elevation", "variance", "traversability/drive", "cost/drive", "cost/fly", "value/drive", "value/fly"} <= set(app.layers)
    assert set(app.gui_layer.options) == set(app.layers)
    app.gui_layer.value = "elevation"
    np.testing.assert_array_equal(app.mesh_colors.rgb, sc.layer_colors(step.height, "elevation").rgb)
    app.gui_layer.value = "cost/drive"
    move = np.asarray(app.plan.graph.move)
    np.testing.assert_array_equal(np.isinf(app.layers["cost/drive"]), np.isinf(move[0]).all(axis=0))
    assert app.mesh_colors.forbidden == int(np.isinf(move[0]).all(axis=0).sum()) > 0
    # Flat open ground: the cheapest drive edge costs drive power / speed = 1 J per metre.
    r, c = step.grid.world_to_cell(np.array(step.start))
    assert app.layers["cost/drive"][r, c] == pytest.approx(1.0, rel=1e-5)
    np.testing.assert_array_equal(app.layers["value/fly"], np.asarray(app.plan.value)[1].astype(np.float32))
    app.gui_layer.value = "elevation"


def test_click_on_terrain_sets_goal_and_replans(app, step):
    _reset(app, step)
    target = np.array([20.0, 3.0, 0.0])  # flat ground past the plateau
    origin = np.array([15.0, -6.0, 9.0])
    app._clicked(tuple(origin), tuple(target - origin))
    np.testing.assert_allclose(app.goal, target[:2], atol=1e-3)
    assert app.plan.reachable and "planned in" in app.messages[0]
    np.testing.assert_allclose(app.plan.waypoints[-1, :2], target[:2], atol=step.grid.resolution)


def test_click_off_map_and_goal_in_obstacle_show_messages(app, step):
    _reset(app, step)
    goal = app.goal
    app._clicked((12.0, 6.0, 5.0), (0.0, 0.3, 1.0))  # into the sky
    assert app.goal == goal and "missed the terrain" in app.messages[0]
    assert "missed the terrain" in app.gui_messages.content
    app.set_endpoint("goal", (50.0, 6.0))  # dragged off the map
    assert app.goal == goal and "off the map" in app.messages[0]
    app.set_endpoint("goal", (7.0, 6.0))  # on the plateau's riser: no ground mode may stop there
    assert app.path == {} and app.plan is None
    assert "not allowed for any ground mode" in app.gui_messages.content
    app.set_endpoint("goal", step.goal)  # the server is still alive and plans again
    assert app.plan.reachable and app.path


def test_bad_map_file_from_the_page(app, step, tmp_path):
    _reset(app, step)
    bad = tmp_path / "cube.npz"
    np.savez(bad, height=np.zeros((5, 6, 7)), resolution=0.1)
    app.gui_map_path.value = str(bad)
    app.gui_load.value = True  # what pressing "Load map" does
    assert "dimension" in app.messages[0] and app.messages[0].startswith("⚠")
    assert app.map.name == "step" and app.plan.reachable  # the old map stays
    good = tmp_path / "flat.npz"
    np.savez(good, height=np.zeros((30, 40), np.float32), resolution=0.1)
    app.gui_map_path.value = str(good)
    app.gui_load.value = True
    assert app.map.grid.shape == (30, 40) and app.plan.reachable and set(app.path) == {"drive"}
    app.set_map(io.MapData(step.height, step.grid, step.start, step.goal, None, "step"))


def test_cli_exits_on_a_bad_input_instead_of_serving(tmp_path, capsys):
    from m4jax._exit import DATA, NO_INPUT, USAGE, CliError

    bad = tmp_path / "bad.npz"
    np.savez(bad, height=np.zeros(10), resolution=0.1)
    with pytest.raises(CliError, match="dimension") as e:
        build_app(ViewConfig(map=bad, port=0))
    assert e.value.code == DATA
    assert main(["--map", str(bad), "--port", "0"]) == DATA
    assert "m4jax view: error:" in capsys.readouterr().err
    assert main(["--plan", str(tmp_path / "none.npz"), "--port", "0"]) == NO_INPUT
    assert main(["--run", str(tmp_path), "--port", "0"]) in (DATA, NO_INPUT)
    assert main(["--scenario", "nope"]) == USAGE
    assert main(["--scenario", "step", "--map", str(bad)]) == USAGE
    assert main(["--scenario", "step", "--port", "70000"]) == USAGE
    assert main(["--help"]) == 0


def test_plan_file_and_run_playback(step, tmp_path):
    p = plan_fn(step.height, step.grid, step.start, step.goal)
    path = tmp_path / "plan.npz"
    io.save_plan(path, p, step.height, step.grid, step.start, step.goal)
    t = 30
    poses = np.zeros((t, 7))
    poses[:, 0] = np.linspace(step.start[0], step.goal[0], t)
    poses[:, 1], poses[:, 3] = step.start[1], 1.0
    run = io.RunLog(np.linspace(0, 29, t), poses, tuple(["drive"] * 10 + ["fly"] * 20),
                    cloud_points=np.random.default_rng(0).uniform(0, 5, (3 * t, 3)).astype(np.float32),
                    cloud_frame=np.repeat(np.arange(t), 3), map=io.MapData(step.height, step.grid, step.start, step.goal),
                    per_frame={"tasks": np.array(["drive"] * 10 + ["fly"] * 20), "energy_model_J": np.arange(t) * 10.0},
                    status="crashed: test")
    io.save_run(tmp_path / "run.npz", run)
    app = show(plan=path, run=tmp_path / "run.npz")
    try:
        assert app.plan_count == 0  # shown from the file, not replanned
        for mode in ("drive", "fly"):
            ref = sum(np.linalg.norm(np.diff(s.waypoints, axis=0), axis=1).sum() for s in p.segments if s.mode == mode)
            assert _drawn_length(app, mode) == pytest.approx(ref, rel=1e-5)
        app.playback.gui_frame.value = 17
        f = app.playback.frame
        assert f.index == 17 and f.mode == "fly"
        np.testing.assert_allclose(f.position, poses[17, :3])
        assert len(f.cloud) == 3 and "frame 18/30" in app.playback.gui_info.content
        assert "task fly · energy (model) 170 J" in app.playback.gui_info.content
        assert "run status: crashed: test" in app.gui_messages.content
        assert app.url in app._repr_html_()
        app.playback.gui_frame.value = 0
        app.playback.gui_speed.value = 8.0
        app.playback.gui_play.value = True  # the play thread walks the timeline on the log's clock
        deadline = time.time() + 20
        while app.playback.frame.index < 3 and time.time() < deadline:
            time.sleep(0.05)
        app.playback.gui_play.value = False
        f = app.playback.frame
        assert f.index >= 3 and f.time_s == run.times[f.index]
    finally:
        app.stop()
    cli = build_app(ViewConfig(run=tmp_path / "run.npz", port=0))  # the run log carries its own map
    try:
        assert cli.map.grid == step.grid and cli.playback is not None and len(cli.playback.run.times) == t
    finally:
        cli.stop()


def test_drag_release_and_replan_live_off(app, step):
    from types import SimpleNamespace

    _reset(app, step)
    handle = app._endpoints["goal"]
    handle.position = (19.0, 9.0, 0.3)
    count = app.plan_count
    app._dragged("goal", SimpleNamespace(phase="update", target=handle))  # mid-drag: nothing yet
    assert app.plan_count == count
    app._dragged("goal", SimpleNamespace(phase="end", target=handle))  # released: replan to the new goal
    assert app.goal == (19.0, 9.0) and app.plan_count == count + 1
    np.testing.assert_allclose(app.plan.waypoints[-1, :2], (19.0, 9.0), atol=step.grid.resolution)
    app.gui_live.value = False
    app.gui_drive.value = 2.0
    assert app.plan_count == count + 1  # live off: the slider alone does not plan ...
    app.gui_plan.value = True  # ... pressing Plan does, with the slider's value
    assert app.plan_count == count + 2 and app.energy.modes[app.energy.index("drive")].power_W == 2.0
    app.gui_live.value = True
    _reset(app, step)


def test_mapping_output_layers_and_unobserved_cells(tmp_path):
    from test_viewer_io import _mapping_file

    path, _, _, valid = _mapping_file(tmp_path)
    from m4jax.viewer.app import ViewerApp

    app = ViewerApp(io.load_map(path), plan_on_start=False, port=0, unknown="fly")
    try:
        assert {"elevation", "variance", "observed", "traversability/drive"} <= set(app.layers)
        np.testing.assert_array_equal(app.layers["observed"], valid.astype(np.float32))
        assert (app.traversability["drive"][~valid] == 0).all() and (app.traversability["drive"][valid] > 0.5).any()
        # fly: unobserved cells at the nearest observed cell's height (the map's right third copies its column 19)
        np.testing.assert_allclose(app.map.height[:, 20:], np.repeat(app.map.height[:, 19:20], 10, axis=1))
        app.gui_layer.value = "variance"
        assert app.mesh_colors.forbidden == int((~valid).sum())  # unobserved variance drawn grey
        assert "unobserved cells" in app.gui_messages.content
    finally:
        app.stop()

"""The crouch posture as a planning mode: its measured row, its label physics, its plans and its closed loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from m4jax.planning import plan
from m4jax.planning.calibrated import calibration, energy_model
from m4jax.planning.m4_modes import MODES_FILE
from m4jax.planning.reference import dijkstra_value
from m4jax.terrain import scenario
from m4jax.terrain.mode_scenarios import SIDESLOPE_DEG, sideslope


@pytest.fixture(scope="module")
def energy():
    return energy_model("m4_modes")


def test_rows_come_from_the_measurement_and_every_pair_has_a_switch(energy):
    doc = json.loads(MODES_FILE.read_text())
    assert energy.names == ("drive", "crouch", "fly")
    c = energy.modes[energy.index("crouch")]
    assert c.ground and c.traversability == "crouch_slopes"
    assert energy.modes[energy.index("drive")].traversability == "drive_slopes"
    assert c.power_W / c.speed_mps == pytest.approx(doc["modes"]["crouch"]["J_per_m"])
    assert c.climb_J_per_m == pytest.approx(doc["modes"]["crouch"]["climb_J_per_m"])
    pairs = {(s.src, s.dst) for s in energy.switches}
    assert pairs == {(a, b) for a in energy.names for b in energy.names if a != b}
    for key, row in doc["switches"].items():
        s = next(s for s in energy.switches if f"{s.src}->{s.dst}" == key)
        assert s.energy_J == pytest.approx(row["energy_J"]) and s.time_s == pytest.approx(row["time_s"])
    # Drive and fly are the calibration's rows, unchanged; the 2-mode presets do not see crouch.
    cal = calibration()["planner"]
    d = energy.modes[energy.index("drive")]
    assert d.power_W == cal["drive"]["power_W"] and d.climb_J_per_m == cal["drive"]["climb_J_per_m"]
    assert energy_model("calibrated").names == ("drive", "fly") == energy_model("thesis").names


def test_measured_drive_row_reproduces_the_calibration():
    """The mode measurement's drive rollout (same posture code path as crouch) agrees with the independent drive
    calibration (models/energy_m4.json, its own rollouts and fit) within 3 %: the crouch numbers sit on the same
    scale."""
    doc = json.loads(MODES_FILE.read_text())
    cal = calibration()["planner"]["drive"]
    assert doc["modes"]["drive"]["J_per_m"] == pytest.approx(cal["power_W"] / cal["speed_mps"], rel=0.03)
    assert doc["modes"]["drive"]["climb_J_per_m"] == pytest.approx(cal["climb_J_per_m"], rel=0.03)
    # Crouch costs more per metre (the wheels roll on tilted axes) and climbs at the same m g dz scale.
    assert doc["modes"]["crouch"]["J_per_m"] > 1.2 * doc["modes"]["drive"]["J_per_m"]


def test_short_crouch_rollout_matches_the_shipped_power():
    from m4jax.loop.mode_energy import ground_power

    doc = json.loads(MODES_FILE.read_text())
    r = ground_power("crouch", 1.0, warm_s=2.0, measure_s=1.5)
    assert r["upright"] > 0.95
    assert r["E_J"] / r["dist_m"] == pytest.approx(doc["modes"]["crouch"]["J_per_m"], rel=0.1)


def test_label_physics_rover_tips_crouch_passes_the_side_slope():
    """C MuJoCo label rollouts (the recipe of m4jax label) on the scenario's side slope, heading along the
    contour: the rover posture fails, the crouch posture passes."""
    from m4jax.sim import LabelConfig, reference_labels
    from m4jax.sim.model import hfield_xy

    cfg = LabelConfig()
    xs = hfield_xy(cfg.model)
    _, y = np.meshgrid(xs, xs)
    crop = (np.tan(np.radians(SIDESLOPE_DEG)) * y)[None]
    drive = reference_labels(LabelConfig(mode="drive"), crop)
    crouch = reference_labels(LabelConfig(mode="crouch"), crop)
    assert drive.label[0] == 0 and crouch.label[0] == 1
    assert crouch.min_up[0] > np.cos(np.radians(45)) > drive.min_up[0]


@pytest.fixture(scope="module")
def sideslope_plans(energy):
    """The sideslope scenario planned on the loop's per-posture ground scores: 3-mode and 2-mode M4."""
    from m4jax.loop.postures import ground_scores

    t = scenario("sideslope")
    trav = ground_scores(t.height, t.grid.resolution, energy)
    p3 = plan(t.height, t.grid, t.start, t.goal, energy=energy, traversability=trav)
    p2 = plan(t.height, t.grid, t.start, t.goal, energy=energy.restrict(("drive", "fly")), traversability=trav)
    return t, p3, p2


def test_sideslope_plan_crouches_where_the_two_mode_m4_flies(sideslope_plans):
    t, p3, p2 = sideslope_plans
    assert p3.reachable and p2.reachable
    assert "crouch" in {s.mode for s in p3.segments} and "fly" not in {s.mode for s in p3.segments}
    assert "fly" in {s.mode for s in p2.segments}
    # Crouch waypoints span the full-tilt part of the hillside (x in 5-8 m).
    xs = np.array([w[0] for s in p3.segments if s.mode == "crouch" for w in s.waypoints])
    assert xs.min() < 5.0 and xs.max() > 8.0
    assert p3.energy_J < 0.1 * p2.energy_J


def test_three_mode_graph_is_solved_exactly(sideslope_plans, energy):
    """The planner's value over (mode, cell) with drive, crouch and fly equals scipy's Dijkstra on the same graph."""
    _, p3, _ = sideslope_plans
    layer_mode = np.asarray(p3.graph.layer_mode)  # drive has 8 heading layers, crouch and fly one each
    ground = [i for i, m in enumerate(layer_mode) if m in (energy.index("drive"), energy.index("crouch"))]
    ref = dijkstra_value(p3.graph.move, p3.graph.switch, p3.goal_rc, ground)
    fin = np.isfinite(ref)
    assert (np.isfinite(p3.layer_value) == fin).all() and fin[layer_mode == energy.index("crouch")].any()
    assert np.max(np.abs(p3.layer_value[fin] - ref[fin]) / np.maximum(ref[fin], 1e-6)) <= 1e-5
    assert p3.graph_cost_J == pytest.approx(min(ref[m][p3.start_rc] for m in ground), rel=1e-5)


@pytest.mark.slow
def test_closed_loop_crouch_beats_the_two_mode_m4_and_the_drone(energy):
    """MuJoCo closed loop on a short side slope (true map): the 3-mode M4 reaches the goal crouched across it on
    less measured (physical power model) energy than the drive-and-fly M4 and the drone."""
    from m4jax.loop.run import LoopConfig, run

    t = sideslope(hill_m=2.0, fade_m=1.5, flat_m=1.5)
    out = {}
    for name, robot, e in (("m4_3", "m4", energy), ("m4_2", "m4", energy.restrict(("drive", "fly"))),
                           ("drone", "drone", energy)):
        out[name] = run(t, LoopConfig(robot=robot, map="truth", replan_s=30.0), energy=e)
    for name, s in out.items():
        assert s["success"], (name, s["status"])
    assert "crouch" in out["m4_3"]["modes_used"] and "fly" not in out["m4_3"]["modes_used"]
    assert "fly" in out["m4_2"]["modes_used"]
    m3 = out["m4_3"]["energy_actuator_J"]
    assert m3 < out["m4_2"]["energy_actuator_J"] and m3 < out["drone"]["energy_actuator_J"]


def test_shipped_sideslope_file_equals_builder():
    from m4jax._paths import data_dir
    from m4jax.terrain.io import load_heightmap

    t = scenario("sideslope")
    height, grid = load_heightmap(data_dir("terrains") / "sideslope.npz")
    np.testing.assert_array_equal(height, t.height)
    assert grid == t.grid
    # The hillside's cross slope is the stated angle (central differences along y at full tilt, x = 6.5 m).
    gy = np.gradient(t.height.astype(np.float64), t.grid.resolution, axis=0)[10:70, 65]
    np.testing.assert_allclose(np.degrees(np.arctan(gy)), SIDESLOPE_DEG, atol=1e-3)


def test_tasks_morph_between_ground_postures(sideslope_plans, energy):
    from m4jax.loop.follow import tasks_from_plan
    from m4jax.loop.postures import start_in_posture

    _, p3, _ = sideslope_plans
    tasks = start_in_posture(tasks_from_plan(p3, energy), "drive", energy)
    kinds = [(t.kind, t.to_mode or "drive") for t in tasks]
    seg_modes = [s.mode for s in p3.segments]
    want = [] if seg_modes[0] == "drive" else [("morph", seg_modes[0])]
    for i, m in enumerate(seg_modes):
        want.append(("drive", m))
        if i + 1 < len(seg_modes):
            want.append(("morph", seg_modes[i + 1]))
    assert kinds == want
    sw = {(s.src, s.dst): s.time_s for s in energy.switches}
    morphs = [t for t in tasks if t.kind == "morph"]
    assert all(t.duration_s in sw.values() for t in morphs)


def test_tilt_adds_a_plane_and_leaves_the_default_terrain_alone():
    from m4jax.terrain.generate import generate

    a = generate(5, (40, 60), 0.05)
    np.testing.assert_array_equal(a, generate(5, (40, 60), 0.05, tilt_deg=None))
    b = generate(5, (40, 60), 0.05, tilt_deg=(20.0, 30.0))
    yy, xx = np.mgrid[0:40, 0:60] * 0.05
    A = np.stack([xx.ravel(), yy.ravel(), np.ones(xx.size)], 1)
    coef, res, *_ = np.linalg.lstsq(A, (b - a).astype(np.float64).ravel(), rcond=None)
    assert np.sqrt(res[0] / xx.size) < 1e-5  # exactly a plane
    assert 20.0 - 1e-3 <= np.degrees(np.arctan(np.hypot(coef[0], coef[1]))) <= 30.0 + 1e-3
    with pytest.raises(ValueError, match="tilt_deg"):
        generate(5, (8, 8), 0.05, tilt_deg=(10.0, 95.0))


def test_crouch_has_its_own_colour_in_viewer_and_figure():
    from m4jax.planning.figure import MODE_COLOURS
    from m4jax.viewer.scene import mode_color

    assert len({mode_color(m) for m in ("drive", "crouch", "fly")}) == 3
    assert len({MODE_COLOURS[m] for m in ("drive", "crouch", "fly")}) == 3


@pytest.mark.parametrize("mode", ["drive", "crouch"])
def test_follower_on_the_side_slope_rover_rolls_crouch_passes(mode):
    """C MuJoCo, the follower's drive task in each posture along the hillside's contour (short variant)."""
    import mujoco

    from m4jax.loop.follow import Follower, FollowerConfig, Task
    from m4jax.loop.world import WorldConfig, build_world, reset
    from m4jax.robot import HIP_SIGN, POSTURE_HIP

    t = sideslope(hill_m=2.0, fade_m=1.5, flat_m=1.5)
    w = build_world(t, WorldConfig(timestep_s=0.005))
    reset(w, yaw=0.0)
    f = Follower(w, FollowerConfig())
    f.hip, f.posture = POSTURE_HIP[mode], mode
    w.data.ctrl[w.hip] = HIP_SIGN * f.hip
    for _ in range(200):  # settle in the posture
        mujoco.mj_step(w.model, w.data)
    f.set_tasks([Task("drive", np.array([[*t.start, 0.0], [*t.goal, 0.0]]), to_mode=mode)])
    min_up, dt = 1.0, float(w.model.opt.timestep)
    for _ in range(int(12.0 / dt)):
        f.step(dt)
        mujoco.mj_step(w.model, w.data)
        min_up = min(min_up, float(w.rotation()[2, 2]))
        if f.done:
            break
    if mode == "drive":
        assert min_up < 0.5  # rolled past 60 deg
    else:
        assert f.done and min_up > 0.7  # the 32 deg slope itself gives 0.85
        assert np.hypot(*(w.data.qpos[:2] - np.asarray(t.goal))) < 0.3

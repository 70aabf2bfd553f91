"""Closed loop end to end on a small map: the M4 drives, morphs, flies over a wall, lands and drives on."""

from __future__ import annotations

import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.loop.run import LoopConfig, run
from m4jax.planning.modes import thesis_modes
from m4jax.terrain import Terrain

# Short morphs keep the simulated run short; everything else is the thesis's model.
ENERGY = thesis_modes(morph_s=1.0)


def wall_terrain() -> Terrain:
    """4 m x 8 m at 0.1 m; a 0.5 m tall, 0.6 m thick wall spans the whole width at x = 4.0-4.6 m."""
    grid = GridSpec(0.1, (40, 80))
    x, _ = grid.cell_centers()
    h = np.where((x >= 4.0) & (x < 4.6), 0.5, 0.0).astype(np.float32)
    return Terrain("wall", h, grid, start=(1.0, 2.0), goal=(7.0, 2.0))


@pytest.fixture(scope="module")
def truth_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("loop") / "wall.npz"
    s = run(wall_terrain(), LoopConfig(robot="m4", map="truth", replan_s=3.0, max_time_s=40.0), energy=ENERGY,
            log_path=path)
    return s, path


@pytest.mark.slow
def test_m4_reaches_goal_over_the_wall_in_the_right_modes(truth_run):
    s, path = truth_run
    from m4jax.viewer.io import load_run

    assert s["status"] == "done" and s["success"], s
    assert s["goal_dist_m"] <= 0.35
    log = load_run(path)  # the viewer reads it
    x = log.poses[:, 0]
    modes = np.asarray(log.modes)
    assert x[-1] - x[0] > 5.5  # moved ~6 m toward the goal along +x
    # Mode order: drive, morph, fly, morph, drive (collapse repeats).
    order = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    assert order == ["drive", "morph", "fly", "morph", "drive"], order
    # Flying frames over the wall are above it (chassis origin above 0.5 m + the underside offset).
    over = (x > 4.05) & (x < 4.55)
    assert over.any() and (modes[over] == "fly").all()
    assert log.poses[over, 2].min() > 0.5 + 0.11
    # Driving frames are on the ground on either side, never on the wall.
    drive = modes == "drive"
    assert not (drive & (x > 3.7) & (x < 4.9)).any()
    assert s["morphs"] == 2


@pytest.mark.slow
def test_energy_bookkeeping_matches_the_log(truth_run):
    s, path = truth_run
    with np.load(path, allow_pickle=False) as d:
        e_model = d["energy_model_J"]
        e_act = d["energy_actuator_J"]
        t = d["times"]
    # Cumulative energies never decrease, and the summary's totals are the last frame's.
    assert (np.diff(e_model) >= -1e-9).all() and (np.diff(e_act) >= -1e-9).all()
    assert s["energy_model_J"] == pytest.approx(e_model[-1], abs=0.2)
    assert s["energy_actuator_J"] == pytest.approx(e_act[-1], abs=0.2)
    # Morph energy is the model's 30 W x the time spent morphing (2 x 1 s + settling).
    assert s["energy_model_by_mode_J"]["morph"] == pytest.approx(30.0 * s["time_by_mode_s"]["morph"], rel=1e-6)
    assert 2.0 <= s["time_by_mode_s"]["morph"] <= 3.0
    # Executed (model) energy within 25 % of the plan on the true map.
    assert abs(s["energy_model_J"] / s["planned"]["energy_J"] - 1) < 0.25
    # The rotors did the flying: rotor energy ~ momentum-theory hover power x flight time, within 40 %
    # (4 x (m g / 4)^1.5 / sqrt(2 rho pi 0.09^2) / (0.6 x 0.85 x 0.95) = 1866 W for the MJCF's 6 kg).
    fly_s = s["time_by_mode_s"]["fly"]
    hover_rotors_W = 4 * (6.0 * 9.81 / 4) ** 1.5 / np.sqrt(2 * 1.225 * np.pi * 0.09**2) / (0.6 * 0.85 * 0.95)
    assert s["power_model"] == "physical"
    assert s["energy_actuator_by_group_J"]["rotors"] == pytest.approx(hover_rotors_W * fly_s, rel=0.4)
    # The avionics draw 10 W all the time; the per-mode split adds up to the total.
    assert s["energy_actuator_by_group_J"]["avionics"] == pytest.approx(10.0 * s["time_s"], abs=0.2)
    assert sum(s["energy_actuator_by_mode_J"].values()) == pytest.approx(s["energy_actuator_J"], abs=0.5)
    assert s["energy_actuator_by_mode_J"]["fly"] > 0.9 * s["energy_actuator_by_group_J"]["rotors"]
    assert t[-1] == pytest.approx(s["time_s"], abs=0.11)


def _poses(tmp_path, seed, name):
    cfg = LoopConfig(robot="m4", map="sensed", seed=seed, max_time_s=3.0, replan_s=1.0)
    s = run(wall_terrain(), cfg, energy=ENERGY, log_path=tmp_path / name)
    with np.load(tmp_path / name, allow_pickle=False) as d:
        return s, d["poses"].copy(), d["cloud_points"].copy()


@pytest.mark.slow
def test_sensed_run_is_deterministic_for_a_seed(tmp_path):
    s1, p1, c1 = _poses(tmp_path, 3, "a.npz")
    s2, p2, c2 = _poses(tmp_path, 3, "b.npz")
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(c1, c2)
    assert s1["energy_actuator_J"] == s2["energy_actuator_J"]
    # It saw the terrain, planned on what it saw, and moved (replanning every second on a map that fills in, its
    # first plans alternate between take-off spots on either side of the wall, so how far it gets in 3 s varies).
    assert s1["plans"] >= 1 and len(c1) > 100
    assert np.linalg.norm(p1[-1, :2] - p1[0, :2]) > 0.1
    _, _, c3 = _poses(tmp_path, 4, "c.npz")
    assert not np.array_equal(c1, c3)  # the seed drives the sensor noise


def test_crash_mid_run_leaves_a_readable_log(tmp_path, monkeypatch):
    from m4jax.loop import follow
    from m4jax.viewer.io import load_run

    calls = {"n": 0}
    real = follow.Follower.step

    def flaky(self, dt):
        calls["n"] += 1
        if calls["n"] == 300:
            raise RuntimeError("follower fault injected by the test")
        return real(self, dt)

    monkeypatch.setattr(follow.Follower, "step", flaky)
    path = tmp_path / "crash.npz"
    with pytest.raises(RuntimeError, match="fault injected"):
        run(wall_terrain(), LoopConfig(robot="m4", map="truth", max_time_s=10.0), energy=ENERGY, log_path=path)
    log = load_run(path)
    assert len(log.times) >= 10 and log.times[-1] == pytest.approx(299 * 0.005, abs=0.11)
    with np.load(path, allow_pickle=False) as d:
        assert str(d["status"]).startswith("crashed: RuntimeError")
        assert "plan_waypoints" in d.files

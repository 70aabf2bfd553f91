"""Plans on the thesis scenarios behave as the thesis describes; bad input fails loudly; the CLI contract."""

import json

import numpy as np
import pytest

from m4jax.planning import calibrated_modes, drone_plan, plan, thesis_modes
from m4jax.planning.cli import main as plan_cli
from m4jax.terrain import SCENARIOS, scenario


@pytest.fixture(scope="module")
def plans():
    out = {}
    for name in SCENARIOS:
        t = scenario(name)
        out[name] = (t, plan(t.height, t.grid, t.start, t.goal), drone_plan(t.height, t.grid, t.start, t.goal))
    return out


@pytest.mark.parametrize("name", SCENARIOS)
def test_m4_never_costs_more_than_the_drone(plans, name):
    _, m4, drone = plans[name]
    assert m4.reachable and drone.reachable
    assert m4.energy_J <= drone.energy_J
    assert m4.energy_J == pytest.approx(m4.graph_cost_J, rel=1e-9)  # one metric: the reported energy is the graph's
    # Reported totals are the sums of the parts.
    parts = sum(s.energy_J for s in m4.segments) + sum(e[2] for e in m4.events)
    assert m4.energy_J == pytest.approx(parts)


def test_maze_stays_on_the_ground_and_ignores_the_pad(plans):
    t, m4, _ = plans["maze"]
    assert set(m4.modes) == {"drive"} and m4.mode_switches == 0
    assert np.all(m4.waypoints[:, 2] < 0.05)  # never on the 1 m pad
    drive = calibrated_modes().modes[0]  # the default energy model (models/energy_m4.json)
    # flat ground: driving J/m x length plus the turns in place (8 headings, turn_J_per_rad x radians turned)
    assert m4.turns_rad > 0 and m4.turn_J == pytest.approx(m4.turns_rad * drive.turn_J_per_rad, rel=1e-6)
    assert m4.energy_J == pytest.approx(m4.length_m * drive.power_W / drive.speed_mps + m4.turn_J, rel=1e-6)


def test_enclosure_flies_over_the_wall(plans):
    t, m4, _ = plans["enclosure"]
    fly = [s for s in m4.segments if s.mode == "fly"]
    assert len(fly) == 1 and m4.mode_switches == 2
    assert fly[0].waypoints[:, 2].max() >= 1.0 + 0.5 - 1e-5  # wall 1 m + 0.5 m clearance
    assert m4.segments[-1].mode == "drive"
    assert np.allclose(m4.waypoints[-1, :2], t.grid.cell_to_world(t.grid.world_to_cell(t.goal)))


def test_step_drives_on_the_plateau(plans):
    t, m4, _ = plans["step"]
    drive_on_top = [s for s in m4.segments if s.mode == "drive" and s.waypoints[:, 2].min() >= 0.5]
    assert drive_on_top, "the plan should drive across the plateau rather than fly all of it"


def test_drone_energy_is_flight_power_times_time_plus_climb(plans):
    t = scenario("maze")
    e = thesis_modes()
    drone = drone_plan(t.height, t.grid, t.start, t.goal, energy=e)
    climb = np.maximum(np.diff(drone.waypoints[:, 2]), 0).sum()
    assert drone.energy_J == pytest.approx(60.0 * drone.length_m + e.modes[1].climb_J_per_m * climb, rel=1e-4)


def test_calibrated_drone_energy_is_cruise_plus_take_off_and_landing(plans):
    """The default (calibrated) drone: cruise power x time at altitude, climb in cruise, and the fly mode's measured
    take-off and landing lines for the vertical parts."""
    _, _, drone = plans["maze"]
    fly = calibrated_modes().modes[1]
    w = drone.waypoints
    up, down = w[1, 2] - w[0, 2], w[-2, 2] - w[-1, 2]
    cruise = w[1:-1]
    climb = np.maximum(np.diff(cruise[:, 2]), 0).sum()
    expected = (fly.power_W * (drone.length_m - up - down) + fly.climb_J_per_m * climb + fly.takeoff_energy_J(up)
                + fly.land_energy_J(down))
    assert drone.energy_J == pytest.approx(expected, rel=1e-4)


def test_bad_input_is_named():
    t = scenario("step")
    with pytest.raises(ValueError, match="off the map"):
        plan(t.height, t.grid, (-1.0, 3.0), t.goal)
    with pytest.raises(ValueError, match="goal .* off the map"):
        plan(t.height, t.grid, t.start, (100.0, 3.0))
    bad = t.height.copy()
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        plan(bad, t.grid, t.start, t.goal)
    with pytest.raises(ValueError, match="shape"):
        plan(t.height[:, :-1], t.grid, t.start, t.goal)
    with pytest.raises(ValueError, match="shape"):
        plan(t.height, t.grid, t.start, t.goal, traversability=np.ones((3, 3)))


def test_goal_in_obstacle_raises_or_snaps_with_report():
    t = scenario("enclosure")
    wall = (13.0 - 3.0 + 0.05, 6.0)  # inside the west wall
    with pytest.raises(ValueError, match="not allowed"):
        plan(t.height, t.grid, t.start, wall)
    p = plan(t.height, t.grid, t.start, wall, snap_tolerance_m=1.0)
    assert p.reachable and 0 < p.snapped["goal"] <= 1.0


def test_unreachable_goal_is_reported_not_faked():
    t = scenario("enclosure")
    p = plan(t.height, t.grid, t.start, t.goal, energy=thesis_modes().restrict(("drive",)))
    assert not p.reachable and len(p.waypoints) == 0 and p.summary()["energy_J"] is None


def test_cli_json_and_exit_codes(capsys, tmp_path):
    assert plan_cli(["--scenario", "maze", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reachable"] is True and out["m4"]["modes"] == ["drive"]
    for key in ("energy_J", "time_s", "length_m", "mode_switches", "modes"):
        assert key in out["m4"] and key in out["drone"]
    assert plan_cli(["--scenario", "enclosure", "--modes", "drive", "--json"]) == 2
    assert json.loads(capsys.readouterr().out)["reachable"] is False
    # A user map from .npz, with --png and --save.
    h = np.zeros((30, 40), np.float32)
    h[:, 20] = 1.0
    np.savez(tmp_path / "m.npz", height=h, resolution=0.1)
    code = plan_cli(["--heightmap", str(tmp_path / "m.npz"), "--start", "0.5,1.5", "--goal", "3.5,1.5",
                     "--png", str(tmp_path / "p.png"), "--save", str(tmp_path / "p.npz"), "--json"])
    assert code == 0
    saved = np.load(tmp_path / "p.npz", allow_pickle=False)
    # the default (calibrated) model drives with 8 headings: 8 drive layers + fly; the value is per mode
    assert saved["move"].shape == (9, 8, 30, 40) and saved["value"].shape == (2, 30, 40)
    assert (tmp_path / "p.png").stat().st_size > 10_000
    assert plan_cli(["--heightmap", str(tmp_path / "m.npz"), "--start", "9,9", "--goal", "1,1"]) == 64  # a start off the map is a usage error (docs/exit-codes.md)
    assert "off the map" in capsys.readouterr().err

"""Hostile input at the boundary: every bad number is a ValueError that names the parameter and its range."""

import math

import pytest

from m4jax.grid import GridSpec
from m4jax.planning.modes import EnergyModel, Mode, Switch, thesis_modes

BAD = [0.0, -1.0, math.inf, math.nan]


@pytest.mark.parametrize("value", BAD)
@pytest.mark.parametrize("name", ["drive_W", "fly_W", "speed_mps", "morph_W", "morph_s"])
def test_thesis_energy_rejects_free_or_non_finite_numbers(name, value):
    with pytest.raises(ValueError, match=r"must be finite, > 0"):
        thesis_modes(**{name: value})


@pytest.mark.parametrize("kw, word", [
    ({"clearance_m": math.nan}, "clearance_m"), ({"clearance_m": -10.0}, "clearance_m"),
    ({"robot_radius_m": -1.0}, "robot_radius_m"), ({"robot_radius_m": 1e5}, "robot_radius_m"),
    ({"climb_efficiency": -1.0}, "climb_efficiency"), ({"climb_efficiency": math.nan}, "climb_efficiency"),
    ({"climb_efficiency": 1.5}, "climb_efficiency"), ({"traversability_threshold": 2.0}, "traversability_threshold"),
    ({"mass_kg": math.inf}, "mass_kg"),
])
def test_other_energy_numbers_name_themselves(kw, word):
    with pytest.raises(ValueError, match=word):
        thesis_modes(**kw)


def test_valid_edges_are_accepted():
    e = thesis_modes(climb_efficiency=0.0, clearance_m=0.0, robot_radius_m=0.0, traversability_threshold=1.0)
    assert e.modes[0].climb_J_per_m == 0.0
    assert thesis_modes(climb_efficiency=1.0).modes[0].climb_J_per_m == pytest.approx(6.0 * 9.81)


def test_custom_modes_are_checked_too():
    drive = Mode("drive", 1.0, 1.0, traversability="drive", ground=True)
    with pytest.raises(ValueError, match="climb_J_per_m"):
        EnergyModel(modes=(Mode("drive", 1.0, 1.0, "drive", True, climb_J_per_m=-5.0),), switches=())
    with pytest.raises(ValueError, match="time_s"):
        EnergyModel(modes=(drive, Mode("fly", 60.0, 1.0, None, False)), switches=(Switch("drive", "fly", 0.0, 30.0),))
    with pytest.raises(ValueError, match="must be a number"):
        EnergyModel(modes=(Mode("drive", "lots", 1.0, "drive", True),), switches=())


@pytest.mark.parametrize("res", [0.0, -0.1, math.nan, math.inf, 1e-30, 1e30])
def test_grid_resolution_outside_the_accepted_range(res):
    with pytest.raises(ValueError, match="resolution"):
        GridSpec(res, (4, 4))


@pytest.mark.parametrize("port", [-1, 70000])
def test_view_rejects_a_port_outside_tcp(port):
    from m4jax.viewer.cli import ViewConfig, build_app

    with pytest.raises(SystemExit, match="0..65535"):
        build_app(ViewConfig(scenario="step", port=port))


def test_plan_cli_names_a_bad_energy_number(capsys):
    from m4jax.planning.cli import main

    assert main(["--scenario", "step", "--energy.drive-power-W", "0"]) != 0
    err = capsys.readouterr().err
    assert "mode 'drive': power_W must be finite, > 0" in err, err

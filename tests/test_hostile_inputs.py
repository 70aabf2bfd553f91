"""Hostile input at the boundary: every bad number is a ValueError that names the parameter and its range."""

import math

import numpy as np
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
    from m4jax._exit import USAGE, CliError
    from m4jax.viewer.cli import ViewConfig, build_app

    with pytest.raises(CliError, match="0..65535") as e:
        build_app(ViewConfig(scenario="step", port=port))
    assert e.value.code == USAGE


def test_plan_cli_names_a_bad_energy_number(capsys):
    from m4jax.planning.cli import main

    assert main(["--scenario", "step", "--energy.drive-power-W", "0"]) != 0
    err = capsys.readouterr().err
    assert "mode 'drive': power_W must be finite, > 0" in err, err


# ---------------------------------------------------------------------------------------- extreme heights


def _wall(height, shape=(30, 30)):
    a = np.zeros(shape, np.float32)
    a[:, shape[1] // 2] = height
    return a


S, G = (0.6, 1.5), (2.4, 1.5)


def _dijkstra_start_value(p, energy):
    from m4jax.planning.reference import dijkstra_value

    goal_modes = [i for i, m in enumerate(energy.modes) if m.ground]
    ref = dijkstra_value(np.asarray(p.graph.move), np.asarray(p.graph.switch), p.goal_rc, goal_modes)
    return min(ref[i, p.start_rc[0], p.start_rc[1]] for i in goal_modes)


def test_a_1e4_m_wall_plans_to_the_dijkstra_optimum():
    from m4jax.planning import plan

    energy = thesis_modes()
    p = plan(_wall(1e4), GridSpec(0.1, (30, 30)), S, G, energy=energy)  # float32 ties used to stall extraction
    assert p.reachable and "fly" in p.modes
    assert p.graph_cost_J == pytest.approx(_dijkstra_start_value(p, energy), rel=1e-5)


@pytest.mark.parametrize("offset", [-10.0, 100.0])
def test_thesis_costmap_ignores_a_height_offset(offset):
    from m4jax.planning import plan

    energy = thesis_modes().restrict(("drive",))
    grid = GridSpec(0.1, (30, 30))
    base = plan(_wall(1.0), grid, S, G, energy=energy, costmap="thesis")
    moved = plan(_wall(1.0) + offset, grid, S, G, energy=energy, costmap="thesis")
    assert not base.reachable  # a 1 m wall across the map stops a ground-only robot
    assert not moved.reachable  # with -10 m it used to drive straight over it (cost 60 - 0.1 < 60)
    both = thesis_modes()
    a = plan(_wall(1.0), grid, S, G, energy=both, costmap="thesis")
    b = plan(_wall(1.0) + offset, grid, S, G, energy=both, costmap="thesis")
    assert a.reachable and b.graph_cost_J == pytest.approx(a.graph_cost_J, rel=1e-5)


@pytest.mark.parametrize("value", [1e10, -2e4])
def test_heights_beyond_1e4_m_are_refused_by_name(value):
    from m4jax.planning import plan

    h = np.zeros((100, 100), np.float32)
    h[50, 50] = value
    with pytest.raises(ValueError, match=r"height has 1 value\(s\) beyond \+-10000 m .*row 50, col 50"):
        plan(h, GridSpec(0.1, (100, 100)), (0.6, 1.5), (8.4, 1.5))


def test_one_tall_cell_keeps_the_net_score_local():
    from m4jax.traversability import default_traversability

    grid = GridSpec(0.1, (100, 100))
    flat = np.zeros((100, 100), np.float32)
    spike = flat.copy()
    spike[50, 50] = 1e4
    a = np.asarray(default_traversability(flat, grid, ["drive"])["drive"])
    b = np.asarray(default_traversability(spike, grid, ["drive"])["drive"])
    far = np.ones((100, 100), bool)
    far[30:71, 30:71] = False
    assert b[50, 50] < 0.5
    np.testing.assert_allclose(b[far], a[far], atol=1e-4)


def test_a_robot_wider_than_the_map_is_refused_fast():
    import time

    from m4jax.planning import plan

    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"robot_radius_m=100 is at least half the map's shorter side \(3 m\)"):
        plan(np.zeros((30, 30), np.float32), GridSpec(0.1, (30, 30)), S, G, energy=thesis_modes(robot_radius_m=100.0))
    assert time.perf_counter() - t0 < 30  # it ran > 180 s with an unrolled 3-million-offset disc


def test_disc_max_by_rows_equals_the_offset_definition():
    import jax.numpy as jnp

    from m4jax._filters import disc_max, disc_offsets

    rng = np.random.default_rng(0)
    for _ in range(20):
        h, w = (int(v) for v in rng.integers(1, 14, 2))
        r = float(rng.choice([0.0, 0.5, 1.0, 2.3, 3.5, 9.0, 50.0]))
        outside = float(rng.choice([-np.inf, 1.0]))
        x = rng.normal(size=(h, w)).astype(np.float32)
        pad = np.pad(x, 60, constant_values=outside)
        ref = np.full((h, w), -np.inf, np.float32)
        for dr, dc in disc_offsets(r):
            ref = np.maximum(ref, pad[60 + dr : 60 + dr + h, 60 + dc : 60 + dc + w])
        np.testing.assert_array_equal(np.asarray(disc_max(jnp.asarray(x), r, outside)), ref)


# ---------------------------------------------------------------------------------------- weights checksum


def test_shipped_weights_carry_a_matching_checksum():
    from pathlib import Path

    from safetensors import safe_open

    from m4jax.traversability.weights import CHECKSUM_KEY, load_weights, tensors_sha256

    files = sorted((Path(__file__).resolve().parents[1] / "models").glob("*.safetensors"))
    assert files
    for p in files:
        net = load_weights(p)
        with safe_open(str(p), framework="numpy") as f:
            raw = {k: f.get_tensor(k) for k in f.keys()}
        assert net.metadata[CHECKSUM_KEY] == tensors_sha256(raw), p


def test_changed_floats_in_a_weights_file_are_refused(tmp_path):
    from safetensors import safe_open
    from safetensors.numpy import save_file

    from m4jax.traversability.weights import load_weights, save_weights, weights_path

    src = weights_path("drive")
    out = save_weights(tmp_path / "w.safetensors", load_weights(src))
    assert load_weights(out).params.keys() == load_weights(src).params.keys()
    with safe_open(str(out), framework="numpy") as f:
        header = f.metadata()
        tensors = {k: f.get_tensor(k).copy() for k in f.keys()}
    name = sorted(tensors)[0]
    flat = tensors[name].reshape(-1)
    flat[: max(1, flat.size // 10)] *= 1.5  # 10 % of one tensor's floats
    save_file(tensors, str(out), metadata=header)
    with pytest.raises(ValueError, match=r"w\.safetensors: the tensors do not match the file's tensors_sha256"):
        load_weights(out)

"""End to end: simulated cameras over the ``hilly`` scenario -> map accuracy, and planning on the map."""

from __future__ import annotations

import json

import numpy as np
import pytest

from m4jax.mapping.filters import for_planning
from m4jax.mapping.simulate import SimConfig, map_metrics, map_terrain, scenario_params, trajectory
from m4jax.sensors import DepthCamera
from m4jax.terrain.scenarios import scenario

CAM = DepthCamera(width=64, height=64, march_step=0.1)  # 4096 pixels: the same bucket as the CLI test below


@pytest.fixture(scope="module")
def hilly_map():
    terrain = scenario("hilly")
    cfg = SimConfig(trajectory="sweep", step_m=1.0, sweep_spacing=4.0, camera=CAM)
    params = scenario_params(terrain, resolution=0.1, camera=CAM)
    state, stats = map_terrain(terrain, cfg, params)
    return terrain, state, stats


@pytest.mark.slow
def test_hilly_map_is_accurate_on_observed_cells(hilly_map):
    terrain, state, stats = hilly_map
    m = map_metrics(state, terrain)
    assert m["rmse_m"] <= 0.02, m
    assert m["coverage_of_terrain"] >= 0.8, m
    assert stats["clouds"] == len(trajectory(terrain, SimConfig(trajectory="sweep", step_m=1.0, sweep_spacing=4.0)))


@pytest.mark.slow
def test_plan_on_the_map_matches_plan_on_the_truth(hilly_map):
    from m4jax.planning import calibrated_modes, plan

    terrain, state, _ = hilly_map
    height, known, grid = for_planning(state)
    assert grid == terrain.grid and np.isfinite(height).all()
    # The map's quality alone: heading-free drive, so a pair of 45 deg turns around a bump the map shows a little
    # differently does not count as a map error (the heading lattice has its own tests).
    energy = calibrated_modes(headings=False)
    truth = plan(terrain.height, terrain.grid, terrain.start, terrain.goal, energy=energy)
    mapped = plan(height, grid, terrain.start, terrain.goal, energy=energy)
    assert truth.reachable and mapped.reachable
    assert {s.mode for s in mapped.segments} == {s.mode for s in truth.segments}
    assert abs(mapped.energy_J - truth.energy_J) <= 0.15 * truth.energy_J
    assert abs(mapped.length_m - truth.length_m) <= 0.05 * truth.length_m
    # the mapped path stays close to the true one (the route is 21 m long between hills)
    a = truth.waypoints[:, :2]
    dense = np.concatenate([np.linspace(p, q, 20) for p, q in zip(a[:-1], a[1:])])
    dist = np.min(np.linalg.norm(mapped.waypoints[:, None, :2] - dense[None], axis=2), axis=1)
    assert dist.max() < 1.5 and dist.mean() < 0.6, dist


@pytest.mark.slow
def test_cli_scenario_writes_map_and_metrics(tmp_path, capsys):
    from m4jax.mapping.cli import main

    out = tmp_path / "hilly"
    code = main(["--scenario", "hilly", "--json", "--step", "4", "--camera-width", "64", "--camera-height", "64",
                 "--resolution", "0.1", "--out", str(out)])
    assert code == 0
    m = json.loads(capsys.readouterr().out)
    assert m["rmse_m"] < 0.02 and m["coverage"] > 0.05 and m["points_per_s"] > 0
    assert out.with_suffix(".npz").exists() and out.with_suffix(".png").exists()

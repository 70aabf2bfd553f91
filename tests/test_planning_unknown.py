"""Unknown-cell policies (m4jax.planning.unknown) on a small map: heights and closed cells against brute-force
numpy, the plans they lead to, and the same policy in ``m4jax plan``, ``m4jax view`` and ``m4jax run``."""

import dataclasses
import json
import typing

import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.planning import plan
from m4jax.planning.modes import thesis_modes
from m4jax.planning.unknown import (
    DEFAULT_POLICY,
    POLICIES,
    check_policy,
    closed_to_ground,
    fill_heights,
    planner_inputs,
)

GRID = GridSpec(0.1, (24, 44), (0.0, 0.0))
BAND = slice(17, 27)  # columns never observed: 1.0 m across the whole map, between start and goal
START, GOAL = (0.8, 1.2), (3.6, 1.2)
ENERGY = thesis_modes(robot_radius_m=0.25)


def _world():
    """Flat known ground with a 0.8 m pillar far from the path (bottom-left), a gentle 0.1 m rise on the right (2 cm
    a cell: a ramp, not a kerb); the band is unknown (stored as 0 m, like an unobserved cell of a saved map)."""
    h = np.zeros(GRID.shape, np.float32)
    h[:, 27:] = np.minimum(0.02 * np.arange(1, GRID.shape[1] - 26), 0.1)
    h[0:3, 0:3] = 0.8
    known = np.ones(GRID.shape, bool)
    known[:, BAND] = False
    return np.where(known, h, 0.0).astype(np.float32), known


def _nearest_known(h, known):
    """Brute force: each unknown cell takes the height of the known cell at the least Euclidean distance."""
    rr, cc = np.nonzero(known)
    out = h.copy()
    for r, c in zip(*np.nonzero(~known)):
        i = np.argmin((rr - r) ** 2 + (cc - c) ** 2)
        out[r, c] = h[rr[i], cc[i]]
    return out


def test_policy_names_and_errors():
    assert DEFAULT_POLICY == "optimistic" and set(POLICIES) == {"optimistic", "fly", "fly-high"}
    with pytest.raises(ValueError, match="optimistic, fly, fly-high"):
        check_policy("allow")
    from m4jax.loop.cli import RunArgs
    from m4jax.planning.cli import PlanArgs
    from m4jax.viewer.cli import ViewConfig

    for cfg in (PlanArgs, RunArgs, ViewConfig):  # every command offers the same names, the same default
        field = next(f for f in dataclasses.fields(cfg) if f.name == "unknown")
        assert typing.get_args(typing.get_type_hints(cfg)["unknown"]) == tuple(POLICIES)
        assert field.default == DEFAULT_POLICY


def test_fill_heights_per_policy_against_brute_force():
    h, known = _world()
    # the band's nearest known cells are its side columns (16 at 0 m, 27 at 0.1 m): no ties with 10 columns
    np.testing.assert_array_equal(fill_heights("fly", h, known, 0.1), _nearest_known(h, known))
    high = fill_heights("fly-high", h, known, 0.1)
    assert (high[~known] == np.float32(0.8)).all() and (high[known] == h[known]).all()
    # optimistic: the nearest drivable known ground; here every known cell but the pillar and its rim is drivable,
    # and the band's nearest cells are drivable, so it equals the nearest known height
    np.testing.assert_array_equal(fill_heights("optimistic", h, known, 0.1), _nearest_known(h, known))
    # an upper bound caps unknown cells only
    ub = np.full(GRID.shape, np.nan)
    ub[:, 22:] = 0.05
    ub[0, 0] = -1.0  # a known cell: not capped
    capped = fill_heights("fly-high", h, known, 0.1, upper_bound=ub)
    assert (capped[:, 17:22] == np.float32(0.8)).all() and (capped[:, 22:27] == np.float32(0.05)).all()
    assert capped[0, 0] == np.float32(0.8)
    assert closed_to_ground("optimistic", known) is None
    for p in ("fly", "fly-high"):
        np.testing.assert_array_equal(closed_to_ground(p, known), ~known)


@pytest.fixture(scope="module")
def plans():
    h, known = _world()
    out = {}
    for p in POLICIES:
        hp, trav = planner_inputs(p, h, known, GRID, ["drive"], source="classical")
        out[p] = (hp, trav, plan(hp, GRID, START, GOAL, energy=ENERGY, traversability=trav))
    return out


def test_optimistic_drives_through_the_unknown(plans):
    hp, trav, p = plans["optimistic"]
    assert p.reachable and set(p.modes) == {"drive"}
    xs = p.waypoints[:, 0]
    assert xs.min() < 1.7 and xs.max() > 2.7  # the ground path crosses the band


def test_fly_policies_never_drive_in_or_near_unknown_cells(plans):
    h, known = _world()
    unknown_xy = np.stack(GRID.cell_centers(), -1)[~known]
    for name in ("fly", "fly-high"):
        hp, trav, p = plans[name]
        assert p.reachable and "fly" in p.modes
        assert (np.asarray(trav["drive"])[~known] == 0).all()
        # brute force: every cell a ground move enters keeps the robot radius from every unknown cell centre
        ground = ~np.isinf(np.asarray(p.graph.move)[0]).all(axis=0)
        gxy = np.stack(GRID.cell_centers(), -1)[ground]
        d = np.sqrt(((gxy[:, None, :] - unknown_xy[None]) ** 2).sum(-1)).min(axis=1)
        assert d.min() > ENERGY.robot_radius_m - 1e-6


def test_flight_altitude_over_the_unknown(plans):
    """Flight altitude = max filled height over the footprint disc + clearance (numpy disc), so over the band's
    middle: the nearest side's height for ``fly`` (at column 26, the rising side: the highest known cell the disc
    reaches, ``k`` columns on), the pillar's 0.8 m for ``fly-high``."""
    fly_i = ENERGY.index("fly")
    r = ENERGY.robot_radius_m / GRID.resolution
    k = int(np.floor(r))
    h0, _ = _world()
    for name, expect in (("fly", (0.0, float(h0[12, 26 + k]))), ("fly-high", (0.8, 0.8))):
        hp, _, p = plans[name]
        z = np.asarray(p.graph.z)[fly_i]
        for c, e in ((18, expect[0]), (26, expect[1])):
            rows, cols = np.mgrid[-k:k + 1, -k:k + 1]
            disc = rows**2 + cols**2 <= r * r + 1e-9
            window = hp[12 + rows[disc], c + cols[disc]]
            assert z[12, c] == pytest.approx(window.max() + ENERGY.clearance_m, abs=1e-6)
            assert window.max() == pytest.approx(e, abs=1e-6)
    assert plans["fly-high"][2].energy_J > plans["fly"][2].energy_J > plans["optimistic"][2].energy_J


def _saved_map(tmp_path):
    """The world as ``m4jax map`` saves it: ``elevation`` relative and 0 where unknown, ``is_valid``, world heights."""
    import jax.numpy as jnp

    from m4jax.mapping.io import save_map
    from m4jax.mapping.state import MapParams, init_state

    h, known = _world()
    state = init_state(MapParams(resolution=0.1, shape=GRID.shape), center=(2.2, 1.2, 0.0))
    assert state.grid() == GRID
    state = dataclasses.replace(state, elevation=jnp.asarray(h), is_valid=jnp.asarray(known.astype(np.float32)))
    return save_map(tmp_path / "map.npz", state), known


def test_plan_cli_honours_is_valid(tmp_path, capsys):
    from m4jax.planning.cli import main

    path, known = _saved_map(tmp_path)
    args = ["--heightmap", str(path), "--start", "0.8,1.2", "--goal", "3.6,1.2", "--energy.name", "thesis",
            "--energy.robot-radius-m", "0.25", "--traversability", "classical", "--json"]
    out = {}
    for p in POLICIES:
        assert main(args + ["--unknown", p]) == 0
        out[p] = json.loads(capsys.readouterr().out)
        assert out[p]["unknown"] == p and out[p]["unknown_cells"] == int((~known).sum())
        assert out[p]["traversability"] == "classical"
    assert out["optimistic"]["m4"]["modes"] == ["drive"]
    assert "fly" in out["fly"]["m4"]["modes"] and "fly" in out["fly-high"]["m4"]["modes"]
    assert out["fly-high"]["m4"]["energy_J"] > out["fly"]["m4"]["energy_J"]


def test_viewer_plans_with_the_policy(tmp_path):
    from m4jax.viewer.cli import ViewConfig, build_app

    path, known = _saved_map(tmp_path)
    for p in ("fly-high",):  # the fill and the closed cells at once; the viewer's own tests cover fly
        app = build_app(ViewConfig(map=path, port=0, unknown=p))
        try:
            hp, trav = planner_inputs(p, *_world(), GRID, ["drive"])
            np.testing.assert_array_equal(app.map.height, hp)
            np.testing.assert_allclose(app.traversability["drive"], trav["drive"], atol=1e-6)
        finally:
            app.stop()


def test_sensed_map_closes_cells_by_policy():
    """The loop's sensed map fills and closes cells with the same functions (no cameras needed: a map that has
    seen nothing)."""
    from m4jax.loop.sensing import RayCameras, SensedMap

    grid = GridSpec(0.1, (12, 16), (0.0, 0.0))
    for p in POLICIES:
        m = SensedMap(grid, RayCameras(), ground_z=0.3, unknown=p)
        assert not m.known().any()
        assert (m.height() == np.float32(0.3)).all()
        assert (m.closed() is None) == (p == "optimistic")

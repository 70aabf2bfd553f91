"""The heading lattice: its exposed graph is what the mode rows say, every schedule solves it as scipy's Dijkstra
does, turns are charged (a closed-form oracle on open ground), plans keep their one metric with headings on."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest
from _graphs import mixed_terrain

from m4jax.grid import GridSpec
from m4jax.planning import build_graph, goal_values, plan, solve_value, thesis_modes
from m4jax.planning.lattice import dense, lattice
from m4jax.planning.reference import dijkstra_value
from m4jax.traversability import classical_traversability

TURN_J_PER_RAD = 2.0


def _heading_modes(reverse=False, **kw):
    base = thesis_modes(**kw)
    drive = dataclasses.replace(base.modes[0], headings=True, turn_J_per_rad=TURN_J_PER_RAD, turn_s_per_rad=1.5,
                                reverse=reverse, reverse_factor=1.5 if reverse else 1.0)
    return base.replace(modes=(drive, base.modes[1]))


def _graphs(seed, shape=(20, 24), reverse=False):
    h, trav = mixed_terrain(seed, shape)
    trav = {"drive": np.minimum(trav, classical_traversability(h, 0.1))}
    grid = GridSpec(0.1, shape)
    energy = _heading_modes(reverse, robot_radius_m=0.1)
    flat = build_graph(h, grid, energy.replace(modes=(thesis_modes().modes[0], energy.modes[1])), trav)
    return build_graph(h, grid, energy, trav), flat, energy


@pytest.mark.parametrize("reverse", [False, True])
def test_layers_are_what_the_mode_rows_say(reverse):
    """Layer (drive, k) moves only along DIRS[k] (and back, priced x1.5), turns +-45 deg cost turn_J at allowed
    cells, morphs join every heading to flight; checked against the heading-free graph of the same map."""
    g, flat, energy = _graphs(0, reverse=reverse)
    mv, sw, fm, fs = (np.asarray(a) for a in (g.move, g.switch, flat.move, flat.switch))
    assert mv.shape == (9, 8, 20, 24) and sw.shape == (9, 9, 20, 24)
    np.testing.assert_array_equal(np.asarray(g.layer_mode), [0] * 8 + [1])
    np.testing.assert_array_equal(np.asarray(g.layer_heading), list(range(8)) + [-1])
    allowed = np.asarray(flat.allowed)[0]
    turn = TURN_J_PER_RAD * math.pi / 4
    for k in range(8):
        for d in range(8):
            if d == k:
                _same(mv[k, d], fm[0, d])
            elif reverse and d == (k + 4) % 8:
                _same(mv[k, d], fm[0, d] * 1.5)
            else:
                assert np.isinf(mv[k, d]).all()
        for j in range(8):
            expect = 0.0 if j == k else np.where(allowed, np.float32(turn), np.inf) if (j - k) % 8 in (1, 7) else np.inf
            _same(sw[k, j], np.broadcast_to(expect, allowed.shape).astype(np.float32))
        _same(sw[k, 8], fs[0, 1])  # take off from any heading
        _same(sw[8, k], fs[1, 0])  # land into any heading
    _same(mv[8], fm[1])
    # The static lattice covers every finite entry (the solvers skip the rest).
    lat = lattice(energy)
    for a in range(9):
        for d in range(8):
            assert d in lat.move_dirs[a] or np.isinf(mv[a, d]).all()
        for b in range(9):
            assert a == b or (a, b) in lat.switch_pairs or np.isinf(sw[a, b]).all()


def _same(a, b):
    """Equal up to float32 rounding of a differently fused kernel, with the same infinities."""
    a, b = np.broadcast_arrays(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.isinf(a), np.isinf(b))
    np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-6)


def _check(graph, goal, goal_layers, method, lat, **kw):
    m, _, h, w = graph.move.shape
    mask = np.zeros(m, bool)
    mask[goal_layers] = True
    v, _ = solve_value(graph.move, graph.switch, goal_values((m, h, w), jnp.array(goal), jnp.array(mask)),
                       method=method, lattice=lat, **kw)
    v = np.asarray(v)
    ref = dijkstra_value(graph.move, graph.switch, goal, goal_layers)
    fin = np.isfinite(ref)
    assert (np.isfinite(v) == fin).all(), "reachability differs from Dijkstra"
    assert fin[:8].sum() > 200, "the heading layers carry a real field"
    rel = np.abs(v[fin] - ref[fin]) / np.maximum(ref[fin], 1e-6)
    assert rel.max() <= 1e-5, f"max relative error {rel.max():.2e}"
    return v


@pytest.mark.parametrize("method,seed,reverse", [("lines", 0, False), ("scan", 2, True), ("tiles", 1, True)])
def test_heading_graph_matches_dijkstra(method, seed, reverse):
    """Every schedule with the lattice's skipping, on random heading maps: Dijkstra's values. One jit per schedule
    and lattice, shared with the plan tests (same shapes)."""
    g, _, energy = _graphs(seed, reverse=reverse)
    rng = np.random.default_rng(200 + seed)
    goal = (int(rng.integers(20)), int(rng.integers(24)))
    kw = dict(tile=8, batch=3) if method == "tiles" else {}
    _check(g, goal, list(range(9)), method, lattice(energy), **kw)


def test_heading_free_models_take_the_dense_paths():
    """A model without headings whose switches join every pair (the thesis's) rules nothing out: the solvers take
    their original code paths (its plans are unchanged); a heading model's lattice is sparse."""
    assert lattice(thesis_modes()).is_dense() and dense(9).is_dense()
    lat = lattice(_heading_modes())
    assert not lat.is_dense() and lat.n_layers == 9 and len(lat.switch_pairs) == 8 * 2 + 8 + 8
    assert lat.layers_of(1) == (8,) and lat.into(8) == tuple(range(8))


def _open_map(shape=(12, 24)):
    return np.zeros(shape, np.float32), GridSpec(0.1, shape), {"drive": np.ones(shape, np.float32)}


@pytest.mark.parametrize("start_heading,turns", [(None, 1), (math.pi, 4), (math.pi / 4, 1)])
def test_turns_are_charged(start_heading, turns):
    """Flat open ground, goal 12 cells east and 4 north of the start: every path needs a turn (not on a lattice
    line), the shortest 8-connected length is 4 sqrt 2 + 8 cells, and one 45 deg turn suffices; facing west it takes
    4 (3 to NE, then 1 to E). Closed form: length x J/m + turns x turn_J, against the heading-free optimum
    (no turns charged: the zig-zag and the straight-ish path cost the same there)."""
    height, grid, trav = _open_map()
    energy = _heading_modes(robot_radius_m=0.05).restrict(("drive",))
    start, goal = grid.cell_to_world(np.array([4, 4])), grid.cell_to_world(np.array([8, 16]))
    p = plan(height, grid, start, goal, energy=energy, traversability=trav, start_heading_rad=start_heading)
    free = plan(height, grid, start, goal, energy=thesis_modes(robot_radius_m=0.05).restrict(("drive",)),
                traversability=trav)
    per_m = energy.modes[0].power_W / energy.modes[0].speed_mps
    length = (4 * math.sqrt(2) + 8) * 0.1
    assert free.graph_cost_J == pytest.approx(length * per_m, rel=1e-5)
    turn = TURN_J_PER_RAD * math.pi / 4
    assert p.graph_cost_J == pytest.approx(length * per_m + turns * turn, rel=1e-5)
    assert p.energy_J == pytest.approx(p.graph_cost_J, rel=1e-9)
    assert p.turns_rad == pytest.approx(turns * math.pi / 4) and p.turn_J == pytest.approx(turns * turn, rel=1e-5)
    assert p.time_s == pytest.approx(length / energy.modes[0].speed_mps + turns * math.pi / 4 * 1.5, rel=1e-5)
    assert p.summary()["segments"][0]["turn_J"] == pytest.approx(turns * turn, abs=1e-3)
    # The waypoints carry the yaw the robot holds leaving each one; the pruned path's energy charges its bends.
    assert p.headings.shape == (len(p.waypoints),) and np.isfinite(p.headings).all()
    xy = p.waypoints[:, :2]
    yaw = np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0]))
    np.testing.assert_allclose(p.headings[:-1], yaw, atol=1e-9)
    bends = np.abs((np.diff(yaw) + np.pi) % (2 * np.pi) - np.pi).sum()
    # The first turn is free without a start heading; else from the start's heading layer.
    first = 0.0 if start_heading is None else abs((yaw[0] - p.states[0][0] * math.pi / 4 + np.pi) % (2 * np.pi) - np.pi)
    straight = np.hypot(np.diff(xy[:, 0]), np.diff(xy[:, 1])).sum() * per_m
    assert p.path_energy_J == pytest.approx(straight + TURN_J_PER_RAD * (bends + first), rel=1e-6)
    if start_heading is not None:
        assert p.states[0][0] == round(start_heading / (math.pi / 4)) % 8


def _plane_fit(z, resolution, radius_m):
    """Brute force: per cell, numpy's least-squares plane over the disc of ``radius_m`` (edge cells repeated):
    ``|grad|`` and the largest ``|z - plane|``."""
    e = max(1, int(np.floor(radius_m / resolution + 1e-9)))
    zp = np.pad(z.astype(np.float64), e, mode="edge")
    off = [(dr, dc) for dr in range(-e, e + 1) for dc in range(-e, e + 1) if dr * dr + dc * dc <= e * e]
    A = np.array([[1.0, dc * resolution, dr * resolution] for dr, dc in off])
    grade, rough = np.zeros(z.shape), np.zeros(z.shape)
    for r in range(z.shape[0]):
        for c in range(z.shape[1]):
            v = np.array([zp[r + e + dr, c + e + dc] for dr, dc in off])
            coef = np.linalg.lstsq(A, v, rcond=None)[0]
            grade[r, c] = np.hypot(coef[1], coef[2])
            rough[r, c] = np.abs(v - A @ coef).max()
    return grade, rough


def test_turn_price_follows_the_ground_the_robot_turns_on():
    """Every turn in place costs ``(turn_J_per_rad + turn_J_per_rad_per_grade g + turn_J_per_rad_rough r) pi / 4``
    in the graph, ``g`` the grade of the plane fitted under the turning robot and ``r`` its relief (largest departure
    from that plane over ``ROUGH_FULL_M``, at most 1), both against numpy's least squares cell by cell; the plan's
    turns cost and take what the mode row says where it turns."""
    from m4jax.planning.lattice import ROUGH_FULL_M, TURN_RADIUS_M, turn_terrain

    height, grid, trav = _open_map()
    x, y = grid.cell_centers()
    g, r = (np.asarray(a) for a in turn_terrain(0.08 * x - 0.05 * y, 0.1))
    inner = (slice(3, -3), slice(3, -3))  # the disc inside the map (at the edge, repeated cells bend the plane)
    np.testing.assert_allclose(g[inner], math.hypot(0.08, 0.05), rtol=1e-4)  # a plane: its grade, no relief
    assert np.abs(r[inner]).max() < 1e-3
    rng = np.random.default_rng(3)
    height = (0.08 * x - 0.05 * y + 0.0025 * rng.random(x.shape)).astype(np.float32)
    g_ref, rough_ref = _plane_fit(height, grid.resolution, TURN_RADIUS_M)
    r_ref = np.minimum(rough_ref / ROUGH_FULL_M, 1.0)
    g, r = (np.asarray(a) for a in turn_terrain(height, grid.resolution))
    np.testing.assert_allclose(g, g_ref, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(r, r_ref, atol=2e-3)
    assert 0.05 < r.mean() < 0.95  # the relief spans the proportional range and the cap
    base = _heading_modes(robot_radius_m=0.05).restrict(("drive",))
    drive = dataclasses.replace(base.modes[0], turn_J_per_rad_per_grade=40.0, turn_s_per_rad_per_grade=3.0,
                                turn_J_per_rad_rough=5.0, turn_s_per_rad_rough=0.5)
    energy = base.replace(modes=(drive,))
    price = TURN_J_PER_RAD + 40.0 * g_ref + 5.0 * r_ref
    sw = np.asarray(build_graph(height, grid, energy, trav).switch)
    for a in range(8):
        for b in ((a + 1) % 8, (a - 1) % 8):
            np.testing.assert_allclose(sw[a, b], price * math.pi / 4, rtol=1e-4)
    start, goal = grid.cell_to_world(np.array([4, 4])), grid.cell_to_world(np.array([8, 16]))
    p = plan(height, grid, start, goal, energy=energy, traversability=trav, start_heading_rad=math.pi)
    assert p.reachable and p.turns_rad == pytest.approx(math.pi)  # facing west: four turns
    at = [tuple(a[1:]) for a, b in zip(p.states[:-1], p.states[1:]) if tuple(a[1:]) == tuple(b[1:])]
    assert len(at) == 4  # where it turns is its choice: the price differs from cell to cell
    assert p.turn_J == pytest.approx(sum(price[c] for c in at) * math.pi / 4, rel=1e-4)
    assert p.energy_J == pytest.approx(p.graph_cost_J, rel=1e-6)
    secs = sum(1.5 + 3.0 * g_ref[c] + 0.5 * r_ref[c] for c in at) * math.pi / 4
    assert sum(s.turn_s for s in p.segments) == pytest.approx(secs, rel=1e-4)


def test_plan_energy_is_graph_cost_with_headings_on_rough_ground():
    h, trav = mixed_terrain(4, (20, 24))  # the shapes of the graph tests: their compiled solver serves
    grid = GridSpec(0.1, (20, 24))
    energy = _heading_modes(robot_radius_m=0.1)
    trav = {"drive": np.minimum(trav, classical_traversability(h, 0.1))}
    p = plan(h, grid, (0.25, 0.25), (2.15, 1.75), energy=energy, traversability=trav, snap_tolerance_m=1.0,
             method="lines")
    assert p.reachable
    assert p.energy_J == pytest.approx(p.graph_cost_J, rel=1e-6)
    assert p.graph_cost_J == pytest.approx(float(p.layer_value[p.states[0]]), rel=1e-6)
    assert p.value.shape == (2, 20, 24) and p.layer_value.shape == (9, 20, 24)
    parts = sum(s.energy_J for s in p.segments) + sum(e[2] for e in p.events)
    assert p.energy_J == pytest.approx(parts)
    fly = np.array([m == "fly" for m in p.modes])
    assert np.isnan(p.headings[fly]).all() and np.isfinite(p.headings[~fly]).all()
    # A segment is a run of one mode: a turn in place never opens a new one.
    assert all(a.mode != b.mode for a, b in zip(p.segments[:-1], p.segments[1:]))


def test_padding_to_a_bucket_is_exact():
    """GPU solves pad maps to a few shapes with forbidden cells (one compiled kernel per bucket): the values on
    the map are the unpadded graph's, the padding unreachable."""
    from m4jax.planning.solve import bucket_shape, pad_graph

    assert bucket_shape((120, 240)) == (128, 256) and bucket_shape((1024, 1000)) == (1024, 1024)
    rng = np.random.default_rng(7)
    m, h, w = 2, 12, 9
    move = rng.uniform(0.1, 1.0, (m, 8, h, w)).astype(np.float32)  # finite moves off the map's edge too
    switch = rng.uniform(0.5, 2.0, (m, m, h, w)).astype(np.float32)
    switch[[0, 1], [0, 1]] = 0.0
    gv = goal_values((m, h, w), jnp.array([3, 4]), jnp.array([True, False]))
    padded = pad_graph(jnp.asarray(move), jnp.asarray(switch), gv, (16, 12))
    v, _ = solve_value(*padded, method="lines")
    v = np.asarray(v)
    np.testing.assert_allclose(v[:, :h, :w], dijkstra_value(move, switch, (3, 4), [0]), rtol=1e-5)
    assert np.isinf(v[:, h:]).all() and np.isinf(v[:, :, w:]).all()

"""The solver's value array equals scipy's Dijkstra on the exposed graph; paths cost what the value says."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _graphs import mixed_terrain

from m4jax.grid import GridSpec
from m4jax.planning import EnergyModel, Mode, Switch, build_graph, goal_values, solve_value, thesis_modes
from m4jax.planning.path import extract_states
from m4jax.planning.reference import dijkstra_value
from m4jax.terrain import SCENARIOS, scenario
from m4jax.traversability import classical_traversability


def _check(graph, goal_rc, goal_modes, method, **kw):
    m, _, h, w = graph.move.shape
    mask = np.zeros(m, bool)
    mask[list(goal_modes)] = True
    v, rounds = solve_value(graph.move, graph.switch, goal_values((m, h, w), jnp.array(goal_rc), jnp.array(mask)),
                            method=method, **kw)
    v = np.asarray(v)
    ref = dijkstra_value(graph.move, graph.switch, goal_rc, list(goal_modes))
    fin = np.isfinite(ref)
    assert (np.isfinite(v) == fin).all(), "reachability differs from Dijkstra"
    rel = np.abs(v[fin] - ref[fin]) / np.maximum(ref[fin], 1e-6)
    assert rel.max() <= 1e-5, f"max relative error {rel.max():.2e}"
    return v, int(rounds)


def _random_graph(seed, shape=(24, 30)):
    h, trav = mixed_terrain(seed, shape)  # driving open on part of the map, walls to fly over
    grid = GridSpec(0.1, shape)
    energy = thesis_modes(robot_radius_m=0.1)
    graph = build_graph(h, grid, energy, {"drive": np.minimum(trav, classical_traversability(h, 0.1))})
    assert np.isfinite(np.asarray(graph.move[0])).mean() > 0.1  # the drive layer has moves to relax
    return graph, shape


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("method", ["lines", "scan"])
def test_value_matches_dijkstra_random(seed, method):
    graph, (h, w) = _random_graph(seed)
    rng = np.random.default_rng(100 + seed)
    goal = (int(rng.integers(h)), int(rng.integers(w)))
    v, rounds = _check(graph, goal, [0, 1], method)
    assert rounds < h * w  # far fewer than one round per cell


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tiles_match_dijkstra_random(seed):
    """Many small tiles (8 x 8 over 24 x 30: a ragged last row and column), small batches: the tile logic
    (halos, edge keys, pending tiles, padding) is exercised, and the fixed point is Dijkstra's."""
    graph, (h, w) = _random_graph(seed)
    rng = np.random.default_rng(100 + seed)
    goal = (int(rng.integers(h)), int(rng.integers(w)))
    _check(graph, goal, [0, 1], "tiles", tile=8, batch=3)


def test_tiles_equal_lines_bit_for_bit_on_a_cluttered_map():
    """Same fixed point, same float32 sums along the same best paths: the schedules agree exactly."""
    from m4jax.terrain.generate import generate

    hgt = generate(3, (72, 88), 0.1)
    graph = build_graph(hgt, GridSpec(0.1, hgt.shape), thesis_modes(), {"drive": classical_traversability(hgt, 0.1)})
    gv = goal_values((2, 72, 88), jnp.array([60, 70]), jnp.array([True, False]))
    a, _ = solve_value(graph.move, graph.switch, gv, method="lines")
    b, _ = solve_value(graph.move, graph.switch, gv, method="tiles", tile=16, batch=4)
    _check(graph, (60, 70), [0], "tiles", tile=16, batch=4)
    assert np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("name", SCENARIOS)
def test_value_matches_dijkstra_scenarios(name):
    t = scenario(name)
    graph = build_graph(t.height, t.grid, thesis_modes(), {"drive": classical_traversability(t.height, 0.1)})
    goal = tuple(int(i) for i in t.grid.world_to_cell(t.goal))
    v, rounds = _check(graph, goal, [0], "lines")
    assert rounds <= 10, rounds
    # The greedily extracted path costs exactly the start's value.
    s = tuple(int(i) for i in t.grid.world_to_cell(t.start))
    states, cost = extract_states(v, np.asarray(graph.move), np.asarray(graph.switch), (0, *s), {(0, *goal)})
    assert cost == pytest.approx(v[0][s], rel=1e-5)
    assert states[-1] == (0, *goal)


def test_thesis_preset_graph_is_solved_exactly():
    t = scenario("step")
    graph = build_graph(t.height, t.grid, thesis_modes(), {"drive": classical_traversability(t.height, 0.1)},
                        preset="thesis")
    _check(graph, tuple(int(i) for i in t.grid.world_to_cell(t.goal)), [0], "lines")


def test_third_mode_needs_no_planner_change():
    """A segway posture: faster, costlier per metre, gated by its own layer. Only the tables change."""
    base = thesis_modes()
    segway = Mode("segway", power_W=4.0, speed_mps=2.0, traversability="segway", ground=True)
    energy = EnergyModel(
        modes=base.modes + (segway,),
        switches=base.switches + (Switch("drive", "segway", 1.0, 10.0), Switch("segway", "drive", 1.0, 10.0)),
    )
    graph, (h, w) = _random_graph(3)
    hgt = np.zeros((h, w), np.float32)
    trav = np.ones((h, w), np.float32)
    trav_seg = trav.copy()
    trav_seg[:, 10:12] = 0.0  # segway can't cross this strip, drive can
    grid = GridSpec(0.1, (h, w))
    g3 = build_graph(hgt, grid, energy.replace(robot_radius_m=0.05), {"drive": trav, "segway": trav_seg})
    assert g3.move.shape == (3, 8, h, w) and g3.switch.shape == (3, 3, h, w)
    _check(g3, (5, 25), [0, 2], "lines")
    _check(g3, (5, 25), [0, 2], "tiles", tile=8, batch=2)
    from m4jax.planning import plan

    p = plan(hgt, grid, (0.25, 0.55), (2.55, 0.55), energy=energy.replace(robot_radius_m=0.05),
             traversability={"drive": trav, "segway": trav_seg})
    assert p.reachable and p.graph_cost_J == pytest.approx(float(p.value[0, 5, 2]), rel=1e-6)


@pytest.mark.parametrize("method", ["lines", "tiles"])
def test_vmap_over_goals_matches_single_solves(method):
    graph, (h, w) = _random_graph(4, shape=(16, 20))
    goals = jnp.array([[4, 15], [10, 15], [14, 12]])  # drive-open cells: real drive-mode fields
    mask = jnp.array([True, False])
    kw = dict(method=method, tile=8, batch=2)
    batched = jax.vmap(lambda g: solve_value(graph.move, graph.switch, goal_values((2, h, w), g, mask), **kw)[0])(goals)
    for i, g in enumerate(np.asarray(goals)):
        single, _ = solve_value(graph.move, graph.switch, goal_values((2, h, w), jnp.asarray(g), mask))
        np.testing.assert_array_equal(np.asarray(batched[i]), np.asarray(single))


def test_vmap_over_maps_matches_single_solves():
    graphs = [_random_graph(s, shape=(16, 20))[0] for s in (5, 6)]
    move = jnp.stack([g.move for g in graphs])
    switch = jnp.stack([g.switch for g in graphs])
    gv = goal_values((2, 16, 20), jnp.array([4, 4]), jnp.array([True, False]))  # drive-open on both maps
    batched, _ = jax.vmap(lambda m, s: solve_value(m, s, gv))(move, switch)
    for i, g in enumerate(graphs):
        single, _ = solve_value(g.move, g.switch, gv)
        np.testing.assert_array_equal(np.asarray(batched[i]), np.asarray(single))


def test_finite_costs_on_edges_leaving_the_map_are_ignored():
    """A hand-made graph may put finite costs on moves that leave the map; they must not wrap around."""
    rng = np.random.default_rng(7)
    m, h, w = 2, 12, 9
    move = jnp.asarray(rng.uniform(0.1, 1.0, (m, 8, h, w)).astype(np.float32))
    switch = jnp.asarray(rng.uniform(0.5, 2.0, (m, m, h, w)).astype(np.float32))
    switch = switch.at[jnp.arange(m), jnp.arange(m)].set(0.0)
    gv = goal_values((m, h, w), jnp.array([3, 4]), jnp.array([True, False]))
    ref = dijkstra_value(move, switch, (3, 4), [0])
    for method in ("lines", "scan", "tiles"):
        v, _ = solve_value(move, switch, gv, method=method, tile=4)
        np.testing.assert_allclose(np.asarray(v), ref, rtol=1e-5)


def test_tiles_pass_paths_through_tile_corners():
    """Corridors one cell wide along both diagonals of a 16 x 16 map cut into 4 x 4 tiles: every step from one
    tile to the next is a diagonal move through a tile corner, so a neighbour is reached only through the
    corner cells of the halo (the keys of the diagonal neighbours)."""
    from _graphs import diagonal_corridors

    n = 16
    move, switch = diagonal_corridors(n)
    for goal in [(0, 0), (0, n - 1)]:
        gv = goal_values((1, n, n), jnp.array(goal), jnp.array([True]))
        v, _ = solve_value(jnp.asarray(move), jnp.asarray(switch), gv, method="tiles", tile=4, batch=2)
        ref = dijkstra_value(move, switch, goal, [0])
        v = np.asarray(v)
        assert (np.isfinite(v) == np.isfinite(ref)).all()
        assert np.isfinite(ref[0, n - 1, n - 1]) and np.isfinite(ref[0, n - 1, 0])  # both corridors reach the goal
        fin = np.isfinite(ref)
        np.testing.assert_allclose(v[fin], ref[fin], rtol=1e-5)


def test_tiles_unrolled_sweeps_give_the_same_values():
    """Accelerators unroll the sweeps' line loops (a speed choice only): the values must not change."""
    from m4jax.planning.solve import solve_tiles

    graph, (h, w) = _random_graph(4, shape=(16, 20))
    gv = goal_values((2, h, w), jnp.array([4, 15]), jnp.array([True, False]))
    a, _ = solve_tiles(graph.move, graph.switch, gv, tile=4, batch=3, unroll=False)
    b, _ = solve_tiles(graph.move, graph.switch, gv, tile=4, batch=3, unroll=True)
    assert np.array_equal(np.asarray(a), np.asarray(b))
    assert np.isfinite(np.asarray(a)[0]).sum() > 50  # a real drive-mode field, not just the goal
    _check(graph, (4, 15), [0], "tiles", tile=4, batch=3)


def test_tiles_batches_per_trip_change_nothing():
    """``KernelOptions.steps`` batches per loop trip (the kernel's ``inner`` is tested with the kernel): the
    batches past the fixed point are empty, so values and the batch count stay the same."""
    from m4jax.planning.solve import KernelOptions, solve_tiles

    graph, (h, w) = _random_graph(5, shape=(24, 28))
    gv = goal_values((2, h, w), jnp.array([20, 3]), jnp.array([True, False]))
    a, na = solve_tiles(graph.move, graph.switch, gv, tile=4, batch=2, kernel=False, options=KernelOptions(steps=1))
    b, nb = solve_tiles(graph.move, graph.switch, gv, tile=4, batch=2, kernel=False, options=KernelOptions(steps=3))
    assert int(na) == int(nb) > 6 and int(na) % 3  # several trips, the last one partly empty
    assert np.array_equal(np.asarray(a), np.asarray(b))
    assert np.isfinite(np.asarray(a)[0]).sum() > 50
    _check(graph, (20, 3), [0], "tiles", tile=4, batch=2)

"""The anchor solvers of m4jax.bench.anchors and the scipy reference agree with scipy's Dijkstra (and a brute-force Floyd-Warshall) on random graphs."""

import math

import numpy as np
import pytest

from m4jax.bench.anchors import (
    TimeLimitExceeded,
    ground_weights,
    path_cost,
    pyastar2d_path,
    python_astar,
    python_dijkstra_value,
    wavefront_value,
)
from m4jax.planning.costmap import DIRS
from m4jax.planning.reference import scipy_graph, scipy_value

M, H, W = 2, 7, 9  # one shape for every jitted call: one compile


def random_graph(seed, p_forbid=0.25, m=M, h=H, w=W, keep=(0, 0)):
    rng = np.random.default_rng(seed)
    move = rng.uniform(0.5, 3.0, size=(m, 8, h, w))
    move[rng.random(move.shape) < p_forbid] = np.inf
    for d, (dr, dc) in enumerate(DIRS):  # edges off the map are forbidden, as in the costmap
        if dr == 1:
            move[:, d, -1, :] = np.inf
        if dr == -1:
            move[:, d, 0, :] = np.inf
        if dc == 1:
            move[:, d, :, -1] = np.inf
        if dc == -1:
            move[:, d, :, 0] = np.inf
    switch = rng.uniform(0.0, 5.0, size=(m, m, h, w))
    switch[rng.random(switch.shape) < 0.3] = np.inf
    # Obstacle cells per mode: nothing enters or leaves them in that mode, so some states are unreachable.
    blocked = rng.random((m, h, w)) < p_forbid / 2
    blocked[:, keep[0], keep[1]] = False  # the goal cell stays open
    move[np.broadcast_to(blocked[:, None], move.shape)] = np.inf
    for d, (dr, dc) in enumerate(DIRS):
        into = np.zeros_like(blocked)
        into[:, max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)] = blocked[
            :, max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)]
        move[:, d][into] = np.inf
    switch[np.broadcast_to(blocked[:, None], switch.shape)] = np.inf
    switch[np.broadcast_to(blocked[None, :], switch.shape)] = np.inf
    for a in range(m):
        switch[a, a] = 0.0
    return move.astype(np.float32), switch.astype(np.float32)


def goal_at(rc, modes, m=M, h=H, w=W):
    g = np.full((m, h, w), np.inf, np.float32)
    for a in modes:
        g[a, rc[0], rc[1]] = 0.0
    return g


def floyd_warshall_value(move, switch, goal):
    """Brute force with no shared code: dense all-pairs shortest paths, then min over exits."""
    m, _, h, w = move.shape
    n = m * h * w
    dist = np.full((n, n), np.inf)
    np.fill_diagonal(dist, 0.0)
    sid = lambda a, r, c: (a * h + r) * w + c  # noqa: E731
    for a in range(m):
        for r in range(h):
            for c in range(w):
                for d, (dr, dc) in enumerate(DIRS):
                    if 0 <= r + dr < h and 0 <= c + dc < w:
                        i, j = sid(a, r, c), sid(a, r + dr, c + dc)
                        dist[i, j] = min(dist[i, j], move[a, d, r, c])
                for b in range(m):
                    if b != a:
                        i, j = sid(a, r, c), sid(b, r, c)
                        dist[i, j] = min(dist[i, j], switch[a, b, r, c])
    for k in range(n):
        dist = np.minimum(dist, dist[:, k : k + 1] + dist[k : k + 1, :])
    return np.min(dist + goal.reshape(1, n).astype(np.float64), axis=1).reshape(m, h, w)


def assert_same_value(got, want, rtol=1e-5):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], rtol=rtol, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_wavefront_and_python_dijkstra_equal_scipy(seed):
    goal_rc = (seed % H, (3 * seed) % W)
    move, switch = random_graph(seed, keep=goal_rc)
    goal = goal_at(goal_rc, modes=[0])
    want = scipy_value(scipy_graph(move, switch), goal)
    assert np.isfinite(want).sum() > 10 and not np.isfinite(want).all()  # a non-trivial reachable set
    wave, rounds = wavefront_value(move, switch, goal)
    assert_same_value(wave, want)
    assert_same_value(python_dijkstra_value(move, switch, goal), want, rtol=1e-12)
    # A plain wavefront needs about one round per edge of the longest optimal path: at least the
    # Chebyshev distance from the goal to the farthest reachable cell.
    reach = np.argwhere(np.isfinite(want))[:, 1:]
    cheb = np.max(np.abs(reach - np.array(goal_rc)).max(axis=1))
    assert rounds >= cheb


def test_scipy_and_python_dijkstra_equal_brute_force():
    move, switch = random_graph(7, m=2, h=4, w=5, keep=(1, 3))
    goal = goal_at((1, 3), modes=[0, 1], m=2, h=4, w=5)
    want = floyd_warshall_value(move, switch, goal)
    assert_same_value(scipy_value(scipy_graph(move, switch), goal), want, rtol=1e-12)
    assert_same_value(python_dijkstra_value(move, switch, goal), want, rtol=1e-12)


def test_nonzero_exit_costs_and_three_modes():
    move, switch = random_graph(11, m=3, h=H, w=W, keep=(2, 2))
    goal = np.full((3, H, W), np.inf, np.float32)
    goal[0, 2, 2], goal[2, 2, 2] = 0.0, 4.0  # landing in mode 2 costs 4 J more
    want = floyd_warshall_value(move, switch, goal)
    assert_same_value(scipy_value(scipy_graph(move, switch), goal), want, rtol=1e-12)
    assert_same_value(python_dijkstra_value(move, switch, goal), want, rtol=1e-12)
    wave, _ = wavefront_value(move, switch, goal)
    assert_same_value(wave, want)


@pytest.mark.parametrize("seed", [0, 5])
def test_python_astar_matches_value_and_returns_a_real_path(seed):
    goal_rc = (H - 1, W - 2)
    move, switch = random_graph(seed, p_forbid=0.1, keep=goal_rc)
    goal = goal_at(goal_rc, modes=[0])
    value = scipy_value(scipy_graph(move, switch), goal)
    start = (0, 1)
    cost, path, expanded = python_astar(move, switch, goal, start, start_modes=[0])
    assert cost == pytest.approx(value[0, start[0], start[1]], rel=1e-12)
    assert path[0] == (0, *start) and path[-1] == (0, *goal_rc) and expanded <= M * H * W
    total = 0.0
    for (a, r, c), (b, r2, c2) in zip(path[:-1], path[1:]):
        if a == b:
            total += float(move[a, DIRS.index((r2 - r, c2 - c)), r, c])
        else:
            assert (r, c) == (r2, c2)
            total += float(switch[a, b, r, c])
    assert total == pytest.approx(cost, rel=1e-6)


def test_astar_unreachable_goal():
    move, switch = random_graph(3)
    move[:] = np.inf
    switch[0, 1] = switch[1, 0] = np.inf
    cost, path, _ = python_astar(move, switch, goal_at((3, 3), [0]), (0, 0), start_modes=[0, 1])
    assert cost == math.inf and path == []


def test_pyastar2d_path_is_valid_and_no_cheaper_than_optimal():
    move, switch = random_graph(4, p_forbid=0.05)
    single = move[:1]
    weights, scale = ground_weights(single)
    assert weights.min() == 1.0 and scale > 0
    goal_rc = (H - 1, W - 1)
    path = pyastar2d_path(weights, (0, 0), goal_rc)
    assert path is not None and tuple(path[0]) == (0, 0) and tuple(path[-1]) == goal_rc
    cost = path_cost(single, 0, path)
    sw = np.zeros((1, 1, H, W), np.float32)
    best = scipy_value(scipy_graph(single, sw), goal_at(goal_rc, [0], m=1))[0, 0, 0]
    # pyastar2d solves a simpler problem (cell weights, diagonals priced as straight moves), so its path
    # priced on the real graph can only be as good as the optimum, never better.
    assert np.isfinite(cost) and cost >= best * (1 - 1e-9)


def test_time_limits_stop_the_slow_baselines():
    move, switch = random_graph(0)
    goal = goal_at((0, 0), [0])
    with pytest.raises(TimeLimitExceeded):
        wavefront_value(move, switch, goal, chunk=1, time_limit_s=0.0)
    big_move, big_switch = random_graph(0, p_forbid=0.0, m=1, h=80, w=80)
    with pytest.raises(TimeLimitExceeded):
        python_dijkstra_value(big_move, big_switch, goal_at((0, 0), [0], m=1, h=80, w=80), time_limit_s=0.0)


def test_bad_graphs_are_rejected():
    move, switch = random_graph(0)
    with pytest.raises(ValueError, match="switch"):
        python_dijkstra_value(move, switch[:, :, :3], goal_at((0, 0), [0]))
    bad = move.copy()
    bad[0, 0, 0, 0] = -1.0
    with pytest.raises(ValueError, match="negative"):
        wavefront_value(bad, switch, goal_at((0, 0), [0]))


@pytest.mark.slow
def test_bench_planner_pipeline_on_a_small_generated_map():
    """The benchmark's own measuring path: every solver's value field equals scipy's on a real graph."""
    from m4jax.bench.planner import Config, generated_case, measure, report

    cfg = Config(sizes=(48,), scenarios=False, repeat=1, fill_s=0.0, wavefront_limit_s=30, python_limit_s=30,
                 write=False)
    case = generated_case(48, cfg)
    r = measure(case, cfg, ("lines",), {})
    assert r["solver_lines_err"] <= 1e-5 and r["solver_lines_reach_diff"] == 0
    assert r["wavefront_err"] <= 1e-5 and r["wavefront_reach_diff"] == 0
    assert r["python_dijkstra_err"] <= 1e-9 and r["python_dijkstra_reach_diff"] == 0
    assert r["python_astar_err"] <= 1e-9
    assert r["optimum_J"] == pytest.approx(case.plan_cost, rel=1e-5)
    assert r["pyastar2d_path_J"] >= r["optimum_J"] * (1 - 1e-6) or not np.isfinite(r["pyastar2d_path_J"])
    assert "generated 48²" in report([r], ("lines",), cfg, "cpu")


def test_bench_planner_repeats_fill_the_time_budget():
    from m4jax.bench.planner import Config, _repeats

    cfg = Config(repeat=3, fill_s=0.5)
    assert [_repeats(t, cfg) for t in (0.005, 0.05, 0.3, 4.0, 6.0)] == [50, 10, 3, 3, 1]
    assert _repeats(0.001, Config(repeat=1, fill_s=0.0)) == 1


def test_bench_planner_report_states_the_command_that_reruns_it():
    from m4jax.bench._report import parse_config
    from m4jax.bench.planner import Config, command_line

    cfg = Config(sizes=(256, 1024), methods=("scan", "tiles"), python_limit_s=10.0, scenarios=False,
                 baselines=("scipy",))
    line = command_line(cfg, cfg.methods)
    assert line == ("m4jax bench planner --sizes 256 1024 --methods scan tiles --no-scenarios --baselines scipy "
                    "--python-limit-s 10")
    assert parse_config(Config, line.split()[3:], "m4jax bench planner") == cfg  # the line really reruns it

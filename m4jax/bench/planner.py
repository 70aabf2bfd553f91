"""``m4jax bench planner``: the jitted (mode, cell) solver against the baselines, on the same exposed graph.

For each map (generated terrain at 256^2 ... 2048^2 cells, 0.1 m, and the four thesis scenarios) it builds
the graph once with :func:`m4jax.planning.plan` (classical traversability, the thesis's two modes), then
times on that graph:

* the jitted solver :func:`m4jax.planning.solve_value` (median of repeats after a compile run);
* scipy's Dijkstra (:mod:`m4jax.planning.reference`): building the CSR and solving, separately;
* the anchors of :mod:`m4jax.bench.anchors`: a plain jitted wavefront (one round per edge of path length),
  with a wall-clock limit;
* a pure-Python heap Dijkstra (full value field) and A* (start to goal), like the thesis's, with limits;
* pyastar2d (C++ A*) on the ground mode's cell-weight grid - a different, simpler, single-mode problem.

Accuracy is the max relative error of each value field against scipy's (float64) on the states both reach,
plus the number of states whose reachability differs. On a GPU the JAX solvers run there and scipy,
Python and pyastar2d on the host CPU. Baselines past their limit are reported as stopped or skipped,
never extrapolated into the table's timing columns.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time

import numpy as np

from m4jax.bench._report import (
    machine,
    markdown_table,
    parse_config,
    time_fn,
    write_section,
)

ANCHORS = {
    # Published figures the tables compare with. scipy and pyastar2d: 2-core CPU, one mode, 8-connected
    # 1000^2 grid.
    "cpu_scipy_solve_1000_s": 0.21,
    "cpu_scipy_build_1000_s": 1.0,
    "cpu_pyastar2d_1000_s": 0.098,
    # A sweep prototype on the 2-core CPU, 1024^2 terrain, one mode (scipy solve there 0.28 s).
    "cpu_prototype_1024_s": 0.40,
    "cpu_prototype_scipy_1024_s": 0.28,
    # The sweep prototype on an H100, 1024^2 terrain (17 rounds), and the 5 ms target at 1024^2.
    "gpu_prototype_1024_ms": 9.7,
    "gpu_target_1024_ms": 5.0,
    # Target with 8 drive headings (9 layers) at 1024^2 on an H100, and for a first call on a new shape.
    "gpu_heading_target_1024_ms": 20.0,
    "gpu_first_call_target_s": 10.0,
}


@dataclasses.dataclass
class Config:
    """Time the jitted planner against wavefront, Python heap Dijkstra/A*, scipy Dijkstra and pyastar2d."""

    sizes: tuple[int, ...] = (256, 512, 1024, 2048)
    """Side lengths (cells) of the generated square maps."""
    scenarios: bool = True
    """Also run the four thesis scenarios."""
    quick: bool = False
    """Smoke run: sizes 256 and 512 only, 10 s limits, one repeat, no first-plan rows."""
    methods: tuple[str, ...] = ()
    """Solver schedules to time (``lines``, ``scan``, ``tiles``); empty = ``lines tiles`` on the CPU, the default
    (``tiles``) on a GPU."""
    baselines: tuple[str, ...] = ("scipy", "wavefront", "python", "astar", "pyastar2d")
    """Which baselines to run (scipy is needed for the error columns)."""
    wavefront_limit_s: float = 60.0
    """Stop the plain wavefront after this long (it needs one round per cell of path length)."""
    python_limit_s: float = 60.0
    """Stop (or, when the previous size predicts it, skip) the pure-Python Dijkstra and A* after this long."""
    repeat: int = 3
    """Least timed repeats (median) of the solver and scipy's solve; maps whose first run takes > 5 s get one."""
    fill_s: float = 0.5
    """Fast solves repeat until about this long is timed (at most 50 repeats): a few solves right after the compile
    are too few for a millisecond GPU solve."""
    heading_sizes: tuple[int, ...] = (256, 512, 1024, 2048)
    """Side lengths of the generated maps timed again with 8 drive headings (the calibrated model: drive with
    turns in place, fly), solver and scipy only; empty: none."""
    first_call: tuple[str, ...] = ("1024x1024", "1000x1000", "1024x1024")
    """Map shapes (``HxW``) of the first-plan rows: each a fresh process timing its first ``plan()`` (8 drive
    headings, compile included), in order, sharing one new persistent compilation cache (:mod:`.first_call`);
    empty: none."""
    seed: int = 0
    """Generator seed of the size-N map is ``seed + N``."""
    resolution: float = 0.1
    """Cell size of the generated maps, metres."""
    out: str = "BENCHMARKS.md"
    """Markdown file whose ``planner-cpu``/``planner-gpu`` section is rewritten."""
    json_out: str | None = None
    """Also write every measured number to this JSON file."""
    write: bool = True
    """Rewrite the section of ``out`` (off: print only)."""


# ------------------------------------------------------------------------------------------------ cases


@dataclasses.dataclass
class Case:
    """One benchmark map: the graph ``move (M, 8, H, W)``, ``switch (M, M, H, W)``, ``goal_value (M, H, W)``
    (float32 J), the start cell and modes, the ground mode's index, and the plan's cost (J)."""

    name: str
    move: np.ndarray
    switch: np.ndarray
    goal_value: np.ndarray
    start_rc: tuple[int, int]
    start_modes: list[int]
    ground: int
    plan_cost: float
    lattice: object = None
    """The graph's static :class:`~m4jax.planning.lattice.Lattice` (heading rows), handed to the solver."""


def _case_from_plan(name, height, grid, start, goal, snap, method=None, headings=False):
    import jax.numpy as jnp

    from m4jax.planning import calibrated_modes, goal_values, plan, thesis_modes
    from m4jax.planning.lattice import lattice
    from m4jax.traversability import classical_traversability

    energy = calibrated_modes(headings=True) if headings else thesis_modes()
    trav = classical_traversability(height, grid.resolution)
    p = plan(height, grid, start, goal, energy=energy, traversability=trav, snap_tolerance_m=snap, method=method)
    move, switch = np.asarray(p.graph.move), np.asarray(p.graph.switch)
    m, _, h, w = move.shape
    ground = np.array([md.ground for md in energy.modes])[np.asarray(p.graph.layer_mode)]
    mask = ground if energy.ground_goal else np.ones(m, bool)
    gv = np.asarray(goal_values((m, h, w), jnp.asarray(p.goal_rc), jnp.asarray(mask)))
    allowed = np.asarray(p.graph.allowed)[:, p.start_rc[0], p.start_rc[1]]
    starts = [int(i) for i in np.flatnonzero(ground & allowed)]
    return Case(name, move, switch, gv, p.start_rc, starts, int(np.flatnonzero(ground)[0]), p.graph_cost_J,
                lattice(energy) if headings else None)


def generated_case(n: int, cfg: Config, method: str | None = None, headings: bool = False) -> Case:
    """The graph of a generated ``(n, n)`` map at ``cfg.resolution``; ``method``: the solver ``plan`` uses to
    build it (default: the default); ``headings``: the calibrated model with 8 drive headings instead of the
    thesis's two heading-free modes."""
    from m4jax.grid import GridSpec
    from m4jax.terrain.generate import generate

    grid = GridSpec(cfg.resolution, (n, n))
    height = generate(cfg.seed + n, (n, n), cfg.resolution)
    side = n * cfg.resolution
    # Start and goal near opposite corners, snapped to the nearest drivable cell.
    return _case_from_plan(f"generated {n}²" + (" (8 headings)" if headings else ""), height, grid,
                           (0.05 * side, 0.05 * side), (0.95 * side, 0.95 * side), snap=0.2 * side, method=method,
                           headings=headings)


def scenario_case(name: str) -> Case:
    """The graph of the thesis scenario ``name`` (see :mod:`m4jax.terrain.scenarios`)."""
    from m4jax.terrain.scenarios import scenario

    t = scenario(name)
    return _case_from_plan(f"scenario {name}", t.height, t.grid, t.start, t.goal, snap=0.0)


# --------------------------------------------------------------------------------------------- measuring


def value_error(v, ref) -> tuple[float, int]:
    """For two ``(M, H, W)`` value fields: (max relative error where both are finite, number of states whose
    reachability differs)."""
    v, ref = np.asarray(v, np.float64), np.asarray(ref, np.float64)
    both = np.isfinite(v) & np.isfinite(ref)
    rel = np.abs(v[both] - ref[both]) / np.maximum(np.abs(ref[both]), 1e-9)
    return (float(rel.max()) if rel.size else 0.0), int((np.isfinite(v) != np.isfinite(ref)).sum())


def _repeats(first_s: float, cfg: Config) -> int:
    """Timed repeats after a first run that took ``first_s``: one past 5 s, else ``repeat`` or as many as fill
    ``fill_s`` (at most 50)."""
    if first_s > 5:
        return 1
    return max(cfg.repeat, 1, min(50, int(cfg.fill_s / max(first_s, 1e-6))))


def _timed_once(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def measure(case: Case, cfg: Config, methods, python_est: dict) -> dict:
    """Time every solver of ``methods`` and every baseline on ``case``: one result dict (seconds, errors)."""
    import jax
    import jax.numpy as jnp

    from m4jax.bench import anchors as bl
    from m4jax.planning import reference
    from m4jax.planning.solve import solve_value

    r: dict = {"map": case.name, "shape": list(case.move.shape[2:]), "modes": case.move.shape[0]}
    cells = case.move.shape[2] * case.move.shape[3]
    move_j, switch_j, gv_j = (jax.device_put(jnp.asarray(x)) for x in (case.move, case.switch, case.goal_value))

    ref = None
    if "scipy" in cfg.baselines:
        g, r["scipy_build_s"] = _timed_once(lambda: reference.scipy_graph(case.move, case.switch))
        ref, first = _timed_once(lambda: reference.scipy_value(g, case.goal_value))
        r["scipy_solve_s"] = min(first, time_fn(lambda: reference.scipy_value(g, case.goal_value),
                                                repeat=_repeats(first, cfg), warmup=0))
        del g

    for method in methods:
        key = f"solver_{method}"

        def solve(method=method):
            return jax.block_until_ready(solve_value(move_j, switch_j, gv_j, method=method, lattice=case.lattice))

        jax.clear_caches()  # building the case planned with the default method: compile afresh for 'first call'
        (v, rounds), compile_and_run = _timed_once(solve)
        # The compile run says nothing of a solve's length; one more run does (and warms the clocks). A run that
        # long gets one timed run, and this one is it.
        _, second = _timed_once(solve)
        r[key + "_s"] = second if _repeats(second, cfg) == 1 else time_fn(solve, repeat=_repeats(second, cfg), warmup=0)
        r[key + "_first_s"] = compile_and_run
        r[key + "_rounds"] = int(rounds)
        if ref is not None:
            r[key + "_err"], r[key + "_reach_diff"] = value_error(v, ref)
    if ref is not None:
        r["optimum_J"] = float(np.min(ref[case.start_modes, case.start_rc[0], case.start_rc[1]]))
    r["plan_cost_J"] = case.plan_cost

    if "wavefront" in cfg.baselines:
        chunk = max(4, int(256 * 65536 / cells))  # ~same wall time per chunk at any size, so the limit bites
        try:
            (v, rounds), first = _timed_once(lambda: bl.wavefront_value(
                move_j, switch_j, gv_j, chunk=chunk, time_limit_s=cfg.wavefront_limit_s))
            # The first call compiled; time a second run when it is short enough.
            t = first
            if first < cfg.wavefront_limit_s / 2:
                _, t = _timed_once(lambda: bl.wavefront_value(move_j, switch_j, gv_j, chunk=chunk))
            r["wavefront_s"], r["wavefront_rounds"] = t, rounds
            if ref is not None:
                r["wavefront_err"], r["wavefront_reach_diff"] = value_error(v, ref)
        except bl.TimeLimitExceeded as err:
            r["wavefront_status"] = f"stopped at {err.limit_s:g} s ({str(err).split(': ', 1)[-1]})"

    for name, key in (("python", "python_dijkstra"), ("astar", "python_astar")):
        if name not in cfg.baselines:
            continue
        prev = python_est.get(key)
        if prev is not None:
            est = prev[1] * (cells / prev[0]) ** 1.1
            if est > cfg.python_limit_s:
                r[key + "_status"] = f"skipped (est. {est:.0f} s > {cfg.python_limit_s:g} s)"
                continue
        try:
            if name == "python":
                v, t = _timed_once(lambda: bl.python_dijkstra_value(
                    case.move, case.switch, case.goal_value, time_limit_s=cfg.python_limit_s))
                if ref is not None:
                    r[key + "_err"], r[key + "_reach_diff"] = value_error(v, ref)
            else:
                (cost, _, expanded), t = _timed_once(lambda: bl.python_astar(
                    case.move, case.switch, case.goal_value, case.start_rc, case.start_modes,
                    time_limit_s=cfg.python_limit_s))
                r["python_astar_expanded"] = expanded
                if ref is not None:
                    r["python_astar_err"] = abs(cost - r["optimum_J"]) / max(abs(r["optimum_J"]), 1e-9) \
                        if math.isfinite(cost) else (0.0 if not math.isfinite(r["optimum_J"]) else math.inf)
            r[key + "_s"] = t
            python_est[key] = (cells, t)
        except bl.TimeLimitExceeded as err:
            r[key + "_status"] = f"stopped at {err.limit_s:g} s"
            python_est[key] = (cells, err.limit_s)

    if "pyastar2d" in cfg.baselines:
        try:
            import pyastar2d  # noqa: F401
        except ImportError:
            r["pyastar2d_status"] = "n/a (pyastar2d not installed)"
        else:
            weights, _ = bl.ground_weights(case.move, case.ground)
            goal_rc = tuple(int(x) for x in np.argwhere(np.isfinite(case.goal_value))[0, 1:])
            if not np.isfinite(weights[case.start_rc]):
                r["pyastar2d_status"] = "n/a (start not drivable)"
            else:
                path, first = _timed_once(lambda: bl.pyastar2d_path(weights, case.start_rc, goal_rc))
                reps = 1 if first > 5 else max(cfg.repeat, 1)
                r["pyastar2d_s"] = min(first, time_fn(lambda: bl.pyastar2d_path(weights, case.start_rc, goal_rc),
                                                      repeat=reps, warmup=0))
                r["pyastar2d_path_J"] = math.inf if path is None else bl.path_cost(case.move, case.ground, path)
    return r


def calibrate_scipy(n: int = 1000) -> dict:
    """scipy on the anchor's own problem (one mode, a uniform 8-connected ``(n, n)`` grid): how this host
    compares."""
    from m4jax.planning import reference
    from m4jax.planning.costmap import DIRS

    move = np.empty((1, 8, n, n), np.float32)
    for d, (dr, dc) in enumerate(DIRS):
        move[0, d] = math.hypot(dr, dc)
        move[0, d, (n - 1) if dr == 1 else 0 if dr == -1 else slice(0, 0)] = np.inf
        move[0, d, :, (n - 1) if dc == 1 else 0 if dc == -1 else slice(0, 0)] = np.inf
    goal = np.full((1, n, n), np.inf, np.float32)
    goal[0, -1, -1] = 0.0
    g, build = _timed_once(lambda: reference.scipy_graph(move, np.zeros((1, 1, n, n), np.float32)))
    return {"n": n, "build_s": build, "solve_s": time_fn(lambda: reference.scipy_value(g, goal), repeat=3, warmup=1)}


# ---------------------------------------------------------------------------------------------- reporting


def _ms(s):
    return "–" if s is None else (f"{s * 1e3:.1f}" if s < 10 else f"{s * 1e3:.0f}")


def _sec(s):
    return "–" if s is None else f"{s:.2f}"


def _err(e, diff=None):
    if e is None:
        return "–"
    out = f"{e:.1e}"
    return out if not diff else f"{out} ({diff} reach ≠)"


def report(results: list[dict], methods, cfg: Config, backend: str, meta: dict | None = None) -> str:
    """The markdown section for the results of :func:`measure`: machine line, tables, anchors."""
    from m4jax.planning.solve import KERNEL_DEFAULT, tiles

    meta = meta or {}
    load = meta.get("loadavg")
    lines = [f"Machine: {machine()}" + (f"; 1-min load average {load[0]:.1f} at start, {load[1]:.1f} at end "
                                        "(other jobs share this host: timings are upper bounds)" if load else ""), "",
             "Same exposed graph for every solver (thesis modes drive + fly, classical traversability, 0.1 m cells; "
             "generated maps from `m4jax.terrain.generate`, seed = size). Times are medians after a compile run "
             f"and one more run: at least {cfg.repeat} repeats, or as many as fill {cfg.fill_s:g} s (at most 50); "
             "ratio = solver solve / scipy solve (< 1 = faster than scipy). Errors: max relative error of the value "
             "field vs scipy's float64 Dijkstra over states both reach; '(k reach ≠)' = states whose reachability differs. "
             "'rounds' are whole-map rounds for `lines`/`scan` and tile batches for `tiles` "
             + ("(32 x 32 tiles); " if backend == "cpu" else
                f"({tiles.GPU_TILE} x {tiles.GPU_TILE} tiles, {tiles.GPU_LOCAL_ROUNDS} round(s) of sweeps a batch); ")
             + ("the CPU default is `lines` below 384² cells and `tiles` from there on; the tile batch is about half "
                "the square root of the number of tiles, 4..64." if backend == "cpu" else
                "on a GPU `tiles` relaxes each batch of about 4 x the square root of the number of tiles (8..512) "
                "in one Pallas kernel (`m4jax/planning/solve/tile_kernel.py`, options "
                f"{dataclasses.asdict(KERNEL_DEFAULT)})."),
             ""]
    head = ["map", "states"]
    for m in methods:
        head += [f"solver `{m}` ms", "rounds", "ratio vs scipy", "max rel err"]
    head += ["scipy build ms", "scipy solve ms"]
    rows = []
    for r in results:
        if r.get("headings"):
            continue
        row = [r["map"], f"{r['modes']}×{r['shape'][0]}×{r['shape'][1]}"]
        for m in methods:
            k = f"solver_{m}"
            s, sc = r.get(k + "_s"), r.get("scipy_solve_s")
            row += [_ms(s), r.get(k + "_rounds", "–"), f"{s / sc:.2f}×" if s and sc else "–",
                    _err(r.get(k + "_err"), r.get(k + "_reach_diff"))]
        row += [_ms(r.get("scipy_build_s")), _ms(r.get("scipy_solve_s"))]
        rows.append(row)
    lines += ["**Jitted solver vs scipy's Dijkstra**", "", markdown_table(head, rows), ""]

    head = ["map", "wavefront ms", "wavefront rounds", "wavefront err", "Python Dijkstra s", "Python Dijkstra err",
            "Python A* s", "A* expanded", "A* err", "pyastar2d ms", "pyastar2d path J / optimum J"]
    rows = []
    for r in results:
        if r.get("headings"):
            continue
        pa = r.get("pyastar2d_path_J")
        rows.append([
            r["map"],
            r.get("wavefront_status") or _ms(r.get("wavefront_s")), r.get("wavefront_rounds", "–"),
            _err(r.get("wavefront_err"), r.get("wavefront_reach_diff")),
            r.get("python_dijkstra_status") or _sec(r.get("python_dijkstra_s")),
            _err(r.get("python_dijkstra_err"), r.get("python_dijkstra_reach_diff")),
            r.get("python_astar_status") or _sec(r.get("python_astar_s")), r.get("python_astar_expanded", "–"),
            _err(r.get("python_astar_err")),
            r.get("pyastar2d_status") or _ms(r.get("pyastar2d_s")),
            "–" if pa is None else ("no ground-only path" if math.isinf(pa) else f"{pa:.1f}")
            + f" / {r.get('optimum_J', float('nan')):.1f}",
        ])
    lines += ["**Baselines on the same graph** (wavefront = plain synchronous Bellman-Ford, jitted; Python = "
              "binary-heap Dijkstra over all states / A* start→goal with heuristic min J-per-cell × octile distance; "
              "pyastar2d = C++ A* on the ground mode's cell weights only: a simpler single-mode problem whose "
              "path is then priced on the real graph, so its J can exceed the multimodal optimum)", "",
              markdown_table(head, rows), ""]

    # The published figures of ANCHORS, beside the nearest row of this run.
    by_n = {r["shape"][0]: r for r in results if r["map"].startswith("generated") and not r.get("headings")}
    arows = []
    cal = meta.get("calibration")
    if cal and backend == "cpu":
        n = cal["n"]
        arows.append([f"scipy Dijkstra solve, {n}² 1 mode (2-core CPU)", _ms(ANCHORS["cpu_scipy_solve_1000_s"]),
                      f"{_ms(cal['solve_s'])} (same problem, this host)",
                      f"{cal['solve_s'] / ANCHORS['cpu_scipy_solve_1000_s']:.2f}×"])
        arows.append([f"scipy sparse build, {n}² 1 mode (2-core CPU)", _ms(ANCHORS["cpu_scipy_build_1000_s"]),
                      f"{_ms(cal['build_s'])} (same problem, this host)",
                      f"{cal['build_s'] / ANCHORS['cpu_scipy_build_1000_s']:.2f}×"])
    r1k = by_n.get(1024)
    if r1k:
        if backend == "cpu":
            for label, key, anchor in (
                ("scipy Dijkstra solve, 1000² 1 mode (2-core CPU)", "scipy_solve_s", ANCHORS["cpu_scipy_solve_1000_s"]),
                ("scipy sparse build, 1000² 1 mode (2-core CPU)", "scipy_build_s", ANCHORS["cpu_scipy_build_1000_s"]),
                ("pyastar2d, 1000² (2-core CPU)", "pyastar2d_s", ANCHORS["cpu_pyastar2d_1000_s"]),
                ("scipy solve beside the CPU sweep prototype, 1024² 1 mode", "scipy_solve_s",
                 ANCHORS["cpu_prototype_scipy_1024_s"]),
            ):
                ours = r1k.get(key)
                what = "ground mode only" if key.startswith("pyastar") else "2 modes"
                arows.append([label, _ms(anchor), f"{_ms(ours)} (1024², {what})" if ours else "–",
                              f"{ours / anchor:.2f}×" if ours else "–"])
        for m in methods:
            ours = r1k.get(f"solver_{m}_s")
            if backend == "cpu":
                pairs = (("2-core CPU sweep prototype, 1024² terrain, 1 mode", ANCHORS["cpu_prototype_1024_s"]),)
            else:
                pairs = (("H100 sweep prototype, 1024² terrain", ANCHORS["gpu_prototype_1024_ms"] / 1e3),
                         ("issue target: H100 ≤ 5 ms at 1024², 2 modes", ANCHORS["gpu_target_1024_ms"] / 1e3))
            for label, anchor in pairs:
                arows.append([f"{label} vs solver `{m}` ({backend}, 1024², 2 modes)", _ms(anchor), _ms(ours),
                              f"{ours / anchor:.2f}×" if ours else "–"])
    heads = [r for r in results if r.get("headings")]
    if heads:
        head = ["map", "states"]
        for m in methods:
            head += [f"`{m}` first call s", f"`{m}` warm ms", "rounds", "ratio vs scipy", "max rel err"]
        head += ["scipy build ms", "scipy solve ms"]
        rows = []
        for r in heads:
            row = [r["map"], f"{r['modes']}×{r['shape'][0]}×{r['shape'][1]}"]
            for m in methods:
                k = f"solver_{m}"
                s, sc = r.get(k + "_s"), r.get("scipy_solve_s")
                row += [_sec(r.get(k + "_first_s")), _ms(s), r.get(k + "_rounds", "–"),
                        f"{s / sc:.2f}×" if s and sc else "–", _err(r.get(k + "_err"), r.get(k + "_reach_diff"))]
            row += [_ms(r.get("scipy_build_s")), _ms(r.get("scipy_solve_s"))]
            rows.append(row)
        lines += ["**Heading lattice** (the calibrated model: drive with 8 headings and turns in place, fly heading-free: "
                  "9 layers; the solver skips what the static lattice rules out; the same graph for scipy). 'first "
                  "call' is compile + first solve on the new shape; 'warm' the median of the repeats.", "",
                  markdown_table(head, rows), ""]
    h1k = next((r for r in heads if r["shape"][0] == 1024), None)
    if h1k and backend != "cpu":
        for m in methods:
            ours, first = h1k.get(f"solver_{m}_s"), h1k.get(f"solver_{m}_first_s")
            arows.append([f"target: H100 ≤ 20 ms at 1024², 2 modes with 8 ground headings vs solver `{m}`",
                          _ms(ANCHORS["gpu_heading_target_1024_ms"] / 1e3), _ms(ours),
                          f"{ours / (ANCHORS['gpu_heading_target_1024_ms'] / 1e3):.2f}×" if ours else "–"])
            arows.append([f"target: first call ≤ 10 s on a new shape vs solver `{m}` (1024², 8 headings)",
                          _ms(ANCHORS["gpu_first_call_target_s"]), _ms(first),
                          f"{first / ANCHORS['gpu_first_call_target_s']:.2f}×" if first else "–"])
    fc = meta.get("first_calls") or []
    if fc:
        rows = []
        for i, r in enumerate(fc):
            cache = "empty" if i == 0 else "holds the rows above"
            if "error" in r:
                rows.append([f"{r['shape'][0]}×{r['shape'][1]}", "–", cache, r["error"], "–", "–", "–"])
                continue
            rows.append([f"{r['shape'][0]}×{r['shape'][1]}", f"{r['solver_shape'][0]}×{r['solver_shape'][1]}",
                         cache, _sec(r["first_s"]), _ms(r["warm_s"]), _sec(r["init_s"]), f"{r['cost_J']:.0f}"])
        lines += ["**First plan on a new map shape** (`python -m m4jax.bench.first_call`: each row a fresh process "
                  "that generates the map and calls `plan()` twice: the calibrated M4 with 8 drive headings, the "
                  "default traversability and solver, 0.1 m cells; 'first' includes every compile, 'warm' is the "
                  "second call on the same map; rows in order, sharing one new persistent compilation cache, as "
                  "the `m4jax` command does by default; 'solver shape' is the padded shape the solve compiles for)",
                  "", markdown_table(["map", "solver shape", "cache at start", "first plan s", "warm plan ms",
                                      "backend start s", "plan J"], rows), ""]
        if backend != "cpu":
            for i, r in enumerate(fc):
                if i and "error" not in r:
                    cached = r["solver_shape"] in [q.get("solver_shape") for q in fc[:i]]
                    arows.append([f"target: first call ≤ 10 s on a new shape vs first plan {r['shape'][0]}×"
                                  f"{r['shape'][1]} (cache holds its bucket: {cached})",
                                  _ms(ANCHORS["gpu_first_call_target_s"]), _ms(r["first_s"]),
                                  f"{r['first_s'] / ANCHORS['gpu_first_call_target_s']:.2f}×"])
    if arows:
        lines += ["**Anchors** (published figures; ratio = ours / anchor)", "",
                  markdown_table(["anchor", "anchor ms", "ours ms", "ratio"], arows), ""]
    lines.append(f"Limits: wavefront {cfg.wavefront_limit_s:g} s, Python {cfg.python_limit_s:g} s per map; "
                 "'skipped (est.)' extrapolates the previous size's Python time by cells^1.1. "
                 f"Command: `{command_line(cfg, methods)}`.")
    return "\n".join(lines)


def command_line(cfg: Config, methods) -> str:
    """The ``m4jax bench planner`` line that reruns this table: the sizes and methods, and every other option that
    differs from its default."""
    base = Config()
    parts = ["m4jax bench planner --sizes", *map(str, cfg.sizes), "--methods", *methods]
    if cfg.quick:
        parts.append("--quick")
    for f in dataclasses.fields(Config):
        value = getattr(cfg, f.name)
        if f.name in ("sizes", "methods", "quick", "write", "json_out", "out") or value == getattr(base, f.name):
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "--no-" + f.name.replace("_", "-"))
        elif isinstance(value, tuple):
            parts += [flag, *map(str, value)]
        else:
            parts += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    return " ".join(parts)


def main(argv: list[str] | None = None) -> int:
    """``m4jax bench planner [options]``: measure, print and write the section; returns 0."""
    cfg = parse_config(Config, list(argv or []), "m4jax bench planner")
    import jax

    from m4jax.planning.solve import default_method

    if cfg.quick:
        cfg = dataclasses.replace(cfg, sizes=tuple(s for s in cfg.sizes if s <= 512) or (256,),
                                  heading_sizes=tuple(s for s in cfg.heading_sizes if s <= 256),
                                  wavefront_limit_s=min(cfg.wavefront_limit_s, 10.0),
                                  python_limit_s=min(cfg.python_limit_s, 10.0), repeat=1, fill_s=0.0, first_call=())
    methods = tuple(cfg.methods) or (("lines", "tiles") if default_method() == "lines" else (default_method(),))
    known = ("scipy", "wavefront", "python", "astar", "pyastar2d")
    bad = [m for m in methods if m not in ("lines", "scan", "tiles")] + [b for b in cfg.baselines if b not in known]
    if bad or not cfg.sizes and not cfg.scenarios or any(n < 2 for n in cfg.sizes + tuple(cfg.heading_sizes)):
        print(f"m4jax bench planner: bad option(s) {bad or cfg.sizes}: methods are lines/scan/tiles, baselines "
              f"{'/'.join(known)}, sizes >= 2", file=sys.stderr)
        return 2
    try:
        shapes = [tuple(int(x) for x in s.lower().split("x")) for s in cfg.first_call]
        if any(len(hw) != 2 or min(hw) < 8 for hw in shapes):
            raise ValueError
    except ValueError:
        print(f"m4jax bench planner: --first-call takes shapes HxW of at least 8x8 cells, got {cfg.first_call}",
              file=sys.stderr)
        return 2
    # 'first call' columns time the compile: JAX's persistent cache (which the m4jax command turns on) would turn
    # them into cache reads. The first-plan rows measure the cache apart, in fresh processes.
    jax.config.update("jax_enable_compilation_cache", False)
    backend = jax.default_backend()
    cases = [("size", n) for n in sorted(cfg.sizes)]
    if cfg.scenarios:
        from m4jax.terrain.scenarios import SCENARIOS

        cases += [("scenario", s) for s in SCENARIOS]
    cases += [("headings", n) for n in sorted(cfg.heading_sizes)]
    if "scipy" in cfg.baselines:  # pay scipy.sparse's import and first-call costs outside the timings
        from m4jax.planning import reference

        tiny = np.ones((1, 8, 4, 4), np.float32), np.zeros((1, 1, 4, 4), np.float32)
        reference.scipy_value(reference.scipy_graph(*tiny), np.where(np.arange(16).reshape(1, 4, 4) == 0, 0.0, np.inf))
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    calibration = calibrate_scipy() if "scipy" in cfg.baselines and not cfg.quick else None
    results, python_est = [], {}
    for kind, arg in cases:
        t0 = time.perf_counter()
        if kind == "headings":
            case = generated_case(arg, cfg, headings=True)
            r = measure(case, dataclasses.replace(cfg, baselines=tuple(b for b in cfg.baselines if b == "scipy")),
                        methods, {})
            r["headings"] = True
        else:
            case = generated_case(arg, cfg) if kind == "size" else scenario_case(arg)
            r = measure(case, cfg, methods, python_est if kind == "size" else {})
        r["case_wall_s"] = time.perf_counter() - t0
        results.append(r)
        print(f"[bench planner] {r['map']}: done in {r['case_wall_s']:.1f} s", flush=True)
        del case
    first_calls = []
    if cfg.first_call:
        from m4jax.bench import first_call

        first_calls = first_call.measure(shapes, seed=cfg.seed)
        print(f"[bench planner] first plans: {first_calls}", flush=True)
    meta = {"calibration": calibration, "first_calls": first_calls,
            "loadavg": (load0, os.getloadavg()[0]) if load0 is not None else None}
    body = report(results, methods, cfg, backend, meta)
    print(body)
    if cfg.json_out:
        with open(cfg.json_out, "w") as f:
            json.dump({"machine": machine(), "backend": backend, "meta": meta, "results": results}, f, indent=1,
                      default=str)
    if cfg.write:
        path = write_section(f"planner-{'cpu' if backend == 'cpu' else 'gpu'}", body, cfg.out)
        print(f"wrote section planner-{'cpu' if backend == 'cpu' else 'gpu'} of {path}")
    return 0

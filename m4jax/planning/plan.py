"""User-facing planning: height map + start + goal -> an energy-optimal multimodal plan (and the drone's)."""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.grid import GridSpec
from m4jax.planning.calibrated import calibrated_modes
from m4jax.planning.costmap import Graph, build_graph
from m4jax.planning.lattice import Lattice, lattice, nearest_heading
from m4jax.planning.modes import EnergyModel
from m4jax.planning.path import Segment, build_segments, extract_states
from m4jax.planning.solve import bucket_shape, default_method, goal_values, pad_graph, solve_value


@dataclasses.dataclass(frozen=True)
class Plan:
    """A solved plan. Energies in J, times in s, lengths in m (3-D, vertical moves included)."""

    reachable: bool
    energy_J: float
    """The graph cost of the extracted path: the sum of its move and switch edges, which the solver minimised
    (equals ``graph_cost_J`` up to float rounding; :mod:`m4jax.planning.path`). ``time_s`` and ``length_m``
    are the same path's, along cell-centre edges."""
    time_s: float
    length_m: float
    mode_switches: int
    waypoints: np.ndarray
    """``(N, 3)`` world x, y, z; at a switch the same x-y appears twice (ground, then flight altitude)."""
    modes: tuple[str, ...]
    """Mode of each waypoint."""
    segments: tuple[Segment, ...]
    graph_cost_J: float
    """Value of the start state: the exact optimum of the (unpruned) grid graph."""
    value: np.ndarray
    """``(M, H, W)`` cost-to-go per mode (a mode with headings: at its best heading)."""
    graph: Graph
    mode_names: tuple[str, ...]
    start_rc: tuple[int, int]
    goal_rc: tuple[int, int]
    rounds: int
    solve_s: float
    snapped: dict = dataclasses.field(default_factory=dict)
    """``{"start": metres, "goal": metres}`` for endpoints moved to the nearest allowed cell."""
    events: tuple = ()
    """Switches along the path: (src, dst, energy_J, time_s, vertical_m)."""
    path_energy_J: float = float("nan")
    """Energy of the pruned polyline ``waypoints`` under the straight-segment model (bilinear ground heights),
    plus the switches: what following the pruned geometry would cost by that model; for information."""
    states: tuple = ()
    """The extracted ``(layer, row, col)`` states, start to goal (``graph.layer_mode`` / ``layer_heading`` name
    each layer's mode and heading; without heading modes, layer = mode)."""
    headings: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    """``(N,)`` world yaw (rad, x forward, counter-clockwise) the robot holds leaving each waypoint toward the next
    (the last: its arrival yaw); NaN where the waypoint is in an aerial mode. Turns happen in place at waypoints."""
    layer_value: np.ndarray | None = None
    """``(L, H, W)`` cost-to-go per layer of ``graph`` (equal to ``value`` without heading modes)."""
    turn_J: float = 0.0
    """Graph energy of all turns in place (included in ``energy_J``), J."""
    turns_rad: float = 0.0
    """Radians turned in place along the graph path."""

    def summary(self) -> dict:
        """JSON-ready numbers of the plan: reachable, energy J, time s, length m, mode switches and per-segment
        rows (mode, energy, time, length, turns in place, the ``(N, 3)`` waypoints' count); ``None`` numbers when
        unreachable."""
        return {
            "reachable": self.reachable,
            "energy_J": round(self.energy_J, 3) if self.reachable else None,
            "time_s": round(self.time_s, 3) if self.reachable else None,
            "length_m": round(self.length_m, 3) if self.reachable else None,
            "mode_switches": self.mode_switches,
            "turn_J": round(self.turn_J, 3) if self.reachable else None,
            "turns_rad": round(self.turns_rad, 4) if self.reachable else None,
            "modes": sorted({s.mode for s in self.segments}),
            "graph_cost_J": round(self.graph_cost_J, 3) if self.reachable else None,
            "path_energy_J": round(self.path_energy_J, 3) if self.reachable else None,
            "segments": [
                {"mode": s.mode, "energy_J": round(s.energy_J, 3), "time_s": round(s.time_s, 3),
                 "length_m": round(s.length_m, 3), "turn_J": round(s.turn_J, 3), "turns_rad": round(s.turns_rad, 4),
                 "waypoints": len(s.waypoints)}
                for s in self.segments
            ],
            "snapped_m": self.snapped,
            "rounds": self.rounds,
        }


def _cell(grid: GridSpec, xy, label: str) -> tuple[int, int]:
    xy = np.asarray(xy, dtype=float)
    if xy.shape != (2,) or not np.isfinite(xy).all():
        raise ValueError(f"{label} must be a finite world (x, y) pair in metres, got {xy.tolist()}")
    if not bool(grid.contains(xy)):
        lo, (sx, sy) = grid.origin, grid.size
        raise ValueError(
            f"{label} ({xy[0]:g}, {xy[1]:g}) is off the map: x must be in [{lo[0]}, {lo[0] + sx}), y in [{lo[1]}, {lo[1] + sy})"
        )
    r, c = grid.world_to_cell(xy)
    return int(r), int(c)


def _snap(ok: np.ndarray, rc, grid: GridSpec, tol_m: float, label: str):
    """Return rc if allowed, else the nearest allowed cell within tol_m, else raise."""
    if ok[rc]:
        return rc, 0.0
    cand = np.argwhere(ok)
    if tol_m > 0 and len(cand):
        d = np.hypot(cand[:, 0] - rc[0], cand[:, 1] - rc[1]) * grid.resolution
        i = int(np.argmin(d))
        if d[i] <= tol_m:
            return (int(cand[i, 0]), int(cand[i, 1])), float(d[i])
    raise ValueError(
        f"{label} cell {rc} is not allowed for any ground mode (obstacle, too steep, or within the robot radius "
        f"of one or of the map's edge); move it, or pass snap_tolerance_m > 0 to snap to the nearest allowed cell"
    )


def _traversability(height, grid, energy, traversability):
    if traversability is not None:
        if not isinstance(traversability, dict):
            traversability = {m.traversability: traversability for m in energy.modes if m.ground}
        return traversability
    from m4jax.traversability import default_traversability

    return default_traversability(height, grid, [m.traversability for m in energy.modes if m.ground])


def _solve(graph: Graph, goal_rc, goal_mask, method, lat: Lattice | None = None):
    m, _, h, w = graph.move.shape
    gv = goal_values((m, h, w), jnp.asarray(goal_rc), jnp.asarray(goal_mask))
    method = method or default_method((h, w))
    t0 = time.perf_counter()
    move, switch = graph.move, graph.switch
    if method == "tiles" and jax.default_backend() == "gpu":  # one compiled kernel per bucket of map shapes
        move, switch, gv = pad_graph(move, switch, gv, bucket_shape((h, w)))
    v, rounds = solve_value(move, switch, gv, method=method, lattice=lat)
    v = np.asarray(v)[:, :h, :w]
    return v, int(rounds), time.perf_counter() - t0


def _assemble(value, graph, energy, grid, states, graph_cost, prune, start_yaw=None, **meta) -> Plan:
    z, allowed = np.asarray(graph.z), np.asarray(graph.allowed)
    segments, events = build_segments(states, grid, energy, z, allowed, np.asarray(graph.switch), prune=prune,
                                      move=np.asarray(graph.move), layer_mode=np.asarray(graph.layer_mode),
                                      layer_heading=np.asarray(graph.layer_heading), start_yaw=start_yaw,
                                      turn_ground=graph.turn_ground)
    energy_J = sum(s.energy_J for s in segments) + sum(e[2] for e in events)
    path_energy = sum(s.path_energy_J for s in segments) + sum(e[2] for e in events)
    time_s = sum(s.time_s for s in segments) + sum(e[3] for e in events)
    length = sum(s.length_m for s in segments) + sum(e[4] for e in events)
    wps = np.concatenate([s.waypoints for s in segments])
    modes = tuple(s.mode for s in segments for _ in range(len(s.waypoints)))
    headings = np.concatenate([s.headings for s in segments])
    return Plan(True, float(energy_J), float(time_s), float(length), len(events), wps, modes, tuple(segments),
                float(graph_cost), _per_mode(value, graph, energy), graph, energy.names, events=tuple(events),
                path_energy_J=float(path_energy), states=tuple(states), headings=headings, layer_value=value,
                turn_J=float(sum(s.turn_J for s in segments)), turns_rad=float(sum(s.turns_rad for s in segments)),
                **meta)


def _per_mode(value, graph, energy) -> np.ndarray:
    """``(L, H, W)`` layer values -> ``(M, H, W)``: each mode's least value over its layers."""
    lm = np.asarray(graph.layer_mode)
    if len(lm) == len(energy.modes):
        return value
    return np.stack([value[lm == g].min(axis=0) for g in range(len(energy.modes))])


def _unreachable(value, graph, energy, **meta) -> Plan:
    return Plan(False, float("inf"), float("inf"), float("inf"), 0, np.zeros((0, 3)), (), (), float("inf"),
                _per_mode(value, graph, energy), graph, energy.names, layer_value=value, **meta)


def plan(height, grid: GridSpec, start_xy, goal_xy, *, energy: EnergyModel | None = None, traversability=None,
         costmap: str = "energy", snap_tolerance_m: float = 0.0, prune: bool = True,
         method: str | None = None, start_heading_rad: float | None = None) -> Plan:
    """Plan the least-energy drive-and-fly path from ``start_xy`` to ``goal_xy`` (world metres).

    Args:
        height: ``(H, W)`` finite terrain heights on ``grid``.
        energy: modes and switches (default: the calibrated M4,
            :func:`~m4jax.planning.calibrated.calibrated_modes`; the thesis's: :func:`thesis_modes`).
        traversability: dict layer -> ``(H, W)`` score, or one array for every ground mode; ``None`` uses
            the shipped net where one exists for the layer, else the classical score.
        costmap: ``"energy"`` (physical joules) or ``"thesis"`` (Algorithm 1 weights).
        snap_tolerance_m: move a start/goal that lies in a forbidden cell to the nearest allowed cell within
            this distance (reported in ``Plan.snapped``); 0 = raise instead.
        method: solver schedule, ``"lines"``, ``"scan"`` or ``"tiles"`` (default: ``solve.default_method``,
            by backend and map size).
        start_heading_rad: the robot's world yaw at the start (x forward, counter-clockwise): a mode with headings
            starts in the nearest of its 8 headings. ``None``: any heading (the first turn is free).
    The robot starts on the ground (best ground mode at the start) and, with ``energy.ground_goal``, ends on
    the ground, at any heading.
    """
    energy = energy or calibrated_modes()
    height = grid.check_layer(height, "height")
    s_rc, g_rc = _cell(grid, start_xy, "start"), _cell(grid, goal_xy, "goal")
    if start_heading_rad is not None and not np.isfinite(float(start_heading_rad)):
        raise ValueError(f"start_heading_rad must be a finite yaw in radians or None, got {start_heading_rad!r}")
    trav = _traversability(height, grid, energy, traversability)
    graph = build_graph(height, grid, energy, trav, preset=costmap)
    lat = lattice(energy)
    allowed = np.asarray(graph.allowed)
    lm, lh = np.asarray(lat.layer_mode), np.asarray(lat.layer_heading)
    ground = np.array([m.ground for m in energy.modes])[lm]  # per layer
    ground_ok = allowed[ground].any(axis=0)
    if not ground_ok.any():
        side = min(grid.size)
        why = (f"robot_radius_m={energy.robot_radius_m:g} is at least half the map's shorter side ({side:g} m), and a "
               "ground footprint must lie on the map" if 2 * energy.robot_radius_m >= side else
               "every cell scores below the traversability threshold or lies within the robot radius of one")
        raise ValueError(f"no cell of the map is allowed for a ground mode: {why}")
    snapped = {}
    s_rc, d = _snap(ground_ok, s_rc, grid, snap_tolerance_m, "start")
    if d:
        snapped["start"] = d
    goal_mask = ground if energy.ground_goal else np.ones(len(lm), bool)
    goal_ok = allowed[goal_mask].any(axis=0)
    g_rc, d = _snap(goal_ok, g_rc, grid, snap_tolerance_m, "goal")
    if d:
        snapped["goal"] = d
    value, rounds, solve_s = _solve(graph, g_rc, goal_mask, method, lat)
    meta = dict(start_rc=s_rc, goal_rc=g_rc, rounds=rounds, solve_s=solve_s, snapped=snapped)
    start_layers = ground & allowed[:, s_rc[0], s_rc[1]]
    if start_heading_rad is not None:
        start_layers &= (lh < 0) | (lh == nearest_heading(start_heading_rad))
    start_vals = np.where(start_layers, value[:, s_rc[0], s_rc[1]], np.inf)
    m0 = int(np.argmin(start_vals))
    if not np.isfinite(start_vals[m0]):
        return _unreachable(value, graph, energy, **meta)
    goals = {(int(m), *g_rc) for m in np.flatnonzero(goal_mask)}
    states, cost = extract_states(value, np.asarray(graph.move), np.asarray(graph.switch), (m0, *s_rc), goals)
    k0 = int(lh[m0])
    start_yaw = None if start_heading_rad is None or k0 < 0 else k0 * np.pi / 4
    return _assemble(value, graph, energy, grid, states, cost, prune, start_yaw=start_yaw, **meta)


def drone_plan(height, grid: GridSpec, start_xy, goal_xy, *, energy: EnergyModel | None = None,
               fly_mode: str = "fly", prune: bool = True, method: str | None = None, **_ignored) -> Plan:
    """The thesis's comparison: the same planner restricted to flight. The drone takes off vertically at the
    start, flies at altitude (terrain max over its footprint + clearance), and lands vertically at the goal.

    Args:
        height: ``(H, W)`` finite terrain heights on ``grid`` (metres, axis 0 = y).
        start_xy, goal_xy: world ``(x, y)`` metres, inside the grid.
        energy: the energy model whose ``fly_mode`` prices the flight (default: the calibrated M4,
            :func:`~m4jax.planning.calibrated.calibrated_modes`).

    Returns:
        A :class:`Plan` in one mode: ``(N, 3)`` waypoints from the ground at the start to the ground at the goal.
    """
    energy = energy or calibrated_modes()
    mode = energy.modes[energy.index(fly_mode)]
    if mode.ground:
        raise ValueError(f"drone_plan needs an aerial mode, {fly_mode!r} is a ground mode")
    drone = energy.restrict((fly_mode,), ground_goal=False)
    height = grid.check_layer(height, "height")
    s_rc, g_rc = _cell(grid, start_xy, "start"), _cell(grid, goal_xy, "goal")
    graph = build_graph(height, grid, drone, {}, preset="energy")
    value, rounds, solve_s = _solve(graph, g_rc, np.ones(1, bool), method)
    meta = dict(start_rc=s_rc, goal_rc=g_rc, rounds=rounds, solve_s=solve_s)
    states, cost = extract_states(value, np.asarray(graph.move), np.asarray(graph.switch), (0, *s_rc), {(0, *g_rc)})
    p = _assemble(value, graph, drone, grid, states, cost, prune, **meta)
    # Vertical take-off and landing between the ground and the cruise altitude.
    z = np.asarray(graph.z)[0]
    up = max(float(z[s_rc] - height[s_rc]), 0.0)
    down = max(float(z[g_rc] - height[g_rc]), 0.0)
    e_extra = mode.takeoff_energy_J(up) + mode.land_energy_J(down)
    wps = np.concatenate([[[*p.waypoints[0, :2], height[s_rc]]], p.waypoints, [[*p.waypoints[-1, :2], height[g_rc]]]])
    no_heading = np.full(len(wps), np.nan)  # flight is heading-free
    seg = Segment(mode.name, wps, p.energy_J + e_extra, p.time_s + (up + down) / mode.speed_mps,
                  p.length_m + up + down, p.path_energy_J + e_extra, no_heading)
    return dataclasses.replace(
        p, energy_J=seg.energy_J, time_s=seg.time_s, length_m=seg.length_m, waypoints=wps, headings=no_heading,
        path_energy_J=seg.path_energy_J,
        modes=(mode.name,) * len(wps), segments=(seg,), graph_cost_J=p.graph_cost_J + e_extra,
    )

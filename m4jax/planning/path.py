"""From a value array to a 3-D, mode-tagged, pruned path with its energy, time and length.

Extraction follows the cost-to-go greedily: from the start state take the successor (move or switch) with
the least ``edge + V[next]``; on an exact value array that sum equals ``V[here]`` at every step, so the
extracted path's graph cost equals the start's value.

**One metric**: a segment's ``energy_J``, ``time_s`` and ``length_m`` are the graph's: the sum of the
``move`` edges (cell centre to cell centre, as :mod:`m4jax.planning.costmap` prices them) of the extracted states
in that segment, so a plan's energy is exactly the cost the solver minimised (``Plan.energy_J ==
Plan.graph_cost_J`` up to float rounding). The pruned polyline is the follower's geometry; its energy under
the straight-segment model (ground heights sampled bilinearly every quarter cell) is reported beside it as
``path_energy_J``, for information: on rough ground it can lie above the graph's cost (bumps between cell
centres count as climbing), on smooth ground below it (a straight line is shorter than an 8-connected path).

Pruning is the thesis's (§3.3): within each same-mode partition, waypoints are dropped while the straight
segment from the last kept waypoint stays clear for that mode and costs no more energy than the grid path
it replaces; switch points are never removed. For flight, "clear" means the straight 3-D line stays at or
above the flight altitude (terrain max over the footprint + clearance) everywhere beneath it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from m4jax.grid import GridSpec, bilinear
from m4jax.planning.costmap import DIRS
from m4jax.planning.lattice import turn_terrain
from m4jax.planning.modes import EnergyModel


@dataclasses.dataclass(frozen=True)
class Segment:
    """A run of waypoints in one mode (a switch happens between consecutive segments)."""

    mode: str
    waypoints: np.ndarray
    """``(k, 3)`` world x, y, z, metres."""
    energy_J: float
    """Graph cost of the segment's extracted states (the sum of their move edges), J."""
    time_s: float
    """Graph length / the mode's speed, s."""
    length_m: float
    """3-D length of the graph edges (cell centre to cell centre, on the mode's path height), m."""
    path_energy_J: float = float("nan")
    """Energy of the pruned polyline ``waypoints`` under the straight-segment model (see the module docstring),
    plus, for a mode with headings, ``turn_J_per_rad`` x the heading changes between its straight pieces."""
    headings: np.ndarray | None = None
    """``(k,)`` world yaw (rad, x forward, counter-clockwise) the robot holds leaving each waypoint toward the next
    (the last: its arrival yaw); NaN for an aerial mode."""
    turn_J: float = 0.0
    """Graph energy of the segment's turns in place (included in ``energy_J``), J."""
    turns_rad: float = 0.0
    """Radians turned in place along the graph path (45 deg per turn edge)."""
    turn_s: float = 0.0
    """Time of those turns (included in ``time_s``), s."""


def _descend(value, move, switch, start, goal_states):
    """Greedy descent of ``value``; ``(states, total)``, or ``None`` where it stalls (revisits a state or meets
    no finite successor), which a value array rounded to float32 can do where edge costs fall below its
    resolution (e.g. 0.1 J drive moves beside a 1e6 J value behind a 1e4 m wall)."""
    m_count, h, w = value.shape
    state = start
    states = [state]
    total = 0.0
    seen = {state}
    limit = m_count * h * w
    while state not in goal_states:
        m, r, c = state
        best, best_next, best_cost = np.inf, None, 0.0
        for d, (dr, dc) in enumerate(DIRS):
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w:
                e = float(move[m, d, r, c])
                tot = e + float(value[m, rr, cc])
                if tot < best:
                    best, best_next, best_cost = tot, (m, rr, cc), e
        for b in range(m_count):
            if b != m:
                e = float(switch[m, b, r, c])
                tot = e + float(value[b, r, c])
                if tot < best:
                    best, best_next, best_cost = tot, (b, r, c), e
        if best_next is None or not np.isfinite(best) or best_next in seen or len(states) > limit:
            return None
        state = best_next
        seen.add(state)
        states.append(state)
        total += best_cost
    return states, total


def _exact_value(move, switch, goal_states) -> np.ndarray:
    """Cost-to-go ``(M, H, W)`` in float64 by scipy's Dijkstra from ``goal_states`` (the fallback of
    :func:`extract_states`)."""
    from scipy.sparse.csgraph import dijkstra

    from m4jax.planning.reference import to_scipy

    m, _, h, w = np.shape(move)
    g = to_scipy(move, switch).T.tocsr()
    goals = sorted(mi * h * w + r * w + c for mi, r, c in goal_states)
    return dijkstra(g, directed=True, indices=goals, min_only=True).reshape(m, h, w)


def extract_states(value: np.ndarray, move: np.ndarray, switch: np.ndarray, start: tuple[int, int, int],
                   goal_states: set[tuple[int, int, int]]) -> tuple[list[tuple[int, int, int]], float]:
    """Greedy descent of the value array: the list of (mode, row, col) states and the summed edge cost.

    Where the descent of ``value`` stalls on float32 ties (edge costs below the value's resolution), the path
    is extracted from the exact float64 cost-to-go of the same graph (scipy's Dijkstra) instead; every edge
    costs > 0 (the energy model's checks), so that descent strictly decreases and cannot cycle.
    """
    out = _descend(value, move, switch, start, goal_states)
    if out is None:
        out = _descend(_exact_value(move, switch, goal_states), move, switch, start, goal_states)
    if out is None:
        raise RuntimeError(f"path extraction stalled from state {start}: the start cannot reach the goal on this graph")
    return out


def _cells_on_segment(grid: GridSpec, p0, p1):
    """Cells under the straight x-y segment p0 -> p1, sampled at a quarter cell, with their parameter t."""
    d = np.hypot(p1[0] - p0[0], p1[1] - p0[1])
    n = max(2, int(np.ceil(d / (grid.resolution * 0.25))) + 1)
    t = np.linspace(0.0, 1.0, n)
    xy = p0[None, :2] + t[:, None] * (p1[None, :2] - p0[None, :2])
    rc = grid.world_to_cell(xy)
    rc[:, 0] = np.clip(rc[:, 0], 0, grid.shape[0] - 1)
    rc[:, 1] = np.clip(rc[:, 1], 0, grid.shape[1] - 1)
    return rc, t, xy


class _ModeGeometry:
    """Energy of straight segments and clearance checks for one mode on one map."""

    def __init__(self, grid, mode, z, allowed):
        self.grid, self.mode, self.z, self.allowed = grid, mode, z, allowed
        self._z64 = np.asarray(z, np.float64)  # ground heights along a segment are sampled in float64
        self.per_m = mode.power_W / mode.speed_mps

    def segment(self, p0, p1):
        """(energy, time, length, clear) of flying/driving straight from p0 to p1 (world x, y, z)."""
        rc, t, xy = _cells_on_segment(self.grid, p0, p1)
        ok = bool(self.allowed[rc[:, 0], rc[:, 1]].all())
        if self.mode.ground:
            # bilinear between cell centres: along a grid edge this is the straight line the move cost assumes
            zs = bilinear(self._z64, self.grid.origin, self.grid.resolution, xy[:, 0], xy[:, 1])
            zs[0], zs[-1] = p0[2], p1[2]
        else:
            zs = p0[2] + t * (p1[2] - p0[2])
            ok = ok and bool((zs >= self.z[rc[:, 0], rc[:, 1]] - 1e-4).all())
        steps = np.sqrt(np.sum(np.diff(xy, axis=0) ** 2, axis=1) + np.diff(zs) ** 2)
        length = float(steps.sum())
        climb = float(np.maximum(np.diff(zs), 0.0).sum())
        energy = self.per_m * length + self.mode.climb_J_per_m * climb + self.mode.descent_J_per_m * float(np.maximum(-np.diff(zs), 0.0).sum())
        return energy, length / self.mode.speed_mps, length, ok


def _wrap(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a, np.float64) + np.pi) % (2 * np.pi) - np.pi


def _turn_rad(a: float, b: float) -> float:
    """Magnitude of the turn from yaw ``a`` to yaw ``b`` (0 where either is NaN), rad."""
    return 0.0 if not (np.isfinite(a) and np.isfinite(b)) else float(abs(_wrap(b - a)))


def _yaw(p0, p1, backward: bool) -> float:
    """Heading of a robot going straight from p0 to p1 (facing back if ``backward``), world yaw rad."""
    yaw = float(np.arctan2(p1[1] - p0[1], p1[0] - p0[0]))
    return float(_wrap(yaw + np.pi)) if backward else yaw


@dataclasses.dataclass
class _Run:
    """One same-mode run of extracted states, cells deduplicated (a turn in place keeps the cell)."""

    rc: np.ndarray
    """``(k, 2)`` cells."""
    h_in: np.ndarray
    """``(k,)`` yaw of the layer on arriving at each cell (NaN: heading-free)."""
    h_out: np.ndarray
    """``(k,)`` yaw of the layer on leaving each cell (after its turns in place)."""
    turn_rad: np.ndarray
    """``(k,)`` radians turned in place at each cell."""
    back: np.ndarray
    """``(k,)`` bool: the move leaving each cell goes against the heading (last: False)."""
    move_J: float
    turn_J: float
    length_m: float
    turns: int


def _split_run(run, move, switch, z, resolution, layer_heading) -> _Run:
    rc, h_in, h_out, turn, back = [run[0][1:]], [], [], [0.0], []
    k0 = layer_heading[run[0][0]]
    h_in.append(np.nan if k0 < 0 else k0 * np.pi / 4)
    move_J = turn_J = length = 0.0
    turns = 0
    for (a, r0, c0), (b, r1, c1) in zip(run[:-1], run[1:]):
        if (r0, c0) == (r1, c1):  # a turn in place
            turn_J += float(switch[a, b, r0, c0])
            turn[-1] += np.pi / 4
            turns += 1
            continue
        dr, dc = r1 - r0, c1 - c0
        d = DIRS.index((dr, dc))
        move_J += float(move[a, d, r0, c0]) if move is not None else 0.0
        dz = float(z[a, r1, c1]) - float(z[a, r0, c0])
        length += float(np.sqrt((resolution * np.hypot(dr, dc)) ** 2 + dz**2))
        k = layer_heading[a]
        h_out.append(np.nan if k < 0 else k * np.pi / 4)
        back.append(k >= 0 and d != k)
        rc.append((r1, c1))
        h_in.append(np.nan if k < 0 else k * np.pi / 4)
        turn.append(0.0)
    k1 = layer_heading[run[-1][0]]
    h_out.append(np.nan if k1 < 0 else k1 * np.pi / 4)
    back.append(False)
    return _Run(np.array(rc), np.array(h_in), np.array(h_out), np.array(turn), np.array(back, bool), move_J,
                turn_J, length, turns)


def _prune(points: np.ndarray, geo: _ModeGeometry, info: _Run | None = None, h0: float = np.nan,
           price: np.ndarray | None = None) -> np.ndarray:
    """Indices of the waypoints kept: a waypoint goes where the straight shot from the last kept one stays clear and
    costs no more than the grid path it replaces, both priced by the straight-segment model plus, for a mode with
    headings, the turn price at each point (``price``, J/rad, :meth:`Mode.turn_prices` at the point's
    :func:`~m4jax.planning.lattice.turn_terrain`) x the heading changes there (a shortcut is charged the turns into and out of it,
    the grid path its turns in place; ``h0``: the yaw at the first point, NaN = free). A shortcut never merges
    forward and backward moves."""
    n = len(points)
    if n <= 2:
        return np.arange(n)
    turns = info is not None and price is not None
    price = np.asarray(price, np.float64) if turns else np.zeros(n)
    step_e = np.array([geo.segment(points[i], points[i + 1])[0] for i in range(n - 1)])
    turn_e = np.zeros(n) if info is None else price * info.turn_rad
    cum = np.concatenate([[0.0], np.cumsum(step_e)]) + np.cumsum(turn_e)  # cost up to leaving each point
    back = np.zeros(n, bool) if info is None else info.back
    h_out = np.full(n, np.nan) if info is None else info.h_out
    h_cur = h0
    kept = [0]
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n:
            if back[j] != back[i]:
                break
            e, _, _, ok = geo.segment(points[i], points[j + 1])
            if turns:
                yaw = _yaw(points[i], points[j + 1], bool(back[i]))
                e += price[i] * _turn_rad(h_cur, yaw) + price[j + 1] * _turn_rad(yaw, h_out[j + 1])
                grid = price[i] * _turn_rad(h_cur, h_out[i]) + cum[j + 1] - cum[i]
            else:
                grid = cum[j + 1] - cum[i]
            if not ok or e > grid + 1e-6:
                break
            j += 1
        if turns:
            h_cur = _yaw(points[i], points[j], bool(back[i]))
        kept.append(j)
        i = j
    return np.array(kept)


def _headings(pts: np.ndarray, back: np.ndarray, h_last: float, ground: bool) -> np.ndarray:
    """Yaw the robot holds leaving each waypoint toward the next (the last: its arrival yaw, or ``h_last`` for a
    single waypoint); NaN off the ground."""
    n = len(pts)
    if not ground:
        return np.full(n, np.nan)
    if n == 1:
        return np.array([h_last])
    out = np.array([_yaw(pts[i], pts[i + 1], bool(back[i])) for i in range(n - 1)])
    return np.append(out, out[-1])


def build_segments(states, grid: GridSpec, energy: EnergyModel, z: np.ndarray, allowed: np.ndarray,
                   switch: np.ndarray, prune: bool = True, move: np.ndarray | None = None,
                   layer_mode=None, layer_heading=None, start_yaw: float | None = None, turn_ground=None):
    """Split extracted states into per-mode segments (pruned), and the switch costs between them.

    States are ``(layer, row, col)``; ``layer_mode`` / ``layer_heading`` (``Graph``'s, default: layer = mode, no
    headings) name each layer's mode and heading. A segment is a run of one *mode*: a turn in place (a change of
    heading layer) stays inside it and is counted in its ``turn_J`` / ``turns_rad`` / ``turn_s``.
    With ``move`` (the graph's move array) a segment's energy, time and length are the graph's (the module
    docstring); without it, the pruned polyline's under the straight-segment model (``path_energy_J``).
    ``turn_ground`` (``Graph.turn_ground``, ``(M, 2, H, W)``): the ground the graph priced its turns on; without it
    it is computed again from ``z`` (:func:`~m4jax.planning.lattice.turn_terrain`), once per mode.
    Returns ``(segments, switch_events)``; a switch event is ``(src, dst, energy_J, time_s, vertical_m)``.
    """
    n_layers = z.shape[0]
    layer_mode = np.arange(n_layers) if layer_mode is None else np.asarray(layer_mode)
    layer_heading = np.full(n_layers, -1) if layer_heading is None else np.asarray(layer_heading)
    segments, events = [], []
    grades: dict = {}  # mode -> turn_terrain of its height map (its heading layers share it)
    if turn_ground is not None:
        grades = {g: (a[0], a[1]) for g, a in enumerate(np.asarray(turn_ground))}
    run = [states[0]]
    h_first = np.nan if start_yaw is None else float(start_yaw)

    def close(run, h0):
        layer0 = run[0][0]
        mode = energy.modes[int(layer_mode[layer0])]
        info = _split_run(run, move, switch, z, grid.resolution, layer_heading)
        rc = info.rc
        xy = grid.cell_to_world(rc)
        pts = np.column_stack([xy, z[layer0, rc[:, 0], rc[:, 1]]])
        geo = _ModeGeometry(grid, mode, z[layer0], allowed[layer0])
        heads = mode.ground and mode.headings
        price_J = price_s = None
        if heads:  # turn prices at the run's cells (the graph's: the same grade of the same height map)
            g_mode = int(layer_mode[layer0])
            if g_mode not in grades:
                grades[g_mode] = tuple(np.asarray(a, np.float64) for a in turn_terrain(z[layer0], grid.resolution))
            g, r = (np.asarray(a[rc[:, 0], rc[:, 1]], np.float64) for a in grades[g_mode])
            price_J, price_s = mode.turn_prices(g, r)
        keep = _prune(pts, geo, info if heads else None, h0, price_J) if prune else np.arange(len(pts))
        pts, back = pts[keep], info.back[keep]
        headings = _headings(pts, back, info.h_out[-1] if heads else np.nan, mode.ground)
        pe = pt = pl = 0.0
        for a, b in zip(pts[:-1], pts[1:]):
            de, dt, dl, _ = geo.segment(a, b)
            pe, pt, pl = pe + de, pt + dt, pl + dl
        if heads:  # the turns the follower makes between the pruned segments (and from the run's first heading)
            turned = np.array([_turn_rad(h0, headings[0])] + [
                _turn_rad(a, b) for a, b in zip(headings[:-2], headings[1:-1])])
            at = keep[: len(turned)]
            pe += float(price_J[at] @ turned)
            pt += float(price_s[at] @ turned)
        turns_rad = info.turns * np.pi / 4
        turn_s = float(price_s @ info.turn_rad) if heads else 0.0
        if move is None:
            segments.append(Segment(mode.name, pts, pe, pt, pl, pe, headings))
        else:
            segments.append(Segment(mode.name, pts, info.move_J + info.turn_J, info.length_m / mode.speed_mps + turn_s,
                                    info.length_m, pe, headings, info.turn_J, turns_rad, turn_s))

    for prev, cur in zip(states[:-1], states[1:]):
        if layer_mode[cur[0]] != layer_mode[prev[0]]:
            close(run, h_first)
            h_first = np.nan
            a, b, r, c = prev[0], cur[0], cur[1], cur[2]
            ma, mb = energy.modes[int(layer_mode[a])], energy.modes[int(layer_mode[b])]
            sw = next(s for s in energy.switches if s.src == ma.name and s.dst == mb.name)
            vertical = abs(float(z[b, r, c] - z[a, r, c]))
            air = mb if not mb.ground else ma
            vt = vertical / air.speed_mps if ma.ground != mb.ground else 0.0
            events.append((sw.src, sw.dst, float(switch[a, b, r, c]), sw.time_s + vt, vertical))
            run = [cur]
        else:
            run.append(cur)
    close(run, h_first)
    return segments, events

"""Multimodal costmap: terrain + traversability + energy model -> the exact graph the planner solves.

The graph over states (layer, cell) is exposed as two dense arrays so anyone can check it (e.g. against
Dijkstra, see :mod:`m4jax.planning.reference`). A layer is a heading-free mode, or one heading of a mode with
``Mode.headings`` (:mod:`m4jax.planning.lattice`; ``Graph.layer_mode`` and ``Graph.layer_heading`` say which);
without heading modes, layer m is mode m.

* ``move[l, d, r, c]``: joules to go from cell (r, c) to (r + DIRS[d][0], c + DIRS[d][1]) in layer l
  (``inf`` where forbidden: either cell not allowed for the mode, the neighbour off the map, or d not the
  layer's heading (or its opposite, for a mode that reverses));
* ``switch[a, b, r, c]``: joules to turn in place (between two headings 45 deg apart of one mode) or to morph
  from layer a's mode to layer b's at cell (r, c), the morph including the vertical
  take-off climb or landing descent between the ground and the flight altitude (``inf`` where no such
  switch exists or a ground mode is not allowed there; 0 on the diagonal). The vertical part is the aerial
  mode's :meth:`~m4jax.planning.modes.Mode.takeoff_energy_J` / :meth:`~m4jax.planning.modes.Mode.land_energy_J`
  (by default cruise power for the vertical time at cruise speed, plus the climb work going up).

Presets:

* ``"energy"`` (default): physical joules. Ground move = P/v x 3-D length + climb_J_per_m x ascent (+ descent_J_per_m x descent), on the
  terrain surface, allowed where :func:`ground_forbidden` is false: traversability >= threshold, eroded by the
  robot radius (inflation; the map's edge erodes too: a ground footprint must lie on the map). Flight move = the
  same at the flight altitude (max terrain over the footprint disc + clearance), allowed everywhere on the map.
* ``"thesis"``: the thesis's Algorithm 1. cost = 60 + 0.01 h (h above the map's lowest cell, so a height
  offset of the whole map changes nothing) where traversability < 0.5 (tagged fly), else
  1 - traversability; cells above 60 spread their cost over the inflation radius (max filter). Ground moves
  are allowed where the inflated cost < 60 and weigh length x (P_d/v_d) x (1 + cost); flight moves weigh
  length x (P_f/v_f) x cost_fly / 60 with cost_fly = 60 + 0.01 z_fly (z_fly above the lowest cell too), so one flown metre ~ 60 driven metres.
  Plans made with it are still *reported* in physical joules.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import jax_dataclasses as jdc
import numpy as np

from m4jax._filters import disc_max
from m4jax.grid import GridSpec
from m4jax.planning.lattice import Lattice, expand, lattice, turn_terrain
from m4jax.planning.modes import EnergyModel

DIRS: tuple[tuple[int, int], ...] = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
"""The 8 moves as (d_row, d_col): E, NE, N, NW, W, SW, S, SE in world terms (row = +y)."""


@jdc.pytree_dataclass
class Graph:
    """The state graph of one map over L layers, as dense arrays (see the module docstring); a pytree, read by
    field name."""

    move: jax.Array
    """``(L, 8, H, W)`` move energy, J; inf = forbidden."""
    switch: jax.Array
    """``(L, L, H, W)`` turn and morph energy, J; inf = forbidden; 0 on the diagonal."""
    z: jax.Array
    """``(L, H, W)`` height of the robot's path in each layer: terrain for ground modes, flight altitude else."""
    allowed: jax.Array
    """``(L, H, W)`` bool: where each layer may be."""
    layer_mode: jax.Array
    """``(L,)`` int32: the mode (index into ``EnergyModel.modes``) of each layer."""
    layer_heading: jax.Array
    """``(L,)`` int32: the heading of each layer (index into ``DIRS``, yaw ``k * pi / 4``), -1 where heading-free."""
    turn_ground: jax.Array
    """``(M, 2, H, W)`` per mode, the ground its turns in place were priced on: grade and relief share
    (:func:`~m4jax.planning.lattice.turn_terrain` of the mode's height map; 0 for modes without headings). The path
    prices its turns from the same arrays."""


def ground_forbidden(score, threshold, radius_cells: float, *, edge: bool = True) -> jax.Array:
    """``(H, W)`` bool: the cells a ground mode may not enter, the one definition of "forbidden" for the ground.

    A cell is forbidden where a cell with ``score < threshold`` lies within ``radius_cells`` of it (inflation by
    the robot radius) and, with ``edge``, where the map's edge does (cells beyond the map count as bad: nothing is
    known to carry the footprint there).

    Args:
        score: ``(H, W)`` traversability in [0, 1].
        threshold: the energy model's traversability threshold.
        radius_cells: robot radius in cells.
        edge: whether the map's edge inflates like a bad cell (the planner's rule).
    """
    bad = (score < threshold).astype(jnp.float32)
    return disc_max(bad, radius_cells, outside=1.0 if edge else -np.inf) >= 0.5


def shift(x: jax.Array, dr: int, dc: int, fill) -> jax.Array:
    """``out[..., r, c] = x[..., r + dr, c + dc]``, ``fill`` where that falls off the map."""
    h, w = x.shape[-2:]
    pad = [(0, 0)] * (x.ndim - 2) + [(1, 1), (1, 1)]
    xp = jnp.pad(x, pad, constant_values=fill)
    return xp[..., 1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]


@dataclasses.dataclass(frozen=True)
class _Structure:
    """What fixes the shapes and the code path: a static jit argument (hashable, frozen), never a pytree. The
    numbers travel as arrays, so moving an energy slider replans without recompiling."""

    ground: tuple[bool, ...]
    layers: tuple[str | None, ...]
    has_switch: tuple[tuple[bool, ...], ...]
    radius_cells: float
    resolution: float
    preset: str
    lattice: Lattice


def _structure(energy: EnergyModel, resolution: float, preset: str) -> _Structure:
    names = energy.names
    pairs = {(s.src, s.dst) for s in energy.switches}
    return _Structure(
        ground=tuple(m.ground for m in energy.modes),
        layers=tuple(m.traversability for m in energy.modes),
        has_switch=tuple(tuple((a, b) in pairs for b in names) for a in names),
        radius_cells=energy.robot_radius_m / resolution,
        resolution=float(resolution),
        preset=preset,
        lattice=lattice(energy),
    )


def _numbers(energy: EnergyModel) -> dict:
    names = energy.names
    morph = np.zeros((len(names), len(names)), np.float32)
    for s in energy.switches:
        morph[names.index(s.src), names.index(s.dst)] = s.energy_J
    return {
        "per_m": jnp.array([m.power_W / m.speed_mps for m in energy.modes], jnp.float32),
        "climb": jnp.array([m.climb_J_per_m for m in energy.modes], jnp.float32),
        "descent": jnp.array([m.descent_J_per_m for m in energy.modes], jnp.float32),
        "takeoff": jnp.array([[m.takeoff_energy_J(0.0), m.takeoff_energy_J(1.0) - m.takeoff_energy_J(0.0)]
                              for m in energy.modes], jnp.float32),
        "land": jnp.array([[m.land_energy_J(0.0), m.land_energy_J(1.0) - m.land_energy_J(0.0)]
                           for m in energy.modes], jnp.float32),
        "morph": jnp.asarray(morph),
        "turn_J": jnp.array([m.turn_J for m in energy.modes], jnp.float32),
        "turn_J_grade": jnp.array([m.turn_J_per_rad_per_grade * np.pi / 4 for m in energy.modes], jnp.float32),
        "turn_J_rough": jnp.array([m.turn_J_per_rad_rough * np.pi / 4 for m in energy.modes], jnp.float32),
        "reverse_factor": jnp.array([m.reverse_factor for m in energy.modes], jnp.float32),
        "clearance": jnp.float32(energy.clearance_m),
        "threshold": jnp.float32(energy.traversability_threshold),
    }


def _mode_layers(height, trav, st: _Structure, num: dict):
    """Per mode: allowed mask, path height z, and a per-cell weight multiplier (1 for the energy preset)."""
    foot_max = disc_max(height, st.radius_cells)
    rel = height - jnp.min(height)  # the thesis's 0.01 h term reads elevation above the map's lowest cell
    allowed, z, weight = [], [], []
    for ground, layer in zip(st.ground, st.layers):
        if ground:
            score = trav[layer]
            if st.preset == "thesis":
                cost = jnp.where(score < num["threshold"], 60.0 + 0.01 * rel, 1.0 - score)
                high = jnp.where(cost > 60.0, cost, 0.0)
                cost = jnp.maximum(cost, disc_max(high, st.radius_cells))
                ok = cost < 60.0
                weight.append(1.0 + cost)
            else:
                ok = ~ground_forbidden(score, num["threshold"], st.radius_cells)
                weight.append(jnp.ones_like(height))
            allowed.append(ok)
            z.append(height)
        else:
            zf = foot_max + num["clearance"]
            allowed.append(jnp.ones(height.shape, bool))
            z.append(zf)
            weight.append((60.0 + 0.01 * (zf - jnp.min(height))) / 60.0 if st.preset == "thesis" else jnp.ones_like(height))
    return jnp.stack(allowed), jnp.stack(z), jnp.stack(weight)


@partial(jax.jit, static_argnames=("st",))
def _build(height, trav: dict, num: dict, st: _Structure) -> Graph:
    allowed, z, weight = _mode_layers(height, trav, st, num)
    per_m, climb, descent = num["per_m"][:, None, None], num["climb"][:, None, None], num["descent"][:, None, None]
    moves = []
    for dr, dc in DIRS:
        z2 = shift(z, dr, dc, 0.0)
        ok2 = shift(allowed, dr, dc, False)
        w2 = shift(weight, dr, dc, 1.0)
        dz = z2 - z
        length = jnp.sqrt((st.resolution * np.hypot(dr, dc)) ** 2 + dz**2)
        e = per_m * length * 0.5 * (weight + w2) + climb * jnp.maximum(dz, 0.0) + descent * jnp.maximum(-dz, 0.0)
        moves.append(jnp.where(allowed & ok2, e, jnp.inf))
    move = jnp.stack(moves, axis=1)

    n = len(st.ground)
    rows = []
    for a in range(n):
        row = []
        for b in range(n):
            if a == b:
                row.append(jnp.zeros(height.shape, jnp.float32))
                continue
            if not st.has_switch[a][b]:
                row.append(jnp.full(height.shape, jnp.inf, jnp.float32))
                continue
            e = num["morph"][a, b] + jnp.zeros(height.shape, jnp.float32)
            dz = z[b] - z[a]
            if st.ground[a] and not st.ground[b]:  # take off: climb from the ground to flight altitude
                e = e + num["takeoff"][b, 0] + num["takeoff"][b, 1] * jnp.maximum(dz, 0.0)
            elif st.ground[b] and not st.ground[a]:  # land: descend from flight altitude to the ground
                e = e + num["land"][a, 0] + num["land"][a, 1] * jnp.maximum(-dz, 0.0)
            row.append(jnp.where(allowed[a] & allowed[b], e, jnp.inf))
        rows.append(jnp.stack(row))
    switch = jnp.stack(rows)
    lat = st.lattice
    flat = jnp.zeros((2, *z.shape[1:]), jnp.float32)
    ground = jnp.stack([jnp.stack(turn_terrain(z[g], st.resolution))  # turns in place: modes with heading layers
                        if any(lat.layer_heading[a] >= 0 for a in lat.layers_of(g)) else flat
                        for g in range(len(st.ground))])
    turn = num["turn_J"][:, None, None] + num["turn_J_grade"][:, None, None] * ground[:, 0] \
        + num["turn_J_rough"][:, None, None] * ground[:, 1]
    move, switch = expand(move, switch, allowed, lat, turn, num["reverse_factor"])
    lm = np.asarray(lat.layer_mode)
    return Graph(move=move, switch=switch, z=z[lm], allowed=allowed[lm], layer_mode=jnp.asarray(lm, jnp.int32),
                 layer_heading=jnp.asarray(lat.layer_heading, jnp.int32), turn_ground=ground)


def build_graph(
    height,
    grid: GridSpec,
    energy: EnergyModel,
    traversability: dict,
    preset: str = "energy",
) -> Graph:
    """Build the exact (layer, cell) graph for ``height`` on ``grid`` (layers: :mod:`m4jax.planning.lattice`).

    Args:
        height: ``(H, W)`` finite terrain heights, metres.
        grid: the grid the layers live on.
        energy: modes, switches and robot geometry.
        traversability: layer name -> ``(H, W)`` score in [0, 1], one for every ground mode's layer.
        preset: ``"energy"`` (physical joules) or ``"thesis"`` (Algorithm 1 weights).
    """
    if preset not in ("energy", "thesis"):
        raise ValueError(f"unknown costmap preset {preset!r}; use 'energy' or 'thesis'")
    h = jnp.asarray(grid.check_layer(height, "height"))
    needed = {m.traversability for m in energy.modes if m.ground}
    missing = needed - set(traversability)
    if missing:
        raise ValueError(f"traversability layers {sorted(missing, key=str)} are needed by the energy model's ground modes")
    trav = {k: jnp.asarray(grid.check_layer(traversability[k], f"traversability[{k!r}]")) for k in needed}
    return _build(h, trav, _numbers(energy), _structure(energy, grid.resolution, preset))

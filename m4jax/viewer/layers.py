"""The layers the terrain mesh can be coloured by, computed from a map, traversability scores and a plan.

Names: ``elevation`` (m), ``variance`` (m^2; zero for a ground-truth map), ``traversability/<mode>``
(score in [0, 1] per ground mode), ``cost/<mode>`` (J per metre to leave a cell in that mode: the cheapest
of its 8 move costs divided by the step length; inf = forbidden), ``value/<mode>`` (J still to spend from a
cell in that mode to the goal; inf = the goal cannot be reached).
"""

from __future__ import annotations

import numpy as np

from m4jax.grid import GridSpec

DIRS = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))
"""(d_row, d_col) order of axis 1 of the planner's ``(M, 8, H, W)`` move costs (:data:`m4jax.planning.DIRS`)."""


def move_costs(graph) -> np.ndarray:
    """The ``(M, 8, H, W)`` move costs from a plan's ``graph`` (a tuple ``(move, switch)`` or an object with
    a ``move`` attribute)."""
    move = getattr(graph, "move", None)
    if move is None:
        move = graph[0]
    move = np.asarray(move)
    if move.ndim != 4 or move.shape[1] != 8:
        raise ValueError(f"plan graph move costs must be (M, 8, H, W), got {move.shape}")
    return move


def cost_per_metre(move: np.ndarray, resolution: float) -> np.ndarray:
    """``(M, H, W)``: the cheapest edge out of each cell, in J per metre (inf where every edge is forbidden)."""
    step = np.array([resolution * np.hypot(dr, dc) for dr, dc in DIRS])
    return np.min(move / step[None, :, None, None], axis=1)


def map_layers(height: np.ndarray, grid: GridSpec, variance: np.ndarray | None = None,
               traversability: dict[str, np.ndarray] | None = None, valid: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Layers that need no plan. ``traversability`` maps a mode-layer name to its ``(H, W)`` scores;
    ``variance`` may be NaN where the map has no observation (drawn grey); ``valid`` adds an
    ``observed`` 0/1 layer."""
    out = {"elevation": grid.check_layer(height, "height")}
    if variance is None:
        out["variance"] = np.zeros(grid.shape, np.float32)
    else:
        if np.shape(variance) != grid.shape:
            raise ValueError(f"variance has shape {np.shape(variance)}, expected {grid.shape} (rows=y, cols=x) for this grid")
        out["variance"] = np.asarray(variance, np.float32)
    if valid is not None:
        out["observed"] = grid.check_layer(np.asarray(valid, np.float32), "valid")
    for name, score in (traversability or {}).items():
        out[f"traversability/{name}"] = grid.check_layer(score, f"traversability[{name!r}]")
    return out


def plan_layers(plan, mode_names, grid: GridSpec) -> dict[str, np.ndarray]:
    """``cost/<mode>`` and ``value/<mode>`` ``(H, W)`` layers from a planner ``Plan`` (its ``graph`` and its
    ``(M, H, W)`` ``value``); layers the plan does not carry are left out."""
    out: dict[str, np.ndarray] = {}
    graph = getattr(plan, "graph", None)
    if graph is not None:
        cost = cost_per_metre(move_costs(graph), grid.resolution)
        layer_mode = getattr(graph, "layer_mode", None)
        if layer_mode is not None and len(np.asarray(layer_mode)) != len(mode_names):  # heading layers: per mode
            lm = np.asarray(layer_mode)
            cost = np.stack([cost[lm == i].min(axis=0) for i in range(len(mode_names))])
        for i, m in enumerate(mode_names):
            out[f"cost/{m}"] = cost[i].astype(np.float32)
    value = getattr(plan, "value", None)
    if value is not None:
        value = np.asarray(value)
        if value.shape != (len(mode_names), *grid.shape):
            raise ValueError(f"plan.value has shape {value.shape}, expected {(len(mode_names), *grid.shape)}")
        for i, m in enumerate(mode_names):
            out[f"value/{m}"] = value[i].astype(np.float32)
    return out

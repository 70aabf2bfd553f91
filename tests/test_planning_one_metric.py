"""One metric from plan to meter: the energy a plan reports is the cost of the graph it solved.

On rough maps (a generated bumps-and-steps map and a crop of a real USGS DEM) the plan's energy, its segments'
and switches' energies, and an independent numpy sum of the graph's move/switch edges along the extracted states
all agree with ``graph_cost_J`` (before, ``path.py`` priced segments by bilinear sampling at quarter cells:
142 J reported for a 120 J graph path on a 688 x 806 DEM)."""

from __future__ import annotations

import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.planning import drone_plan, plan, thesis_modes
from m4jax.planning.costmap import DIRS, ground_forbidden
from m4jax.terrain import generate
from m4jax.traversability.classical import classical_traversability


def _bumps():
    h = generate(3, (60, 80), 0.1, holes=False, rails=False, bars=False, walls=2, bumps=6, steps=2)
    return h, GridSpec(0.1, h.shape)


def _dem():
    """Jacksboro fault DEM (USGS, shipped with matplotlib): a 40 x 48 crop, 2x nearest-upsampled to 0.05 m cells,
    relief scaled to 1 m: terraced, rough ground at the robot's scale."""
    from matplotlib import cbook

    with cbook.get_sample_data("jacksboro_fault_dem.npz") as d:
        e = np.asarray(d["elevation"], np.float64)[150:190, 200:248]
    e = (e - e.min()) * (1.0 / max(np.ptp(e), 1.0))
    h = np.kron(e, np.ones((2, 2))).astype(np.float32)
    return h, GridSpec(0.05, h.shape)


def _ends(h, grid, trav):
    """Start and goal: the allowed ground cells nearest to 12 % and 88 % of the way across the map."""
    ok = ~np.asarray(ground_forbidden(trav, 0.5, 0.35 / grid.resolution))
    cand = np.argwhere(ok)
    out = []
    for fx in (0.12, 0.88):
        target = np.array([0.5 * grid.shape[0], fx * grid.shape[1]])
        out.append(tuple(grid.cell_to_world(cand[np.argmin(((cand - target) ** 2).sum(1))])))
    return out


def _edge_sum(p) -> float:
    """Independent reference: numpy sum of the graph's edges along the plan's states."""
    move, switch = np.asarray(p.graph.move), np.asarray(p.graph.switch)
    total = 0.0
    for (m0, r0, c0), (m1, r1, c1) in zip(p.states[:-1], p.states[1:]):
        if m0 != m1:
            assert (r0, c0) == (r1, c1)
            total += float(switch[m0, m1, r0, c0])
        else:
            total += float(move[m0, DIRS.index((r1 - r0, c1 - c0)), r0, c0])
    return total


@pytest.mark.parametrize("name", ["bumps", "dem"])
def test_plan_energy_is_the_graph_cost_on_rough_maps(name):
    h, grid = _bumps() if name == "bumps" else _dem()
    assert np.ptp(h) > 0.2
    trav = np.asarray(classical_traversability(h, grid.resolution))
    start, goal = _ends(h, grid, trav)
    p = plan(h, grid, start, goal, energy=thesis_modes(), traversability=trav)
    assert p.reachable and len(p.states) > 10
    parts = sum(s.energy_J for s in p.segments) + sum(e[2] for e in p.events)
    assert p.energy_J == pytest.approx(p.graph_cost_J, rel=1e-9)
    assert parts == pytest.approx(p.energy_J, rel=1e-9)
    assert _edge_sum(p) == pytest.approx(p.graph_cost_J, rel=1e-9)
    # the solver's value at the start is the same optimum (float32 value array)
    m0, r0, c0 = p.states[0]
    assert float(p.value[m0, r0, c0]) == pytest.approx(p.graph_cost_J, rel=1e-5)
    # the pruned polyline's own energy is reported beside it, and is a different number on rough ground
    assert np.isfinite(p.path_energy_J) and p.path_energy_J != p.energy_J


def test_drone_plan_energy_is_the_graph_cost_plus_take_off_and_landing():
    h, grid = _dem()
    sx, sy = grid.size
    d = drone_plan(h, grid, (0.12 * sx, 0.5 * sy), (0.88 * sx, 0.5 * sy), energy=thesis_modes())
    assert d.energy_J == pytest.approx(d.graph_cost_J, rel=1e-9)
    e = thesis_modes().modes[1]
    z = np.asarray(d.graph.z)[0]
    (_, r0, c0), (_, r1, c1) = d.states[0], d.states[-1]
    up, down = z[r0, c0] - h[r0, c0], z[r1, c1] - h[r1, c1]
    assert d.energy_J == pytest.approx(_edge_sum(d) + (60.0 + e.climb_J_per_m) * up + 60.0 * down, rel=1e-6)

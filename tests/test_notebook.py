"""notebooks/quickstart.ipynb runs top to bottom in a fresh kernel and its outputs mean what they say.

The notebook is executed with nbclient in a ``python3`` kernel (jupyter_client starts it with this test's own
interpreter, so the current venv). One extra cell, appended in memory only, reads the kernel's variables back
as JSON; the numbers are then checked against independent references (scipy's Dijkstra on the plan's own
graph, the ground truth under the map, the start/goal cells) and against what the notebook printed.
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "quickstart.ipynb"

PROBE = r'''
import json as _json
from m4jax.planning.reference import dijkstra_value as _dijkstra

def _plan_facts(p):
    return {"reachable": bool(p.reachable), "energy_J": float(p.energy_J), "time_s": float(p.time_s),
            "length_m": float(p.length_m), "switches": int(p.mode_switches), "graph_cost_J": float(p.graph_cost_J),
            "modes": sorted({s.mode for s in p.segments}), "first": p.waypoints[0].tolist(),
            "last": p.waypoints[-1].tolist(), "start_rc": list(p.start_rc), "goal_rc": list(p.goal_rc)}

# Independent check of the M4 plan: scipy's Dijkstra on the very graph the planner solved.
_ground = np.array([energy.modes[g].ground for g in np.asarray(m4.graph.layer_mode)])  # per layer (headings)
_ref = _dijkstra(np.asarray(m4.graph.move), np.asarray(m4.graph.switch), m4.goal_rc, list(np.flatnonzero(_ground)))
_r, _c = m4.start_rc
_allowed = np.asarray(m4.graph.allowed)[:, _r, _c] & _ground
_ref_start = float(np.min(np.where(_allowed, _ref[:, _r, _c], np.inf)))
print("PROBE" + _json.dumps({
    "m4": _plan_facts(m4), "drone": _plan_facts(drone), "m4_truth": _plan_facts(m4_truth),
    "drone_truth": _plan_facts(drone_truth), "dijkstra_start_J": _ref_start,
    "start_rc": [int(v) for v in grid.world_to_cell(terrain.start)], "goal_rc": [int(v) for v in grid.world_to_cell(terrain.goal)],
    "map_rmse_m": float(metrics["rmse_m"]), "coverage": float(metrics["coverage_of_terrain"]),
    "height_finite": bool(np.isfinite(height).all()), "height_shape": list(height.shape),
    "n_labels": int(len(labels.label)), "pos_rate": float(labels.label.mean()),
    "val_auc": float(result["metrics"]["val_auc"]), "val_n": int(result["metrics"]["val_n"]),
    "steps": int(result["steps"]), "learned_range": [float(learned.min()), float(learned.max())],
    "net_plans": {k: _plan_facts(v) for k, v in plans.items()},
    "shipped": shipped is not None, "energy_table_keys": sorted(energy_table),
}))
'''


def _images(nb) -> list[bytes]:
    out = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            if o.get("output_type") in ("display_data", "execute_result") and "image/png" in o.get("data", {}):
                out.append(base64.b64decode(o["data"]["image/png"]))
    return out


def _stdout(nb) -> str:
    return "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", [])
                   if o.get("output_type") == "stream" and o.get("name") == "stdout")


def _errors(nb) -> list[str]:
    return [f"{o['ename']}: {o['evalue']}" for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for cell in nb.cells:  # run from a clean slate: the committed outputs must not leak into the checks
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    nb.cells.append(nbformat.v4.new_code_cell(PROBE))
    run_dir = tmp_path_factory.mktemp("notebook")
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(run_dir)}})
    client.execute()
    probe_out = _stdout(nb).split("PROBE", 1)
    assert len(probe_out) == 2, "the probe cell printed nothing"
    facts = json.loads(probe_out[1].strip().splitlines()[0])
    return nb, facts


def test_committed_notebook_is_executed_with_figures():
    """Readers on GitHub see the figures: the committed file keeps its outputs, and they hold no errors."""
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.execution_count is not None for c in code), "commit the notebook executed"
    assert not _errors(nb)
    assert len(_images(nb)) >= 8
    assert "drone / M4 energy" in _stdout(nb)


@pytest.mark.slow
def test_notebook_runs_and_plans_beat_the_drone(executed):
    nb, f = executed
    assert not _errors(nb)
    # Figures: terrain, map, traversability, costmap, 2-D paths, 3-D paths, patches, training curve, net plans.
    images = _images(nb)
    assert len(images) >= 9
    assert all(im.startswith(b"\x89PNG") and len(im) > 10_000 for im in images)

    for key in ("m4", "drone", "m4_truth", "drone_truth"):
        assert f[key]["reachable"], key
    # The energy table's claim, on the map and on the truth.
    assert f["m4"]["energy_J"] < f["drone"]["energy_J"]
    assert f["m4_truth"]["energy_J"] < f["drone_truth"]["energy_J"]
    # Step case: the riser cannot be driven, so the M4 flies over it (and back down) and drives the rest.
    assert f["m4"]["modes"] == ["drive", "fly"] and f["m4"]["switches"] >= 2
    assert f["drone"]["modes"] == ["fly"] and f["drone"]["switches"] == 0
    # The plan is the exact optimum of its graph: scipy's Dijkstra from the same start state agrees.
    assert f["m4"]["graph_cost_J"] == pytest.approx(f["dijkstra_start_J"], rel=1e-4)
    # The pruned path is re-evaluated on bilinear ground heights, so its energy is the graph optimum to within
    # a fraction of a percent (Plan's docstring says <=; on this map it comes out ~0.02-0.04 % above).
    assert f["m4"]["energy_J"] == pytest.approx(f["m4"]["graph_cost_J"], rel=2e-3)
    # Paths run from the task's start to its goal cell.
    assert f["m4"]["start_rc"] == f["start_rc"] and f["m4"]["goal_rc"] == f["goal_rc"]
    res = 0.1
    for key in ("m4", "drone"):
        assert np.hypot(*(np.subtract(f[key]["first"][:2], (2.0, 6.0)))) <= res
        assert np.hypot(*(np.subtract(f[key]["last"][:2], (22.0, 6.0)))) <= res
    # The simulated camera map is close to the truth where it observed it.
    assert f["map_rmse_m"] < 0.05 and f["coverage"] > 0.5
    assert f["height_finite"] and f["height_shape"] == [120, 240]

    # The printed energy table carries the same numbers as the plans.
    text = _stdout(nb)
    for robot, key in (("M4", "m4"), ("drone", "drone")):
        row = re.search(rf"^{robot}\s+mapped\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+(\d+)", text, re.M)
        assert row, f"no {robot} row in the energy table"
        assert float(row.group(1)) == pytest.approx(f[key]["energy_J"], abs=0.06)
        assert float(row.group(2)) == pytest.approx(f[key]["time_s"], abs=0.006)
        assert int(row.group(4)) == f[key]["switches"]
    assert f["energy_table_keys"] == ["M4/mapped", "M4/truth", "drone/mapped", "drone/truth"]


@pytest.mark.slow
def test_notebook_trains_a_net_better_than_chance(executed):
    _, f = executed
    assert f["n_labels"] >= 1000 and 0.5 < f["pos_rate"] < 1.0  # real rollouts: both classes present
    assert f["steps"] > 0 and f["val_n"] > 50
    assert f["val_auc"] > 0.75  # held-out terrains; 0.5 is chance
    lo, hi = f["learned_range"]
    assert 0.0 <= lo < 0.5 < hi <= 1.0  # the map has cells the net forbids and cells it allows
    for name, p in f["net_plans"].items():
        assert p["reachable"], name
        assert p["energy_J"] < f["drone"]["energy_J"], name

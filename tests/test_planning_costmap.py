"""The ground modes' allowed mask: traversable under the whole robot footprint, which must lie on the map."""

import numpy as np

from m4jax._filters import disc_offsets
from m4jax.grid import GridSpec
from m4jax.planning import build_graph, thesis_modes


def test_ground_allowed_is_the_footprint_erosion_of_traversable_cells_and_the_map():
    rng = np.random.default_rng(3)
    h, w, res = 20, 26, 0.1
    trav = (rng.random((h, w)) > 0.02).astype(np.float32)  # a few untraversable cells
    energy = thesis_modes(robot_radius_m=0.25)  # 2.5 cells: a disc of radius 2 cells and a bit
    graph = build_graph(np.zeros((h, w), np.float32), GridSpec(res, (h, w)), energy, {"drive": trav})
    offs = disc_offsets(0.25 / res)
    want = np.zeros((h, w), bool)
    for r in range(h):
        for c in range(w):
            want[r, c] = all(0 <= r + dr < h and 0 <= c + dc < w and trav[r + dr, c + dc] >= 0.5 for dr, dc in offs)
    ground = energy.names.index("drive")
    np.testing.assert_array_equal(np.asarray(graph.allowed[ground]), want)
    assert not want[:2].any() and not want[:, -2:].any() and want.sum() > 0.25 * h * w
    fly = energy.names.index("fly")
    assert np.asarray(graph.allowed[fly]).all()  # flight stays allowed up to the edge

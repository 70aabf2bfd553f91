"""Scene contents without a server or browser: mesh, layer colours, path segments per mode, click rays."""

import matplotlib
import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.viewer import scene as sc
from m4jax.viewer.layers import DIRS, cost_per_metre, map_layers, plan_layers


def _terrain(seed=0, shape=(23, 31), res=0.2, origin=(-1.0, 2.0)):
    rng = np.random.default_rng(seed)
    grid = GridSpec(res, shape, origin)
    x, y = grid.cell_centers()
    h = 0.4 * np.sin(x) * np.cos(0.7 * y) + 0.05 * rng.standard_normal(shape) + (x > 1.5) * 0.6
    return h.astype(np.float32), grid


def test_terrain_mesh_vertices_and_faces_match_brute_force():
    h, grid = _terrain()
    verts, faces = sc.terrain_mesh(h, grid)
    H, W = grid.shape
    expect = [(grid.origin[0] + (c + 0.5) * grid.resolution, grid.origin[1] + (r + 0.5) * grid.resolution, h[r, c])
              for r in range(H) for c in range(W)]
    np.testing.assert_allclose(verts, np.array(expect), atol=1e-6)
    assert faces.shape == (2 * (H - 1) * (W - 1), 3) and faces.max() == H * W - 1
    # Every triangle winds counter-clockwise seen from above: the normal's z is positive on any height map.
    v = verts.astype(np.float64)
    n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    assert (n[:, 2] > 0).all()
    # The triangles tile the rectangle spanned by the cell centres exactly once.
    area_xy = 0.5 * n[:, 2].sum()
    np.testing.assert_allclose(area_xy, ((W - 1) * grid.resolution) * ((H - 1) * grid.resolution), rtol=1e-6)


def test_terrain_mesh_stride_samples_every_kth_cell():
    h, grid = _terrain(shape=(40, 50))
    verts, faces = sc.terrain_mesh(h, grid, stride=3)
    rows, cols = np.arange(0, 40, 3), np.arange(0, 50, 3)
    np.testing.assert_allclose(verts[:, 2].reshape(len(rows), len(cols)), h[np.ix_(rows, cols)])
    assert sc.mesh_stride((1000, 1000), max_vertices=400_000) == 2
    assert sc.mesh_stride((100, 100)) == 1


def test_terrain_mesh_rejects_bad_shapes():
    grid = GridSpec(0.1, (4, 5))
    with pytest.raises(ValueError, match="shape"):
        sc.terrain_mesh(np.zeros((5, 4)), grid)
    with pytest.raises(ValueError, match="non-finite"):
        sc.terrain_mesh(np.full((4, 5), np.nan), grid)


def test_layer_colors_match_matplotlib_and_mark_forbidden_cells():
    rng = np.random.default_rng(1)
    values = rng.uniform(-2.0, 5.0, (30, 40))
    values[3, 4] = np.inf
    values[10, :5] = np.nan
    out = sc.layer_colors(values, "cost/drive")
    finite = values[np.isfinite(values)]
    lo, hi = np.percentile(finite, [1, 99])
    assert out.vmin == pytest.approx(lo) and out.vmax == pytest.approx(hi) and out.forbidden == 6
    norm = matplotlib.colors.Normalize(lo, hi, clip=True)
    ref = (matplotlib.colormaps["inferno"](norm(np.where(np.isfinite(values), values, lo)))[..., :3] * 255 + 0.5).astype(np.uint8)
    ok = np.isfinite(values)
    assert np.abs(out.rgb[ok].astype(int) - ref[ok].astype(int)).max() <= 1
    assert (out.rgb[~ok] == sc.FORBIDDEN_RGB).all()
    # Traversability always spans [0, 1] with red (0) to green (1).
    t = sc.layer_colors(np.array([[0.0, 1.0]]), "traversability/drive")
    assert (t.vmin, t.vmax) == (0.0, 1.0)
    assert t.rgb[0, 0, 0] > t.rgb[0, 0, 1] and t.rgb[0, 1, 1] > t.rgb[0, 1, 0]


def _standin_plan():
    """A stand-in plan from a numpy array: drive 3 cells, lift in place, fly 4, land in place, drive 2."""
    wps = np.array([[0, 0, 0], [1, 0, 0], [2, 0.5, 0], [2, 0.5, 1.5], [3, 1, 1.5], [4, 1, 1.5], [5, 2, 1.5],
                    [5, 2, 0.2], [6, 2, 0.2]], float)
    modes = ["drive"] * 3 + ["fly"] * 4 + ["drive"] * 2
    return wps, modes


def test_path_segments_per_mode_match_the_polyline():
    wps, modes = _standin_plan()
    segs = sc.segments_from_waypoints(wps, modes)
    assert [(m, len(w)) for m, w in segs] == [("drive", 3), ("fly", 4), ("drive", 2)]
    per_mode, conn = sc.path_segments(segs, lift_m=0.1)
    assert set(per_mode) == {"drive", "fly"}
    assert per_mode["drive"].shape == (3, 2, 3) and per_mode["fly"].shape == (3, 2, 3)
    # Brute force: the length drawn in each mode equals the length of that mode's consecutive waypoint pairs.
    for mode in ("drive", "fly"):
        ref = sum(np.linalg.norm(wps[i + 1] - wps[i]) for i in range(len(wps) - 1) if modes[i] == modes[i + 1] == mode)
        drawn = np.linalg.norm(per_mode[mode][:, 1] - per_mode[mode][:, 0], axis=-1).sum()
        assert drawn == pytest.approx(ref, rel=1e-6)
    np.testing.assert_allclose(per_mode["fly"][0, 0], wps[3] + [0, 0, 0.1], atol=1e-6)
    # The two in-place morphs become vertical connectors, from each segment's end to the next one's start.
    np.testing.assert_allclose(conn, np.stack([[wps[2], wps[3]], [wps[6], wps[7]]]) + [0, 0, 0.1], atol=1e-6)
    pts, kinds = sc.switch_markers(segs, lift_m=0.0)
    np.testing.assert_allclose(pts, wps[[3, 7]], atol=1e-6)
    assert kinds == [("drive", "fly"), ("fly", "drive")]


def test_path_segments_accept_segment_objects_and_empty_plans():
    class Seg:
        def __init__(self, mode, waypoints):
            self.mode, self.waypoints, self.energy_J = mode, waypoints, 1.0

    wps, modes = _standin_plan()
    objs = [Seg(m, w) for m, w in sc.segments_from_waypoints(wps, modes)]
    a, _ = sc.path_segments(objs)
    b, _ = sc.path_segments(sc.segments_from_waypoints(wps, modes))
    assert all(np.array_equal(a[m], b[m]) for m in b)
    empty, conn = sc.path_segments([])
    assert empty == {} and conn.shape == (0, 2, 3)
    with pytest.raises(ValueError, match="one mode per waypoint"):
        sc.segments_from_waypoints(wps, modes[:-1])


def _moller_trumbore(origin, direction, tris):
    """Nearest hit of one ray against every triangle (brute force reference), or None."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return None if not hit.any() else origin + t[hit].min() * direction


def test_ray_heightmap_agrees_with_brute_force_ray_triangle():
    h, grid = _terrain(seed=3)
    verts, faces = sc.terrain_mesh(h, grid)
    tris = verts.astype(np.float64)[faces]
    rng = np.random.default_rng(4)
    (cx, cy), n = grid.center, 60
    origins = np.stack([cx + rng.uniform(-4, 4, n), cy + rng.uniform(-4, 4, n), np.full(n, 6.0)], 1)
    targets = np.stack([cx + rng.uniform(-4.0, 4.0, n), cy + rng.uniform(-3.0, 3.0, n), np.zeros(n)], 1)
    dirs = targets - origins
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    hits = misses = 0
    for i in range(n):
        ref = _moller_trumbore(origins[i], dirs[i], tris)
        got = sc.ray_heightmap(origins[i], dirs[i], h, grid)
        if ref is None:
            assert got is None
            misses += 1
            continue
        assert got is not None
        np.testing.assert_allclose(got, ref, atol=1e-4)
        hits += 1
    assert hits > 25 and misses > 3  # both cases exercised


def test_ray_heightmap_misses_off_map_and_upward_rays():
    h, grid = _terrain()
    assert sc.ray_heightmap((0, 0, 5), (0, 0, 1), h, grid) is None  # looking up
    assert sc.ray_heightmap((100, 100, 5), (0, 0, -1), h, grid) is None  # beside the map
    assert sc.ray_heightmap((0, 0, 5), (0, 0, 0), h, grid) is None  # degenerate
    x, y = grid.cell_to_world(np.array([5, 7]))
    hit = sc.ray_heightmap((x, y, 10), (0, 0, -1), h, grid)  # straight down onto a cell centre
    np.testing.assert_allclose(hit, (x, y, h[5, 7]), atol=1e-6)


def test_cost_per_metre_matches_loop_and_plan_layers_carry_value():
    rng = np.random.default_rng(5)
    move = rng.uniform(0.1, 3.0, (2, 8, 6, 7))
    move[1, :, 2, 3] = np.inf
    res = 0.1
    got = cost_per_metre(move, res)
    for m in range(2):
        for r in range(6):
            for c in range(7):
                ref = min(move[m, d, r, c] / (res * np.hypot(*DIRS[d])) for d in range(8))
                assert got[m, r, c] == pytest.approx(ref)
    assert np.isinf(got[1, 2, 3])

    class FakePlan:
        graph = (move, None)
        value = rng.uniform(0, 10, (2, 6, 7))

    grid = GridSpec(res, (6, 7))
    layers = plan_layers(FakePlan, ("drive", "fly"), grid)
    assert set(layers) == {"cost/drive", "cost/fly", "value/drive", "value/fly"}
    np.testing.assert_array_equal(layers["value/fly"], FakePlan.value[1].astype(np.float32))
    base = map_layers(np.zeros((6, 7)), grid, traversability={"drive": np.ones((6, 7))})
    assert list(base) == ["elevation", "variance", "traversability/drive"] and not base["variance"].any()
    with pytest.raises(ValueError, match="variance has shape"):
        map_layers(np.zeros((6, 7)), grid, variance=np.zeros((7, 6)))

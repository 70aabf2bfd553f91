"""Resolution-aware inference: the shipped 0.05 m net on 0.1 m and 0.04 m maps, against the net at its own
resolution (numpy builds the fine map and pools the scores)."""

import numpy as np
import pytest

from m4jax.terrain.generate import generate
from m4jax.traversability import classical_traversability, default_model, predict
from m4jax.traversability.metrics import roc_auc
from m4jax.traversability.resample import lattice

NET = default_model("drive")
FWD = dict(headings="forward")  # the resampling is the same for every heading; one heading compiles fastest
pytestmark = pytest.mark.skipif(NET is None, reason="no shipped drive net")


def _interp_rows_cols(coarse: np.ndarray, res: float, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Bilinear between cell centres, clamped at the edges (np.interp along x, then along y)."""
    cx = (np.arange(coarse.shape[1]) + 0.5) * res
    cy = (np.arange(coarse.shape[0]) + 0.5) * res
    along_x = np.stack([np.interp(xs, cx, row) for row in coarse])  # (H, W')
    return np.stack([np.interp(ys, cy, col) for col in along_x.T], axis=1)  # (H', W')


def _blocky(seed: int, shape) -> np.ndarray:
    """Steps, a ramp and noise: a terrain with hazards at many scales."""
    rng = np.random.default_rng(seed)
    h = np.zeros(shape)
    h[:, shape[1] // 2:] += 0.18  # a step
    h[shape[0] // 3:, :] += np.linspace(0, 0.6, shape[1])[None]  # a ramp
    return (h + rng.normal(0, 0.02, shape)).astype(np.float32)


def test_coarse_map_equals_native_net_pooled():
    """On a 0.1 m map, the score equals the net run at 0.05 m on the bilinear surface of that map, min-pooled
    over each 2x2 block: the two resolutions see the same surface, so they must agree to float precision."""
    coarse = _blocky(0, (40, 40))
    fine = _interp_rows_cols(coarse, 0.1, (np.arange(80) + 0.5) * 0.05, (np.arange(80) + 0.5) * 0.05)
    native = np.asarray(predict(NET, fine.astype(np.float32), 0.05, **FWD))
    ref = native.reshape(40, 2, 40, 2).min(axis=(1, 3))
    got = np.asarray(predict(NET, coarse, 0.1, **FWD))
    np.testing.assert_allclose(got, ref, atol=2e-5)
    assert ref.min() < 0.5 < ref.max()  # the test sees hazards and free ground


def test_finer_map_takes_the_containing_net_cell():
    """On a 0.04 m map (finer than the net): net cells sample the map's surface at their centres; a map cell takes
    the min over the net cells whose centres it holds, else the net cell containing its centre (numpy loops)."""
    h = _blocky(1, (50, 49))
    lat = lattice(h.shape, 0.04, 0.05)
    assert lat.net_shape == (40, 40)  # ceil(49 * 0.8) = 40: the last net cell hangs over the map's edge
    fine = _interp_rows_cols(h, 0.04, (np.arange(40) + 0.5) * 0.05, (np.arange(40) + 0.5) * 0.05)
    native = np.asarray(predict(NET, fine.astype(np.float32), 0.05, **FWD))
    ref = np.empty(h.shape)
    for r in range(h.shape[0]):
        for c in range(h.shape[1]):
            rows = [j for j in range(40) if r * 0.04 <= (j + 0.5) * 0.05 < (r + 1) * 0.04]
            cols = [j for j in range(40) if c * 0.04 <= (j + 0.5) * 0.05 < (c + 1) * 0.04]
            rows = rows or [min(int((r + 0.5) * 0.04 / 0.05), 39)]
            cols = cols or [min(int((c + 0.5) * 0.04 / 0.05), 39)]
            ref[r, c] = native[np.ix_(rows, cols)].min()
    np.testing.assert_allclose(np.asarray(predict(NET, h, 0.04, **FWD)), ref, atol=2e-5)


def test_unknown_cells_and_their_neighbourhood():
    """Unknown cells score ``invalid_value``; known cells farther than the net's receptive field from any unknown
    cell score as on the complete map."""
    h = _blocky(2, (40, 40))
    valid = np.ones(h.shape, bool)
    valid[8:12, 3:7] = False
    full = np.asarray(predict(NET, h, 0.1, **FWD))
    holed = np.asarray(predict(NET, np.where(valid, h, np.nan), 0.1, valid, invalid_value=-1.0, **FWD))
    assert (holed[~valid] == -1.0).all()
    far = np.ones(h.shape, bool)
    far[8 - 3:12 + 3, 3 - 3:7 + 3] = False  # 3 coarse cells = 6 net cells > the net's 3-cell radius
    np.testing.assert_allclose(holed[far], full[far], atol=2e-5)


def test_generated_terrain_agrees_with_native_net_better_than_classical():
    """Four generated 4 m terrains at 0.025 m (dense steps and rails), box-averaged to 0.05 m and 0.1 m maps: the
    resolution-aware net on the 0.1 m maps ranks cells like the native net on the 0.05 m maps (2x2 min, threshold
    0.5) with AUC >= 0.96 and agrees on >= 93 % of cells (measured: 0.977, 95.5 %); the classical score on the
    same 0.1 m maps does worse on both (0.938, 80.6 %)."""
    labels, nets, classical = [], [], []
    for seed in range(3, 7):
        fine = generate(seed, (160, 160), 0.025, density={"steps": 8.0, "rails": 8.0, "bumps": 12.0}, walls=False)
        h05 = fine.reshape(80, 2, 80, 2).mean(axis=(1, 3))
        h10 = fine.reshape(40, 4, 40, 4).mean(axis=(1, 3))
        labels.append(np.asarray(predict(NET, h05, 0.05, **FWD)).reshape(40, 2, 40, 2).min(axis=(1, 3)) >= 0.5)
        nets.append(np.asarray(predict(NET, h10, 0.1, **FWD)))
        classical.append(np.asarray(classical_traversability(h10, 0.1)))
    lab, net, cls = (np.concatenate([a.ravel() for a in x]) for x in (labels, nets, classical))
    assert 0.05 < lab.mean() < 0.98
    auc_net, auc_cls = roc_auc(net, lab), roc_auc(cls, lab)
    agree_net, agree_cls = ((net >= 0.5) == lab).mean(), ((cls >= 0.5) == lab).mean()
    assert auc_net >= 0.96 and agree_net >= 0.93
    assert auc_net > auc_cls and agree_net > agree_cls

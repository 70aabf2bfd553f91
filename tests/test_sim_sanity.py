"""Sanity labels with the identical recipe on C MuJoCo: flat and a gentle slope pass, a 0.5 m wall does not."""

import numpy as np
import pytest

from m4jax.sim import LabelConfig, reference_labels, scenes
from m4jax.sim.labels import validity


@pytest.mark.parametrize("mode", ["drive", "crouch"])
def test_sanity_labels(mode):
    cfg = LabelConfig(mode=mode)
    crops = np.stack([scenes.flat(), scenes.slope(deg=8.0), scenes.slope(deg=8.0, yaw_deg=90.0),
                      scenes.wall(height_m=0.5), scenes.step(height_m=0.3)])
    r = reference_labels(cfg, crops)
    np.testing.assert_array_equal(r.label, [1, 1, 1, 0, 0])
    assert np.all(validity(cfg, r.advance_m, r.tail_m, r.energy_J))
    v = cfg.ground_mode.speed_mps * cfg.window_s
    assert 0.85 * v < r.advance_m[0] <= 1.05 * v  # flat: close to the commanded advance
    assert r.advance_m[1] < r.advance_m[0]  # uphill is slower
    assert r.advance_m[3] < 0.1  # the wall stops it
    assert r.energy_J[3] > 2 * r.energy_J[0]  # pushing against the wall costs more than rolling


def test_recipe_thresholds():
    cfg = LabelConfig()
    assert cfg.n_steps == 150 and cfg.n_settle == 50 and cfg.n_stuck == 120
    assert cfg.advance_threshold_m == pytest.approx(0.2)
    with pytest.raises(ValueError, match="unknown mode"):
        LabelConfig(mode="segway")

"""m4jax.grid.bilinear's edge rule (numpy and jax.numpy agree) and costmap.ground_forbidden's edge switch."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from m4jax.grid import GridSpec, bilinear
from m4jax.planning.costmap import ground_forbidden


def test_bilinear_between_centres_and_clamped_at_the_edges():
    g = GridSpec(0.5, (2, 3), origin=(1.0, 2.0))
    z = np.array([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]])
    x = np.array([1.25, 1.5, 2.25, 0.0, 3.0, 1.75])
    y = np.array([2.25, 2.25, 2.5, 2.25, 2.75, 10.0])
    want = np.array([0.0, 0.5, 7.0, 0.0, 12.0, 11.0])
    np.testing.assert_allclose(bilinear(z, g.origin, g.resolution, x, y), want)
    out = bilinear(z, g.origin, g.resolution, x, y, outside=-np.inf)  # beyond the outer edge: the given value
    np.testing.assert_allclose(out, [0.0, 0.5, 7.0, -np.inf, -np.inf, -np.inf])
    j = bilinear(jnp.asarray(z, jnp.float32), jnp.asarray(g.origin, jnp.float32), g.resolution,
                 jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), xp=jnp)
    np.testing.assert_allclose(np.asarray(j), want, rtol=1e-6)


def test_ground_forbidden_inflates_bad_cells_and_optionally_the_edge():
    score = np.ones((7, 7), np.float32)
    score[3, 3] = 0.0
    inner = np.asarray(ground_forbidden(score, 0.5, 1.0, edge=False))
    assert inner.sum() == 5 and inner[3, 3] and inner[2, 3] and not inner[2, 2]
    both = np.asarray(ground_forbidden(score, 0.5, 1.0))
    assert both[0].all() and both[:, -1].all() and not both[1, 1] and (both & ~inner).sum() == 24

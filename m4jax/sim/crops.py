"""Crops as MuJoCo height fields: the height-field scaling and the spawn height of a rollout.

A crop is an ``(n, n)`` square of terrain heights (metres) around a start pose with the heading along +x, cut
by :mod:`m4jax.terrain.patches` (``crop_np``, ``crop_jax``; sample offsets ``xs`` from
:func:`m4jax.sim.model.hfield_xy`). Here it becomes the data of the scene's height field.
"""

from __future__ import annotations

import numpy as np

HFIELD_Z_SCALE = 2.0
"""``hfield_size[2]``: height-field data in [0, 1] times this is metres above the crop minimum."""
SPAWN_RADIUS_M = 0.45
"""Radius around the start over which the highest terrain sets the drop height."""
SPAWN_CLEARANCE_M = 0.02
"""Wheels start this far above the highest terrain under the footprint."""


def spawn_mask(xs: np.ndarray) -> np.ndarray:
    """``(n, n)`` bool: crop samples within :data:`SPAWN_RADIUS_M` of the start (``xs``: ``(n,)`` offsets, metres)."""
    u, v = np.meshgrid(xs, xs)
    return u**2 + v**2 <= SPAWN_RADIUS_M**2


def crop_to_hfield(crop, xs, xp=np):
    """Crop ``(n, n)`` metres -> (hfield data ``(n*n,)`` in [0, 1], ``()`` spawn height (m) of the ground under the
    footprint above the crop min); ``xs``: ``(n,)`` sample offsets (m); ``xp`` is ``np`` or ``jnp``."""
    lo = crop.min()
    rel = crop - lo
    data = xp.clip(rel / HFIELD_Z_SCALE, 0.0, 1.0)
    ground = xp.max(xp.where(spawn_mask(xs), rel, -1e9))
    return data.reshape(-1), ground

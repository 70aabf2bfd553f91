"""Elevation mapping in JAX: Kalman (product-of-Gaussians) fusion, drift compensation, ray-cast clearing,
robot-centric window shifts, and post-processing for planning. See ``docs/mapping.md``."""

from m4jax.mapping.state import LAYERS, MapParams, MapState, init_state, move_to
from m4jax.mapping.update import UpdateInfo, bucket_size, update, update_padded

__all__ = ["LAYERS", "MapParams", "MapState", "UpdateInfo", "bucket_size", "init_state", "move_to", "update", "update_padded"]

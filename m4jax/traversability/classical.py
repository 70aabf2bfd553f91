"""Geometric traversability: slope, step height and roughness around each cell.

Criteria: slope, step (a rise the window's least-squares plane does not explain, or a kerb: a rise between
neighbouring cells beyond the plane's) and roughness. Each criterion x_i is compared to the physical limit L_i of
the robot and the score is
``clip(1 - 0.5 * max_i(x_i / L_i), 0, 1)``: flat ground scores 1, a cell exactly at a limit scores 0.5 (the
planner's default threshold), twice a limit scores 0. The robot's body is accounted for by the costmap's
inflation, so the window here is small (the wheel contact patch), not the whole footprint.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from m4jax._filters import box_mean, max_filter, min_filter


@dataclasses.dataclass(frozen=True)
class ClassicalParams:
    """Thresholds of the geometric score (static: changing one recompiles)."""

    max_slope_deg: float = 25.0
    """Steepest slope the wheels climb."""
    max_step_m: float = 0.08
    """Tallest step the wheels mount: just under the wheel radius (the MJCF's sphere wheels are 0.09 m; a wheel
    mounts a kerb only below about its radius)."""
    max_roughness_m: float = 0.05
    """Largest RMS deviation from the local mean surface."""
    window_m: float = 0.15
    """Half-width of the square window the criteria look at."""


def plane_grade(height: jax.Array, k: int, resolution: float) -> jax.Array:
    """``(H, W)`` grade (rise over run) of the least-squares plane through the ``(2k+1, 2k+1)`` window of heights
    around each cell, the map's edge cells repeated outward."""
    h, w = height.shape
    pad = jnp.pad(height, k, mode="edge")
    offs = range(-k, k + 1)
    cols = jnp.stack([pad[k + dy : k + dy + h, :] for dy in offs]).sum(0)  # (H, W + 2k): window sums down columns
    rows = jnp.stack([pad[:, k + dx : k + dx + w] for dx in offs]).sum(0)  # (H + 2k, W)
    norm = (2 * k + 1) * sum(i * i for i in offs) * resolution
    gx = jnp.stack([i * cols[:, k + i : k + i + w] for i in offs]).sum(0) / norm
    gy = jnp.stack([i * rows[k + i : k + i + h, :] for i in offs]).sum(0) / norm
    return jnp.sqrt(gx**2 + gy**2)


@partial(jax.jit, static_argnames=("resolution", "params"))
def _classical(height: jax.Array, resolution: float, params: ClassicalParams) -> jax.Array:
    k = max(1, int(round(params.window_m / resolution)))
    smooth = box_mean(height, 1)
    # Slope from central differences of the 3x3-smoothed surface (edges: one-sided via edge padding).
    pad = jnp.pad(smooth, 1, mode="edge")
    gx = (pad[1:-1, 2:] - pad[1:-1, :-2]) / (2 * resolution)
    gy = (pad[2:, 1:-1] - pad[:-2, 1:-1]) / (2 * resolution)
    slope = jnp.arctan(jnp.sqrt(gx**2 + gy**2))
    slope = max_filter(slope, k)
    # Step: the largest height difference inside the window (a sharp edge shows up here, a ramp in slope), less
    # what the window's least-squares plane explains across it, so a ramp is not called a step. A one-cell rail
    # tilts that plane less than the steepest smoothed slope, so more of its height counts; a kerb or a wider rail
    # tilts it like a ramp does, so this part calls it no step...
    step = max_filter(height, k) - min_filter(height, k)
    grade = plane_grade(height, k, resolution)
    step = jnp.maximum(step - grade * (2 * k) * resolution, 0.0)
    # ...and the kerb part does: the largest rise from a window cell to one of its 4 neighbours, less the plane's
    # rise over one cell. A ramp rises evenly and has none; a kerb rises in one cell.
    hp = jnp.pad(height, 1, mode="edge")
    h, w = height.shape
    jump = jnp.stack([jnp.abs(hp[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] - height)
                      for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))]).max(0)
    kerb = jnp.maximum(max_filter(jump, k) - grade * resolution, 0.0)
    step = jnp.maximum(step, kerb)
    rough = jnp.sqrt(jnp.maximum(box_mean((height - box_mean(height, k)) ** 2, k), 0.0))
    ratio = jnp.maximum(
        jnp.maximum(slope / np.deg2rad(params.max_slope_deg), step / params.max_step_m),
        rough / params.max_roughness_m,
    )
    return jnp.clip(1.0 - 0.5 * ratio, 0.0, 1.0)


def classical_traversability(height, resolution: float, params: ClassicalParams = ClassicalParams()) -> jax.Array:
    """Score ``(H, W)`` heights (metres, cell size ``resolution``) in [0, 1]; NaN heights score 0."""
    h = jnp.asarray(height, dtype=jnp.float32)
    if h.ndim != 2:
        raise ValueError(f"height must be a 2-D (H, W) array, got shape {h.shape}")
    finite = jnp.isfinite(h)
    score = _classical(jnp.where(finite, h, 0.0), float(resolution), params)
    return jnp.where(finite, score, 0.0)

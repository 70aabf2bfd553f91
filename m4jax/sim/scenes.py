"""Hand-made sanity terrains (flat, wall across the heading, slope), as crops around the start.

Used by the sanity-label tests and ``m4jax bench labels``. Each returns an ``(n, n)`` float64 crop in metres,
axis 1 = x forward along the heading, axis 0 = y left (see :mod:`m4jax.sim.crops`).
"""

from __future__ import annotations

import numpy as np

from m4jax.sim.model import ModelConfig, hfield_xy


def _uv(cfg: ModelConfig):
    xs = hfield_xy(cfg)
    return np.meshgrid(xs, xs)


def flat(cfg: ModelConfig = ModelConfig(), z: float = 0.0) -> np.ndarray:
    """``(n, n)`` float64 heights (m) on the height-field grid (``n = cfg.hfield_cells``): level ground at ``z``."""
    u, _ = _uv(cfg)
    return np.full_like(u, z)


def wall(cfg: ModelConfig = ModelConfig(), height_m: float = 0.5, at_m: float = 0.45, thick_m: float = 0.2) -> np.ndarray:
    """``(n, n)`` heights (m): a wall across the heading whose near face is ``at_m`` ahead of the start."""
    u, _ = _uv(cfg)
    return np.where((u >= at_m) & (u < at_m + thick_m), height_m, 0.0)


def slope(cfg: ModelConfig = ModelConfig(), deg: float = 8.0, yaw_deg: float = 0.0) -> np.ndarray:
    """``(n, n)`` heights (m): a plane rising along the heading by ``deg`` (rotated by ``yaw_deg`` about z)."""
    u, v = _uv(cfg)
    a = np.deg2rad(yaw_deg)
    return np.tan(np.deg2rad(deg)) * (np.cos(a) * u + np.sin(a) * v)


def step(cfg: ModelConfig = ModelConfig(), height_m: float = 0.05, at_m: float = 0.45) -> np.ndarray:
    """``(n, n)`` heights (m): a step up across the heading, ``at_m`` ahead."""
    u, _ = _uv(cfg)
    return np.where(u >= at_m, height_m, 0.0)


def bumps(cfg: ModelConfig = ModelConfig(), seed: int = 0, amp_m: float = 0.05) -> np.ndarray:
    """``(n, n)`` heights (m): smooth random bumps (sum of a few Gaussians) for MJX-vs-C comparisons on uneven ground."""
    rng = np.random.default_rng(seed)
    u, v = _uv(cfg)
    h = np.zeros_like(u)
    for _ in range(12):
        cx, cy = rng.uniform(-1.0, 1.0, 2)
        s = rng.uniform(0.1, 0.3)
        h += rng.uniform(-amp_m, amp_m) * np.exp(-((u - cx) ** 2 + (v - cy) ** 2) / (2 * s * s))
    return h

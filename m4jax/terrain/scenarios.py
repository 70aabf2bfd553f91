"""The thesis's test scenarios (ch. 4) as small deterministic builders, each with a start and a goal.

All maps are at 0.1 m per cell with the grid's corner at the world origin. Heights in metres.
"""

from __future__ import annotations

import numpy as np

from m4jax.grid import GridSpec
from m4jax.terrain._types import Terrain

RES = 0.1


def _xy(grid: GridSpec):
    return grid.cell_centers()


def hilly() -> Terrain:
    """``(160, 240)`` cells at 0.1 m, §4.3.1: uneven terrain of smooth hills; some are too steep to drive, all cost energy to climb."""
    grid = GridSpec(RES, (160, 240))
    x, y = _xy(grid)
    rng = np.random.default_rng(7)
    h = np.zeros(grid.shape)
    hills = [(8.0, 8.0, 1.2, 1.6), (13.0, 5.0, 0.8, 1.2), (16.0, 11.0, 1.5, 1.0), (5.0, 12.5, 0.6, 1.8),
             (19.0, 7.0, 0.7, 2.0), (11.0, 12.0, 0.5, 1.5)]
    for cx, cy, amp, sigma in hills:
        h += amp * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma**2))
    # Gentle long-wave undulation so no part of the map is exactly flat.
    phase = rng.uniform(0, 2 * np.pi, 2)
    h += 0.08 * np.sin(x / 2.5 + phase[0]) * np.cos(y / 3.0 + phase[1])
    return Terrain("hilly", h.astype(np.float32), grid, start=(1.5, 8.0), goal=(22.5, 8.0),
                   description="smooth hills, some too steep to drive; going around costs less than over")


def step() -> Terrain:
    """``(120, 240)`` cells at 0.1 m, case 1: a raised plateau of steps across the whole map (no flat way round); start before, goal after."""
    grid = GridSpec(RES, (120, 240))
    x, _ = _xy(grid)
    h = np.zeros(grid.shape)
    h[(x >= 7.0) & (x < 17.0)] = 0.5  # riser too tall to drive, up and down
    h[(x >= 11.0) & (x < 13.0)] = 0.58  # a small step on top that the wheels can mount
    return Terrain("step", h.astype(np.float32), grid, start=(2.0, 6.0), goal=(22.0, 6.0),
                   description="0.5 m plateau spanning the map with a drivable 8 cm step on top")


def enclosure() -> Terrain:
    """``(160, 200)`` cells at 0.1 m, case 2: a walled 6 m square with gaps narrower than the robot; the goal is inside."""
    grid = GridSpec(RES, (160, 200))
    x, y = _xy(grid)
    h = np.zeros(grid.shape)
    cx, cy, half, t = 13.0, 8.0, 3.0, 0.2
    ring = (np.abs(x - cx) <= half + t / 2) & (np.abs(y - cy) <= half + t / 2)
    inner = (np.abs(x - cx) < half - t / 2) & (np.abs(y - cy) < half - t / 2)
    wall = ring & ~inner
    gap = 0.4  # narrower than the robot's 0.7 m width once inflated
    for gx, gy in ((cx - half, cy), (cx + half, cy + 1.5), (cx, cy - half)):
        wall &= ~((np.abs(x - gx) <= gap / 2 + 0.2) & (np.abs(y - gy) <= gap / 2)) | (np.abs(x - gx) > t)
        wall &= ~((np.abs(y - gy) <= gap / 2 + 0.2) & (np.abs(x - gx) <= gap / 2)) | (np.abs(y - gy) > t)
    h[wall] = 1.0
    return Terrain("enclosure", h.astype(np.float32), grid, start=(3.0, 8.0), goal=(cx, cy),
                   description="1 m walls around the goal with 0.4 m gaps the robot cannot pass")


def maze() -> Terrain:
    """Case 3 (0.1 m cells, ``(H, W)`` heights in metres): 1 m walls make a maze whose goal is reachable on the ground; a flat 2.4 m pad tops the first
    obstacle, so landing there is possible but never worth it."""
    grid = GridSpec(RES, (160, 240))
    x, y = _xy(grid)
    h = np.zeros(grid.shape)

    def box(x0, x1, y0, y1, z):
        h[(x >= x0) & (x < x1) & (y >= y0) & (y < y1)] = z

    box(5.0, 7.4, 0.0, 12.0, 1.0)  # first obstacle: a wide block, its top is a flat landing pad
    box(11.0, 11.3, 4.0, 16.0, 1.0)
    box(15.0, 15.3, 0.0, 12.0, 1.0)
    box(18.5, 18.8, 4.0, 16.0, 1.0)
    return Terrain("maze", h.astype(np.float32), grid, start=(2.0, 6.0), goal=(22.0, 6.0),
                   description="1 m maze walls, goal reachable on the ground, a landing pad on the first block")


_BUILDERS = {"hilly": hilly, "step": step, "enclosure": enclosure, "maze": maze}
SCENARIOS: tuple[str, ...] = tuple(_BUILDERS)


def scenario(name: str) -> Terrain:
    """Build the named scenario, one of ``SCENARIOS`` or :data:`m4jax.terrain.mode_scenarios.MODE_SCENARIOS`: a :class:`Terrain` with an ``(H, W)`` float32 height map (m)."""
    from m4jax.terrain.mode_scenarios import BUILDERS, MODE_SCENARIOS

    try:
        return {**_BUILDERS, **BUILDERS}[name]()
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS + MODE_SCENARIOS)}") from None

"""The Terrain record: a height map on a grid, with a start and a goal."""

from __future__ import annotations

import dataclasses

import numpy as np

from m4jax.grid import GridSpec


@dataclasses.dataclass(frozen=True)
class Terrain:
    """A ground-truth height map with a task on it."""

    name: str
    """Short identifier, e.g. ``"step"``."""
    height: np.ndarray
    """``(H, W)`` float32 terrain height in metres (rows = y, cols = x; see :mod:`m4jax.grid`)."""
    grid: GridSpec
    """Where the array sits in the world."""
    start: tuple[float, float]
    """World ``(x, y)`` of the start, metres."""
    goal: tuple[float, float]
    """World ``(x, y)`` of the goal, metres."""
    description: str = ""
    """One sentence on what the scenario tests."""

    def __post_init__(self) -> None:
        height = self.grid.check_layer(self.height, f"terrain {self.name!r} height")
        object.__setattr__(self, "height", height)
        for label, xy in (("start", self.start), ("goal", self.goal)):
            if not bool(self.grid.contains(np.asarray(xy, dtype=float))):
                raise ValueError(f"terrain {self.name!r}: {label} {tuple(xy)} lies outside the map {self.grid}")

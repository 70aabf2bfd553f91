"""Scenarios where a posture beyond the thesis's drive and fly wins: each a deterministic builder with a start and
a goal, at 0.1 m per cell with the grid's corner at the world origin (heights in metres).

* ``sideslope`` - a hillside tilted 32 deg across the way (a side slope along the path): the rover posture
  (0.22 m track) rolls over on it, the crouch posture's wider, lower stance passes it (C MuJoCo, the follower
  driving the contour at 1 m/s; ``tests/test_modes_crouch.py``); away from the path the hillside rises into
  cliffs, so the alternative is to fly over it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from m4jax.grid import GridSpec
from m4jax.terrain._types import Terrain

RES = 0.1
SIDESLOPE_DEG = 32.0
"""Cross slope of the ``sideslope`` hillside, degrees."""


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def sideslope(hill_m: float = 3.0, fade_m: float = 2.0, flat_m: float = 3.0) -> Terrain:
    """Flat ground at the start and the goal (``flat_m`` each), between them a hillside
    ``h = s(x) tan(32 deg) (y - 4)`` whose tilt ``s`` fades in and out over ``fade_m`` at each end around
    ``hill_m`` of full tilt, so the only ground way through runs along the y = 4 m contour, across the slope.
    The defaults give ``(80, 130)`` cells at 0.1 m (13 m x 8 m), start (1.5, 4), goal (11.5, 4)."""
    length = 2 * (flat_m + fade_m) + hill_m
    grid = GridSpec(RES, (80, int(round(length / RES))))
    x, y = grid.cell_centers()
    a, b = flat_m, length - flat_m
    s = _smoothstep((x - a) / fade_m) * _smoothstep((b - x) / fade_m)
    h = s * np.tan(np.radians(SIDESLOPE_DEG)) * (y - 4.0)
    return Terrain("sideslope", h.astype(np.float32), grid, start=(flat_m / 2, 4.0), goal=(length - flat_m / 2, 4.0),
                   description=f"a {SIDESLOPE_DEG:g} deg side slope along the way: the rover tips, the crouch passes")


BUILDERS = {"sideslope": sideslope}
MODE_SCENARIOS: tuple[str, ...] = tuple(BUILDERS)
"""Names of the scenarios here (beside the thesis's :data:`m4jax.terrain.scenarios.SCENARIOS`)."""


def export(name: str, folder) -> Path:
    """Write scenario ``name`` as ``<folder>/<name>.npz`` (``height``, ``resolution``, ``origin``, ``start``,
    ``goal``; the layout of the files in ``terrains/``) atomically; returns the path.

    ``python -m m4jax.terrain.mode_scenarios terrains`` writes every scenario of this module there."""
    import io

    from m4jax._atomic import write_bytes

    t = BUILDERS[name]()
    buf = io.BytesIO()
    np.savez(buf, height=t.height, resolution=np.float64(t.grid.resolution), origin=np.asarray(t.grid.origin, np.float64),
             start=np.asarray(t.start, np.float64), goal=np.asarray(t.goal, np.float64))
    return write_bytes(Path(folder) / f"{name}.npz", buf.getvalue())


if __name__ == "__main__":
    import sys

    if len(sys.argv) != 2:
        sys.exit("usage: python -m m4jax.terrain.mode_scenarios FOLDER   (FOLDER=terrains rewrites the shipped files)")
    for n in MODE_SCENARIOS:
        print(export(n, sys.argv[1]))

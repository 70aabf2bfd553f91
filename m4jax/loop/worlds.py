"""Generated navigation worlds: a seeded terrain of one difficulty tier with a well-posed start and goal.

:func:`generated_world` draws a :func:`m4jax.terrain.generate.generate` map of a tier's feature mix (plus the
tier's own structures: a walled box round the goal, a terrace with a cliff), picks a start near the west edge and
a goal near the east edge from the seed, flattens a pad under each, and keeps the first candidate pair for which
the M4 (on the loop's ground score) and the drone both have a plan on the true map. Everything follows from
``(seed, size, tier)``; the same arguments give the same world, bit for bit.

Tiers (:data:`TIERS`), easiest first:

* ``open`` - gentle noise and low bumps; a straight drive.
* ``cluttered`` - bumps, holes, rails and bar fields at twice the default density (0.02-0.30 m): some pass
  under the wheels, some do not.
* ``walled`` - long walls 0.3-1.0 m tall at 3 per 100 m^2: drive round them or fly over.
* ``enclosed`` - the goal sits in a walled box (2.4-4 m, walls 0.5-1.0 m) with zero to two gaps of 0.8-1.2 m.
* ``steps`` - plateaus 0.1-0.6 m high and a terrace 0.4-1.0 m high across part of the map (a cliff up and down).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from m4jax.grid import GridSpec
from m4jax.terrain import Terrain

TIERS = ("open", "cluttered", "walled", "enclosed", "steps")
"""Difficulty tiers, easiest first."""

_MIX = {
    "open": dict(holes=False, steps=False, rails=False, bars=False, walls=False, noise_amplitude=0.08,
                 feature_height=(0.02, 0.12), density={"bumps": 3.0}),
    "cluttered": dict(steps=False, walls=False,
                      density={"bumps": 12.0, "holes": 6.0, "rails": 4.0, "bars": 1.0}),
    "walled": dict(holes=False, steps=False, rails=False, bars=False, wall_length=(2.0, 8.0),
                   density={"walls": 3.0, "bumps": 4.0}),
    "enclosed": dict(holes=False, steps=False, rails=False, bars=False, walls=False, density={"bumps": 4.0}),
    "steps": dict(holes=False, rails=False, bars=False, walls=False, feature_height=(0.1, 0.6),
                  step_size=(2.0, 6.0), density={"steps": 3.0, "bumps": 3.0}),
}

PAD_RADIUS_M = 0.7
"""Flattened disc under the start and the goal."""
EDGE_M = 1.5
"""Start and goal keep this far from the map's edge."""


@dataclasses.dataclass(frozen=True)
class WorldSpec:
    """What fixes a generated world."""

    seed: int
    """Non-negative integer; the terrain's and the start/goal draw's seed."""
    size_m: tuple[float, float] = (16.0, 12.0)
    """``(x, y)`` extent in metres."""
    tier: str = "cluttered"
    """One of :data:`TIERS`."""
    resolution_m: float = 0.1

    @property
    def name(self) -> str:
        """``<tier>-<X>x<Y>-s<seed>``, e.g. ``walled-24x16-s3``."""
        return f"{self.tier}-{self.size_m[0]:g}x{self.size_m[1]:g}-s{self.seed}"


def _check(spec: WorldSpec) -> tuple[int, int]:
    if spec.tier not in TIERS:
        raise ValueError(f"unknown tier {spec.tier!r}; choose from {', '.join(TIERS)}")
    sx, sy = (float(v) for v in spec.size_m)
    if not (np.isfinite(sx) and np.isfinite(sy)) or min(sx, sy) < 2 * EDGE_M + 2.0 or max(sx, sy) > 200.0:
        raise ValueError(f"world size must be X,Y metres with each side in [{2 * EDGE_M + 2.0:g}, 200], got {spec.size_m}")
    if isinstance(spec.seed, bool) or not isinstance(spec.seed, (int, np.integer)) or spec.seed < 0:
        raise ValueError(f"world seed must be a non-negative integer, got {spec.seed!r}")
    return int(round(sy / spec.resolution_m)), int(round(sx / spec.resolution_m))


def _box_ring(h: np.ndarray, grid: GridSpec, centre, rng: np.random.Generator) -> None:
    """Stamp a square walled box round ``centre`` with 0-2 gaps (in place)."""
    x, y = grid.cell_centers()
    half = rng.uniform(1.2, 2.0)
    thick = rng.uniform(0.15, 0.3)
    height = rng.uniform(0.5, 1.0)
    base = float(np.median(h[(np.abs(x - centre[0]) < half) & (np.abs(y - centre[1]) < half)]))
    u, v = np.abs(x - centre[0]), np.abs(y - centre[1])
    ring = (np.maximum(u, v) <= half) & (np.maximum(u, v) > half - thick)
    for _ in range(int(rng.integers(0, 3))):  # gaps: a side (W, E, S, N) and an offset along it
        side, width = int(rng.integers(0, 4)), rng.uniform(0.8, 1.2)
        off = rng.uniform(-half + width, half - width)
        along = (y - centre[1]) if side < 2 else (x - centre[0])
        across = (x - centre[0]) * (1 if side == 1 else -1) if side < 2 else (y - centre[1]) * (1 if side == 3 else -1)
        ring &= ~((np.abs(along - off) < width / 2) & (across > 0))
    h[ring] = base + height


def _terrace(h: np.ndarray, grid: GridSpec, sx: float, sy: float, rng: np.random.Generator) -> None:
    """Raise a band across the map's middle (in place): a cliff up and a cliff down, with a gap round one end
    half of the time."""
    x, y = grid.cell_centers()
    x0, width = rng.uniform(0.35 * sx, 0.55 * sx), rng.uniform(2.0, min(8.0, 0.25 * sx))
    band = (x >= x0) & (x < x0 + width)
    if rng.uniform() < 0.5:
        band &= y > rng.uniform(0.25, 0.4) * sy if rng.uniform() < 0.5 else y < rng.uniform(0.6, 0.75) * sy
    h[band] += rng.uniform(0.4, 1.0)


def _flatten(h: np.ndarray, grid: GridSpec, xy) -> None:
    x, y = grid.cell_centers()
    pad = (x - xy[0]) ** 2 + (y - xy[1]) ** 2 <= PAD_RADIUS_M**2
    h[pad] = float(np.median(h[pad]))


def _posed(terrain: Terrain, energy) -> bool:
    """Whether the M4 (loop ground score) and the drone both have a plan on the true map."""
    from m4jax.loop.queries import drive_score
    from m4jax.planning import drone_plan, plan

    trav = {"drive": drive_score(terrain.height, terrain.grid.resolution)}
    try:
        m4 = plan(terrain.height, terrain.grid, terrain.start, terrain.goal, energy=energy, traversability=trav)
        drone = drone_plan(terrain.height, terrain.grid, terrain.start, terrain.goal, energy=energy)
    except ValueError:  # start or goal forbidden
        return False
    return bool(m4.reachable and drone.reachable)


def generated_world(spec: WorldSpec, energy=None, tries: int = 12) -> Terrain:
    """The world of ``spec``: terrain, start and goal (see the module docstring).

    Raises ``ValueError`` for a bad spec, or when none of ``tries`` start/goal candidates is well posed."""
    from m4jax.planning.calibrated import calibrated_modes
    from m4jax.terrain.generate import generate

    shape = _check(spec)
    energy = energy or calibrated_modes()
    sx, sy = float(spec.size_m[0]), float(spec.size_m[1])
    grid = GridSpec(spec.resolution_m, shape)
    base = generate(int(spec.seed), shape, spec.resolution_m, **_MIX[spec.tier]).astype(np.float64)
    tier_i = TIERS.index(spec.tier)
    rng = np.random.default_rng([int(spec.seed), tier_i, int(sx * 10), int(sy * 10)])
    if spec.tier == "steps":
        _terrace(base, grid, sx, sy, rng)
    for _ in range(tries):
        start = (rng.uniform(EDGE_M, max(0.2 * sx, EDGE_M + 0.5)), rng.uniform(EDGE_M, sy - EDGE_M))
        goal = (rng.uniform(min(0.8 * sx, sx - EDGE_M - 0.5), sx - EDGE_M), rng.uniform(EDGE_M, sy - EDGE_M))
        h = base.copy()
        if spec.tier == "enclosed":
            goal = (min(max(goal[0], 2.5), sx - 2.5), min(max(goal[1], 2.5), sy - 2.5))
            _box_ring(h, grid, goal, rng)
        for p in (start, goal):
            _flatten(h, grid, p)
        t = Terrain(spec.name, h.astype(np.float32), grid, (round(start[0], 2), round(start[1], 2)),
                    (round(goal[0], 2), round(goal[1], 2)), description=f"generated {spec.tier} world, seed {spec.seed}")
        if _posed(t, energy):
            return t
    raise ValueError(f"world {spec.name}: no well-posed start and goal in {tries} tries; try another seed")

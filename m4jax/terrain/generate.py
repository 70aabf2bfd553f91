"""Seeded procedural height maps: multi-frequency gradient noise plus bumps, holes, steps, rails, bars and walls.

The recipe follows Chavez-Garcia et al. 2018 ("Learning ground traversability from simulations"): random
heightmaps from multi-frequency noise plus discrete obstacles 0.02-0.30 m high, so a ground robot meets a
mix of passable and impassable features. On top of that, occasional taller walls (0.3-1.0 m) give the
drive-and-fly planner something to fly over.

Everything is sized in metres and counted per 100 m^2, so the same options look alike at any resolution.
Arrays follow :mod:`m4jax.grid`: ``height[row=y, col=x]``, row 0 is the smallest y.

Determinism: one ``seed`` fixes the whole map (NumPy ``Generator`` over a ``SeedSequence``). Each feature
family draws from its own child stream, so switching one family off leaves the others exactly where they were.
Features are added to the surface in a fixed order (noise, bumps, holes, steps, rails, bars, walls).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

FEATURES = ("noise", "bumps", "holes", "steps", "rails", "bars", "walls")
"""Feature families, in the order they are drawn and added. Each has its own random stream (the optional tilt,
``tilt_deg``, draws from one more child stream after these, so it moves none of them)."""

DEFAULT_DENSITY = {"bumps": 6.0, "holes": 3.0, "steps": 2.0, "rails": 2.0, "bars": 0.5, "walls": 0.5}
"""Mean number of each feature per 100 m^2 when its flag is ``True`` (the count is Poisson)."""

Range = tuple[float, float]


def _check_range(name: str, r: Sequence[float], *, positive: bool = False) -> Range:
    try:
        lo, hi = float(r[0]), float(r[1])
    except (TypeError, IndexError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {r!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi) or (positive and lo <= 0):
        need = "0 < low <= high" if positive else "0 <= low <= high"
        raise ValueError(f"{name} must be a finite (low, high) pair with {need}, got {r!r}")
    return lo, hi


def _count(name: str, flag: bool | int, density: float, area_m2: float, rng: np.random.Generator) -> int:
    """``True`` -> Poisson count from the density; ``False`` -> 0; an int -> exactly that many."""
    if isinstance(flag, (bool, np.bool_)):
        return int(rng.poisson(density * area_m2 / 100.0)) if flag else 0
    if isinstance(flag, numbers.Integral) and flag >= 0:
        return int(flag)
    raise ValueError(f"{name} must be True, False or a non-negative feature count, got {flag!r}")


# --------------------------------------------------------------------------------------------------- noise


def _fade(t: np.ndarray) -> np.ndarray:
    """Perlin's quintic fade 6t^5 - 15t^4 + 10t^3: C2-smooth interpolation between lattice values."""
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def gradient_noise(rng: np.random.Generator, shape: tuple[int, int], wavelength_cells: float) -> np.ndarray:
    """``shape`` ``(H, W)`` float64: one octave of Perlin gradient noise in [-1, 1], random unit gradients every ``wavelength_cells``.

    Gradient (not value) noise, because value noise shows its lattice as blocks. The lattice gets a random
    sub-cell offset so octaves line up neither with each other nor with the grid.
    """
    h, w = shape
    lam = max(float(wavelength_cells), 1.0)
    oy, ox = rng.uniform(0.0, 1.0, size=2)
    ly, lx = int(math.floor((h - 1) / lam + oy)) + 2, int(math.floor((w - 1) / lam + ox)) + 2
    angle = rng.uniform(0.0, 2.0 * np.pi, size=(ly, lx))
    gy, gx = np.sin(angle), np.cos(angle)
    fy, fx = np.arange(h) / lam + oy, np.arange(w) / lam + ox
    iy, ix = np.floor(fy).astype(np.int64)[:, None], np.floor(fx).astype(np.int64)[None, :]
    ty, tx = fy[:, None] - iy, fx[None, :] - ix

    def corner(dy: int, dx: int) -> np.ndarray:
        return gy[iy + dy, ix + dx] * (ty - dy) + gx[iy + dy, ix + dx] * (tx - dx)

    sy, sx = _fade(ty), _fade(tx)
    top = corner(0, 0) * (1 - sx) + corner(0, 1) * sx
    bottom = corner(1, 0) * (1 - sx) + corner(1, 1) * sx
    # 2-D Perlin noise is bounded by sqrt(2)/2; rescale to [-1, 1].
    return np.clip((top * (1 - sy) + bottom * sy) * math.sqrt(2.0), -1.0, 1.0)


def fractal_noise(
    rng: np.random.Generator,
    shape: tuple[int, int],
    resolution: float,
    wavelengths_m: Sequence[float],
    persistence: float = 0.5,
) -> np.ndarray:
    """``shape`` ``(H, W)`` float64: sum of gradient-noise octaves (longest wavelength first, weight
    ``persistence**k``), scaled into [-1, 1]."""
    out = np.zeros(shape, dtype=np.float64)
    weights = [persistence**k for k in range(len(wavelengths_m))]
    for wk, lam in zip(weights, wavelengths_m):
        out += wk * gradient_noise(rng, shape, lam / resolution)
    return out / max(sum(weights), 1e-12)


# ----------------------------------------------------------------------------------------------- features


class _Canvas:
    """A height array in metres plus helpers that stamp shapes inside their own bounding window."""

    def __init__(self, shape: tuple[int, int], resolution: float):
        self.h = np.zeros(shape, dtype=np.float64)
        self.res = resolution
        self.size_y, self.size_x = shape[0] * resolution, shape[1] * resolution

    def _window(self, cx: float, cy: float, radius: float):
        """Cell-centre coordinates (relative to cx, cy) of the window covering a disc of ``radius`` metres."""
        r = self.res
        c0, c1 = max(int((cx - radius) / r), 0), min(int((cx + radius) / r) + 2, self.h.shape[1])
        r0, r1 = max(int((cy - radius) / r), 0), min(int((cy + radius) / r) + 2, self.h.shape[0])
        if c0 >= c1 or r0 >= r1:
            return None
        xs = (np.arange(c0, c1) + 0.5) * r - cx
        ys = (np.arange(r0, r1) + 0.5) * r - cy
        return (slice(r0, r1), slice(c0, c1)), xs[None, :], ys[:, None]

    def gaussian(self, cx: float, cy: float, sigma: float, amp: float) -> None:
        win = self._window(cx, cy, 3.0 * sigma)
        if win is None:
            return
        sl, dx, dy = win
        self.h[sl] += amp * np.exp(-(dx * dx + dy * dy) / (2.0 * sigma * sigma))

    def disc(self, cx: float, cy: float, radius: float, amp: float) -> None:
        radius = max(radius, 0.5 * self.res)  # never thinner than one cell, or it vanishes
        win = self._window(cx, cy, radius)
        if win is None:
            return
        sl, dx, dy = win
        self.h[sl] += amp * (dx * dx + dy * dy <= radius * radius)

    def box(self, cx: float, cy: float, length: float, width: float, yaw: float, amp: float) -> None:
        """Add ``amp`` inside a ``length`` (along yaw) x ``width`` rectangle centred at (cx, cy)."""
        half_l, half_w = 0.5 * length, 0.5 * max(width, self.res)  # at least one cell wide, so it is seen
        win = self._window(cx, cy, math.hypot(half_l, half_w))
        if win is None:
            return
        sl, dx, dy = win
        c, s = math.cos(yaw), math.sin(yaw)
        u, v = dx * c + dy * s, -dx * s + dy * c
        self.h[sl] += amp * ((np.abs(u) <= half_l) & (np.abs(v) <= half_w))


def generate(
    seed: int,
    shape: tuple[int, int],
    resolution: float,
    *,
    noise: bool = True,
    bumps: bool | int = True,
    holes: bool | int = True,
    steps: bool | int = True,
    rails: bool | int = True,
    bars: bool | int = True,
    walls: bool | int = True,
    noise_amplitude: float = 0.15,
    noise_wavelengths: Sequence[float] = (8.0, 2.0, 0.5),
    noise_persistence: float = 0.5,
    feature_height: Range = (0.02, 0.30),
    wall_height: Range = (0.3, 1.0),
    bump_radius: Range = (0.1, 0.5),
    hole_radius: Range = (0.1, 0.6),
    step_size: Range = (1.0, 4.0),
    rail_width: Range = (0.02, 0.10),
    rail_length: Range = (1.0, 5.0),
    wall_thickness: Range = (0.1, 0.3),
    wall_length: Range = (1.0, 6.0),
    density: dict[str, float] | None = None,
    tilt_deg: Range | None = None,
) -> np.ndarray:
    """A seeded procedural ``(H, W)`` float32 height map in metres.

    Args:
        seed: Non-negative integer; the same seed and options give the same map, bit for bit.
        shape: ``(H, W)`` cells (rows along y, cols along x).
        resolution: Cell edge in metres.
        noise: Add multi-frequency gradient (Perlin) noise in ``[-noise_amplitude, +noise_amplitude]``.
        bumps, holes, steps, rails, bars, walls: ``True`` draws a Poisson number of that feature
            (``density`` per 100 m^2, defaults :data:`DEFAULT_DENSITY`); ``False`` none; an int exactly that many.
            Bumps are Gaussian hills; holes are flat-bottomed round pits; steps are rotated rectangular
            plateaus (a sharp jump of the drawn height at their edge); rails are long thin ridges; bars are
            a field of 3-8 parallel rails; walls are long, thin and tall (``wall_height``).
        noise_amplitude: Bound on the noise height, metres.
        noise_wavelengths: Octave wavelengths in metres, longest first (octave k weighs ``persistence**k``).
        feature_height: Height (or depth, for holes) range of bumps, holes, steps, rails and bars, metres.
        wall_height: Height range of walls, metres.
        bump_radius, hole_radius, step_size, rail_width, rail_length, wall_thickness, wall_length: size
            ranges in metres (bump radius is the Gaussian sigma; step size is each side of the plateau).
        density: Overrides for :data:`DEFAULT_DENSITY`.
        tilt_deg: ``(lo, hi)`` degrees: tilt the whole map by a plane through its centre, slope uniform in the
            range, downhill direction uniform (long slopes and side slopes for the crouch posture's labels);
            ``None`` (default) adds no plane.

    Returns:
        ``(H, W)`` float32 heights in metres, finite everywhere.
    """
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    try:
        h, w = (int(s) for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be (H, W), got {shape!r}") from None
    if len(tuple(shape)) != 2 or h < 1 or w < 1:
        raise ValueError(f"shape must be (H, W) with H, W >= 1, got {shape!r}")
    resolution = float(resolution)
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
    if not (math.isfinite(noise_amplitude) and noise_amplitude >= 0):
        raise ValueError(f"noise_amplitude must be >= 0 metres, got {noise_amplitude!r}")
    wavelengths = [float(x) for x in noise_wavelengths]
    if not wavelengths or not all(math.isfinite(x) and x > 0 for x in wavelengths):
        raise ValueError(f"noise_wavelengths must be positive metres, got {noise_wavelengths!r}")
    dens = dict(DEFAULT_DENSITY)
    for key, val in (density or {}).items():
        if key not in dens or not (math.isfinite(val) and val >= 0):
            raise ValueError(f"density: unknown feature {key!r} or negative value {val!r}; keys {tuple(dens)}")
        dens[key] = float(val)
    fh = _check_range("feature_height", feature_height)
    tilt = None if tilt_deg is None else _check_range("tilt_deg", tilt_deg)
    if tilt is not None and not (0.0 <= tilt[0] and tilt[1] < 90.0):
        raise ValueError(f"tilt_deg must lie in [0, 90) degrees, got {tilt_deg!r}")
    wh = _check_range("wall_height", wall_height)
    sizes = {
        name: _check_range(name, r, positive=True)
        for name, r in (
            ("bump_radius", bump_radius), ("hole_radius", hole_radius), ("step_size", step_size),
            ("rail_width", rail_width), ("rail_length", rail_length),
            ("wall_thickness", wall_thickness), ("wall_length", wall_length),
        )
    }

    streams = dict(zip(FEATURES, (np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(len(FEATURES)))))
    canvas = _Canvas((h, w), resolution)
    area = canvas.size_x * canvas.size_y
    flags = {"bumps": bumps, "holes": holes, "steps": steps, "rails": rails, "bars": bars, "walls": walls}
    counts = {k: _count(k, flags[k], dens[k], area, streams[k]) for k in flags}

    if noise and noise_amplitude > 0:
        canvas.h += noise_amplitude * fractal_noise(streams["noise"], (h, w), resolution, wavelengths, noise_persistence)

    def centre(rng):
        return rng.uniform(0, canvas.size_x), rng.uniform(0, canvas.size_y)

    rng = streams["bumps"]
    for _ in range(counts["bumps"]):
        cx, cy = centre(rng)
        canvas.gaussian(cx, cy, rng.uniform(*sizes["bump_radius"]), rng.uniform(*fh))
    rng = streams["holes"]
    for _ in range(counts["holes"]):
        cx, cy = centre(rng)
        canvas.disc(cx, cy, rng.uniform(*sizes["hole_radius"]), -rng.uniform(*fh))
    rng = streams["steps"]
    for _ in range(counts["steps"]):
        cx, cy = centre(rng)
        a, b = rng.uniform(*sizes["step_size"], size=2)
        canvas.box(cx, cy, a, b, rng.uniform(0, np.pi), rng.uniform(*fh))
    rng = streams["rails"]
    for _ in range(counts["rails"]):
        cx, cy = centre(rng)
        canvas.box(cx, cy, rng.uniform(*sizes["rail_length"]), rng.uniform(*sizes["rail_width"]),
                   rng.uniform(0, np.pi), rng.uniform(*fh))
    rng = streams["bars"]
    for _ in range(counts["bars"]):
        cx, cy = centre(rng)
        n, yaw = int(rng.integers(3, 9)), rng.uniform(0, np.pi)
        spacing, length = rng.uniform(0.2, 0.6), rng.uniform(*sizes["rail_length"])
        width, amp = rng.uniform(*sizes["rail_width"]), rng.uniform(*fh)
        nx, ny = -math.sin(yaw), math.cos(yaw)  # bars stand side by side along the normal of their yaw
        for k in range(n):
            off = (k - (n - 1) / 2) * spacing
            canvas.box(cx + off * nx, cy + off * ny, length, width, yaw, amp)
    rng = streams["walls"]
    for _ in range(counts["walls"]):
        cx, cy = centre(rng)
        canvas.box(cx, cy, rng.uniform(*sizes["wall_length"]), rng.uniform(*sizes["wall_thickness"]),
                   rng.uniform(0, np.pi), rng.uniform(*wh))
    if tilt is not None:
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(len(FEATURES) + 1)[-1])
        slope, phi = math.tan(math.radians(rng.uniform(*tilt))), rng.uniform(-np.pi, np.pi)
        x = (np.arange(w) + 0.5) * resolution - 0.5 * canvas.size_x
        y = (np.arange(h) + 0.5) * resolution - 0.5 * canvas.size_y
        canvas.h += slope * (math.cos(phi) * x[None, :] + math.sin(phi) * y[:, None])
    return canvas.h.astype(np.float32)


def generate_batch(seeds: Sequence[int], shape: tuple[int, int], resolution: float, **options) -> np.ndarray:
    """``(B, H, W)`` float32: :func:`generate` for each seed with the same options (map ``b`` = seed ``b``)."""
    seeds = list(seeds)
    if not seeds:
        raise ValueError("generate_batch needs at least one seed")
    return np.stack([generate(s, shape, resolution, **options) for s in seeds])

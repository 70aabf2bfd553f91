"""Map state and parameters: a robot-centric window of named float32 layers over a regular grid.

The window is aligned to a world lattice of cells (cell ``i`` spans ``[i*res, (i+1)*res)`` in x and y), so
moving it shifts every layer by whole cells and nothing is resampled. Heights are stored relative to
``center_z`` (the robot's height when the window last moved), which keeps float32 precise far from the world
origin, as in elevation_mapping_cupy.

Layer arrays follow the repo convention ``layer[row=y, col=x]`` (see :mod:`m4jax.grid`).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import jax_dataclasses as jdc
import numpy as np

from m4jax.grid import GridSpec

LAYERS = ("elevation", "variance", "is_valid", "time", "upper_bound", "is_upper_bound")


@dataclasses.dataclass(frozen=True)
class MapParams:
    """Mapping parameters (static under jit: changing one recompiles). Defaults follow elevation_mapping_cupy (docs/anchors.md)."""

    resolution: float = 0.04
    """Cell edge in metres."""
    shape: tuple[int, int] = (200, 200)
    """``(H, W)`` cells (rows along y, columns along x); 8 m x 8 m at 4 cm by default."""

    # -- point noise and validity --------------------------------------------------------------------------
    noise_factor: float = 0.05
    """Point variance ``v = noise_factor * d**noise_power`` (m²), ``d`` = depth (sensor z) or range."""
    noise_power: float = 2.0
    """2 reproduces elevation_mapping_cupy; 4 matches a stereo camera whose depth sigma grows with z²."""
    noise_on_range: bool = False
    """Use the Euclidean range instead of the sensor-frame z (better for z-up LiDARs)."""
    min_point_variance: float = 1e-8
    """Floor on a point's variance (m²)."""
    min_valid_distance: float = 0.3
    """Points closer to the sensor than this (m) are dropped."""
    max_range: float = 10.0
    """Points farther than this (m) are dropped (and cast no ray)."""
    max_height_range: float = 1.0
    """Points higher than the sensor by more than this (m) are dropped."""
    ramped_height_a: float = 0.3
    ramped_height_b: float = 1.0
    ramped_height_c: float = 0.2
    """Drop points higher above the sensor than ``a * max(r_xy - b, 0) + c`` (m)."""

    # -- fusion ---------------------------------------------------------------------------------------------
    mahalanobis_thresh: float = 2.0
    """Outlier test ``|z - h| > thresh * sqrt(v_cell + v_point)`` (a true Mahalanobis distance)."""
    outlier_variance: float = 0.01
    """Added to a cell's variance per outlier point (m²)."""
    initial_variance: float = 10.0
    """Variance of an unknown / reset cell (m²)."""
    max_variance: float = 1.0
    """Cells whose variance exceeds this reset to unknown (m²)."""
    min_variance: float = 1e-6
    """Floor on a fused cell's variance (m²): scan noise is correlated, so precision cannot grow forever."""
    time_variance: float = 1e-4
    """Variance growth per second of a valid cell that is not observed (m²/s)."""
    enable_edge_sharpen: bool = True
    wall_height_thresh: float = 0.1
    """Edge sharpening: in one scan, a point lower than the cell's highest point by more than
    ``wall_height_thresh + mahalanobis_thresh * sigma_point`` lies on a vertical face and is dropped."""

    # -- drift compensation -------------------------------------------------------------------------------
    enable_drift_compensation: bool = True
    drift_alpha: float = 0.1
    """Fraction of the measured mean height error applied to the map per scan."""
    max_drift: float = 0.1
    """Only errors with ``|mean| < max_drift`` (m) are compensated."""
    drift_variance_thresh: float = 0.01
    """Only cells at least this confident (variance, m²) take part in the drift estimate."""
    drift_min_points: int = 100
    """Fewer confident inlier points than this: no compensation."""
    drift_min_motion: float = 0.01
    """The sensor must have moved this far (m) since the last scan ("the robot is moving")."""

    # -- visibility clearing (ray casting) ------------------------------------------------------------------
    enable_visibility_cleanup: bool = True
    max_ray_length: float = 10.0
    """Points farther than this (horizontal, m) cast no clearing ray."""
    cleanup_step: float = 0.3
    """``is_valid`` drops by this for every scan in which a ray passes below a cell; < 0.5 resets it."""
    cleanup_variance: float = 0.01
    """Added to the variance of a cell that a ray passes below (m²)."""
    cleanup_margin: float = 0.05
    """A ray must pass at least this far (m), plus ``mahalanobis_thresh`` cell sigmas, below a cell to clear it."""
    cleanup_cos_thresh: float = 0.1
    """Rays with ``|cos(ray, cell normal)|`` below this graze the surface and do not clear."""
    ray_bins_per_cell: float = 1.0
    """Azimuth bins of the polar ray table per cell of arc at ``max_ray_length``."""

    # -- time -----------------------------------------------------------------------------------------------
    default_dt: float = 0.1
    """Seconds between clouds when no stamp is given."""

    def __post_init__(self) -> None:
        GridSpec(self.resolution, self.shape)  # validates resolution and shape
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))
        for name in ("noise_factor", "initial_variance", "max_variance", "max_range", "max_ray_length", "default_dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"MapParams.{name} must be a positive finite number, got {value!r}")
        if self.max_variance >= self.initial_variance:
            raise ValueError("MapParams.max_variance must be below initial_variance (else unknown cells look valid)")

    @property
    def ray_reach(self) -> float:
        """Longest horizontal ray that can matter: ``max_ray_length``, or the window's diagonal if shorter (a cell
        farther than that from the sensor sees no ray, which only ever skips clearing)."""
        diag = math.hypot(*self.shape) * self.resolution
        return min(self.max_ray_length, diag)

    @property
    def n_azimuth(self) -> int:
        """Azimuth bins of the polar ray table (static): about one per cell of arc at :attr:`ray_reach`."""
        return max(64, int(math.ceil(2 * math.pi * self.ray_reach / self.resolution * self.ray_bins_per_cell)))

    @property
    def n_range(self) -> int:
        """Range bins (one per cell of horizontal distance) of the polar ray table (static)."""
        return int(math.ceil(self.ray_reach / self.resolution)) + 2


SCALARS = ("center_z", "stamp", "last_sensor")
"""The scalar fields packed in :attr:`MapState.scalars`: ``center_z`` (1), ``stamp`` (1), ``last_sensor`` (3)."""
_SCALAR_SLICES = {"center_z": 0, "stamp": 1, "last_sensor": slice(2, 5)}


@jdc.pytree_dataclass(init=False)
class MapState:
    """An elevation map window: named ``(H, W)`` float32 layers (rows = y, cols = x) and a few scalars.

    The layers are stored stacked, as one ``(6, H, W)`` array in :data:`LAYERS` order, and the scalars as one
    ``(5,)`` vector, so the jitted update takes and returns two buffers instead of nine (on a GPU each buffer
    costs host time per call). Read and replace them by name: ``state.elevation``,
    ``dataclasses.replace(state, elevation=e)`` and ``MapState(elevation=..., ..., origin_cell=..., center_z=...,
    stamp=..., last_sensor=..., resolution=...)`` all work.
    """

    layers: jax.Array
    """float32 ``(6, H, W)``: the layers :attr:`elevation`, :attr:`variance`, :attr:`is_valid`, :attr:`time`,
    :attr:`upper_bound`, :attr:`is_upper_bound`, stacked in that order (:data:`LAYERS`)."""
    origin_cell: jax.Array
    """int32 ``(2,)``: world lattice index ``(ix, iy)`` of cell (row 0, col 0); its corner is ``origin_cell*res``."""
    scalars: jax.Array
    """float32 ``(5,)``: :attr:`center_z`, :attr:`stamp`, :attr:`last_sensor` (x, y, z), packed (:data:`SCALARS`)."""
    resolution: jdc.Static[float]
    """Cell edge (m); static under jit (part of the tree structure)."""

    def __init__(self, layers=None, origin_cell=None, scalars=None, resolution=None, **named):
        # Plain field assignment when called with the fields (pytree unflattening, inside jit too); named layers or
        # scalars (a constructor by name, or dataclasses.replace(state, elevation=...)) are packed over the fields.
        if named:
            unknown = set(named) - set(LAYERS) - set(SCALARS)
            if unknown:
                raise TypeError(f"MapState got unexpected fields {sorted(unknown)}")
            if any(k in named for k in LAYERS):
                missing = [k for k in LAYERS if k not in named] if layers is None else []
                if missing:
                    raise TypeError(f"MapState needs every layer (or layers=), missing {missing}")
                layers = jnp.stack([jnp.asarray(named[k], jnp.float32) if k in named else layers[i]
                                    for i, k in enumerate(LAYERS)])
            if any(k in named for k in SCALARS):
                if scalars is None:
                    missing = [k for k in SCALARS if k not in named]
                    if missing:
                        raise TypeError(f"MapState needs every scalar (or scalars=), missing {missing}")
                    scalars = jnp.zeros((5,), jnp.float32)
                scalars = jnp.concatenate([
                    jnp.reshape(jnp.asarray(named.get(k, scalars[_SCALAR_SLICES[k]]), jnp.float32), (-1,))
                    for k in SCALARS])
        object.__setattr__(self, "layers", layers)
        object.__setattr__(self, "origin_cell", origin_cell)
        object.__setattr__(self, "scalars", scalars)
        object.__setattr__(self, "resolution", resolution)

    @property
    def elevation(self) -> jax.Array:
        """``(H, W)`` float32 fused height relative to ``center_z`` (m); 0 where unknown."""
        return self.layers[0]

    @property
    def variance(self) -> jax.Array:
        """``(H, W)`` float32 variance of ``elevation`` (m²); ``initial_variance`` where unknown."""
        return self.layers[1]

    @property
    def is_valid(self) -> jax.Array:
        """``(H, W)`` float32 confidence in [0, 1]; a cell is valid when ``is_valid >= 0.5``. Rays that pass below lower it."""
        return self.layers[2]

    @property
    def time(self) -> jax.Array:
        """``(H, W)`` float32 seconds since the cell was last hit by a point."""
        return self.layers[3]

    @property
    def upper_bound(self) -> jax.Array:
        """``(H, W)`` float32 m: for unknown cells crossed by a ray, the terrain is at most this high (relative to ``center_z``)."""
        return self.layers[4]

    @property
    def is_upper_bound(self) -> jax.Array:
        """``(H, W)`` float32: 1 where ``upper_bound`` holds information, else 0."""
        return self.layers[5]

    @property
    def center_z(self) -> jax.Array:
        """float32 scalar: world height that ``elevation`` is relative to."""
        return self.scalars[0]

    @property
    def stamp(self) -> jax.Array:
        """float32 scalar: time of the last cloud (s)."""
        return self.scalars[1]

    @property
    def last_sensor(self) -> jax.Array:
        """float32 ``(3,)``: world position of the sensor at the last cloud (for the "moving" test of drift)."""
        return self.scalars[2:5]

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` cells of the window (static)."""
        return tuple(self.layers.shape[1:])  # type: ignore[return-value]

    def grid(self) -> GridSpec:
        """The window as a :class:`GridSpec` (needs concrete values; not for use inside jit)."""
        ox, oy = (np.asarray(self.origin_cell, dtype=np.float64) * self.resolution).tolist()
        return GridSpec(self.resolution, self.shape, (ox, oy))

    def center_xy(self) -> jax.Array:
        """``(2,)`` float32: world x-y of the window centre (m)."""
        h, w = self.shape
        return (self.origin_cell.astype(jnp.float32) + jnp.array([w / 2, h / 2], jnp.float32)) * self.resolution

    def world_elevation(self) -> jax.Array:
        """``(H, W)`` float32 elevation in world metres (NaN where the cell is not valid)."""
        return jnp.where(self.is_valid >= 0.5, self.elevation + self.center_z, jnp.nan)

    def valid_mask(self) -> jax.Array:
        """``(H, W)`` bool: ``is_valid >= 0.5``."""
        return self.is_valid >= 0.5


def _origin_for(center_xy, resolution: float, shape: tuple[int, int]) -> np.ndarray:
    """World lattice index of cell (0, 0) for a window centred (to the nearest cell corner) on ``center_xy``."""
    h, w = shape
    c = np.floor(np.asarray(center_xy, dtype=np.float64) / resolution + 0.5).astype(np.int64)
    return np.array([c[0] - w // 2, c[1] - h // 2], dtype=np.int64)


def init_state(params: MapParams, center=(0.0, 0.0, 0.0), stamp: float = 0.0) -> MapState:
    """An empty map window of ``params.shape`` ``(H, W)`` centred on world ``center`` = ``(x, y)`` or ``(x, y, z)``
    metres (x-y snapped to the cell lattice)."""
    center = np.asarray(center, dtype=np.float64).reshape(-1)
    if center.shape not in ((2,), (3,)) or not np.isfinite(center).all():
        raise ValueError(f"init_state: center must be a finite (x, y) or (x, y, z), got {center!r}")
    origin = _origin_for(center[:2], params.resolution, params.shape)
    if np.abs(origin).max() >= 2**30:
        raise ValueError(f"init_state: center {center[:2]} is too far from the world origin for a {params.resolution} m lattice")
    h, w = params.shape
    cz = float(center[2]) if center.size == 3 else 0.0
    layers = np.zeros((len(LAYERS), h, w), np.float32)
    layers[LAYERS.index("variance")] = params.initial_variance
    return MapState(
        layers=jnp.asarray(layers),
        origin_cell=jnp.asarray(origin, jnp.int32),
        scalars=jnp.asarray(np.array([cz, stamp, center[0], center[1], cz], np.float32)),
        resolution=float(params.resolution),
    )


def _move_to(state: MapState, position: jax.Array, initial_variance: float) -> MapState:
    h, w = state.shape
    res = state.resolution
    pos = jnp.where(jnp.isfinite(position), position, 0.0)
    ok = jnp.all(jnp.isfinite(position))
    # New origin from the rounded centre cell; clip so a wild position cannot overflow int32.
    c = jnp.floor(jnp.clip(pos[:2] / res + 0.5, -(2.0**30), 2.0**30)).astype(jnp.int32)
    new_origin = c - jnp.array([w // 2, h // 2], jnp.int32)
    new_origin = jnp.where(ok, new_origin, state.origin_cell)
    dz = jnp.where(ok, pos[2] - state.center_z, 0.0)
    d = new_origin - state.origin_cell  # cells to move: (dx, dy)
    # Output cell (r, c) takes input cell (r + dy, c + dx); anything from outside the old window resets.
    rows = jnp.arange(h)[:, None] + d[1]
    cols = jnp.arange(w)[None, :] + d[0]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    rr = jnp.clip(rows, 0, h - 1)
    cc = jnp.clip(cols, 0, w - 1)

    def take(layer, fill):
        return jnp.where(inside, layer[rr, cc], jnp.float32(fill))

    layers = jnp.stack([
        take(state.elevation - dz, 0.0) * (take(state.is_valid, 0.0) >= 0.5),
        take(state.variance, initial_variance),
        take(state.is_valid, 0.0),
        take(state.time, 0.0),
        take(state.upper_bound - dz, 0.0) * take(state.is_upper_bound, 0.0),
        take(state.is_upper_bound, 0.0),
    ])
    scalars = state.scalars.at[0].add(dz)
    return MapState(layers, new_origin, scalars, res)


_move_to_jit = jax.jit(_move_to, static_argnums=(2,))


def move_to(state: MapState, position, params: MapParams | None = None) -> MapState:
    """Re-centre the window on world ``position`` = ``(3,)`` ``(x, y, z)`` metres: shift all layers by whole cells, reset the
    strips that enter, and offset heights by the change of ``z``. A non-finite position leaves the map as is
    inside jit; at this Python boundary it raises."""
    position = jnp.asarray(position, jnp.float32).reshape(-1)
    if position.shape != (3,):
        raise ValueError(f"move_to: position must be (x, y, z), got shape {position.shape}")
    if not isinstance(position, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(position))):
        raise ValueError(f"move_to: position {np.asarray(position)} is not finite")
    init_var = params.initial_variance if params is not None else MapParams.initial_variance
    return _move_to_jit(state, position, float(init_var))

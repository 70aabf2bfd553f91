"""``update(state, points, sensor_pose, params)``: fuse one point cloud into the map, jitted and deterministic.

Stages (differences from elevation_mapping_cupy's defaults are marked *ours*):

1. transform ``p = R p_s + t`` (jaxlie SE(3); the quaternion is normalised inside jit; a non-finite pose
   makes the whole cloud invalid) into the window frame (x-y relative to the window centre, z relative
   to ``center_z``);
2. validity: finite, ``min_valid_distance <= |p_s| <= max_range``, at most ``max_height_range`` and the ramp
   ``a*max(r_xy-b,0)+c`` above the sensor, inside the window;
3. point variance ``v = noise_factor * d**noise_power``;
4. drift: mean of ``z - h`` over points in confident cells, ``alpha`` of it added to the map when
   ``|mean| < max_drift``, enough points agree and the sensor moved;
5. outliers: ``|z - h| > thresh*sqrt(v_cell + v)`` (*ours*: a true Mahalanobis test; elevation_mapping_cupy compares a
   height difference with ``thresh * v_cell``, metres against m²) add ``outlier_variance`` each;
6. edge sharpening: in a cell, points far below the scan's highest point lie on a wall face and are dropped;
7. fusion (*ours*): the product of the cell's Gaussian and the Gaussians of **all** the cloud's points in
   it, ``1/v' = 1/v + sum 1/v_i``, ``h' = v' (h/v + sum z_i/v_i)``; elevation_mapping_cupy fuses each point against the
   old cell and averages, so N points shrink the variance by about one point's worth, not N-fold;
8. visibility clearing and upper bounds from a polar table of the lowest ray (:mod:`.raycast`);
9. time since last hit, variance growth of unobserved cells, reset of cells over ``max_variance``.

Determinism: every per-cell reduction is an integer max/min/add, which is exact and so independent of
point order and of the order atomics land on a GPU. Sums use fixed point relative to per-cell anchors
found in a first (max) pass: heights are quantised to 1/4096 of the cell's spread of heights in this
scan, weights to 1/4096 of the cell's largest weight. Exact for up to 2**19 points in one cell; beyond
that the cell's mean stays within its scan's [min, max] (finite, but not the weighted mean).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import jax_dataclasses as jdc
import jaxlie
import numpy as np
from jax.typing import ArrayLike

from m4jax._rotate import rotate
from m4jax.mapping.raycast import (
    INT_MIN,
    float_key,
    key_float,
    lowest_ray,
    ray_bins,
    sparse_table,
    surface_cos,
)
from m4jax.mapping.state import MapParams, MapState

QBITS = 12
QSCALE = float(1 << QBITS)


@jdc.pytree_dataclass
class UpdateInfo:
    """Counts from one update: int32 ``()`` scalars unless noted."""

    n_valid: ArrayLike
    """Points that passed the validity tests (anywhere)."""
    n_in_map: ArrayLike
    """Valid points inside the window."""
    n_fused: ArrayLike
    """Points fused into cells."""
    n_outliers: ArrayLike
    n_edge_dropped: ArrayLike
    n_hit_cells: ArrayLike
    n_cleared: ArrayLike
    """Cells a ray passed below this scan."""
    drift: ArrayLike
    """float32: height added to the map by drift compensation (m)."""


def _pose_parts(pose7: jax.Array):
    """wxyz_xyz -> (R (3,3), t (3,), ok). Total: a zero or non-finite quaternion gives identity and ok=False."""
    q, t = pose7[:4], pose7[4:]
    norm = jnp.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])  # a jnp.sum here is a GPU kernel of its own
    ok = jnp.all(jnp.isfinite(pose7)) & (norm > 1e-6) & (norm < 1e18)
    q = jnp.where(ok, q / jnp.where(ok, norm, 1.0), jnp.array([1.0, 0, 0, 0], jnp.float32))
    t = jnp.where(ok, t, 0.0)
    w, x, y, z = q[0], q[1], q[2], q[3]  # unit quaternion -> rotation matrix, as one expression (one kernel)
    rot = jnp.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]).reshape(3, 3)
    return rot, t, ok


def _point_stage(state: MapState, points: jax.Array, mask: jax.Array, pose7: jax.Array, p: MapParams):
    h, w = state.shape
    res = state.resolution
    rot, t, pose_ok = _pose_parts(pose7)
    sensor = jnp.concatenate([t[:2] - state.center_xy(), t[2:] - state.center_z])  # window frame
    pts_ok = jnp.all(jnp.isfinite(points), axis=1) & mask & pose_ok
    ps = jnp.where(pts_ok[:, None], points, 0.0)
    rel = rotate(ps, rot)  # point minus sensor, map axes (not `ps @ rot.T`: TF32 on a GPU)
    d = jnp.sqrt(jnp.sum(ps * ps, axis=1))
    pts_ok &= jnp.all(jnp.isfinite(rel), axis=1) & jnp.isfinite(d)
    rel = jnp.where(pts_ok[:, None], rel, 0.0)
    d = jnp.where(pts_ok, d, 0.0)
    r_xy = jnp.sqrt(rel[:, 0] ** 2 + rel[:, 1] ** 2)
    ramp = p.ramped_height_a * jnp.maximum(r_xy - p.ramped_height_b, 0.0) + p.ramped_height_c
    valid = (
        pts_ok
        & (d >= p.min_valid_distance)
        & (d <= p.max_range)
        & (rel[:, 2] <= p.max_height_range)
        & (rel[:, 2] <= ramp)
    )
    pm = rel + sensor
    colf = jnp.floor(jnp.clip(pm[:, 0] / res + w / 2, -1.0, w + 1.0))
    rowf = jnp.floor(jnp.clip(pm[:, 1] / res + h / 2, -1.0, h + 1.0))
    inside = (colf >= 0) & (colf < w) & (rowf >= 0) & (rowf < h)
    in_map = valid & inside
    idx = jnp.where(in_map, rowf.astype(jnp.int32) * w + colf.astype(jnp.int32), h * w)
    depth = d if p.noise_on_range else jnp.abs(ps[:, 2])
    var = jnp.maximum(p.noise_factor * depth**p.noise_power, p.min_point_variance)
    return dict(rel=(rel[:, 0], rel[:, 1], rel[:, 2]), z=pm[:, 2], idx=idx, valid=valid, in_map=in_map, var=var, r_xy=r_xy), (sensor[0], sensor[1], sensor[2]), pose_ok, t


def _at(layer: jax.Array, idx: jax.Array, fill: float) -> jax.Array:
    """``layer`` read at flat cell ``idx``; ``fill`` for the dummy index ``H*W`` (points outside the map)."""
    return layer.reshape(-1).at[idx].get(mode="fill", fill_value=fill)


def _write_in_place(*layers: jax.Array) -> jax.Array:
    """The ``(6, H, W)`` output written layer by layer in place. On the CPU a stack (a concatenate) fuses the whole
    per-cell stage, ray-table lookups included, into one loop that recomputes it for every layer (several times
    slower)."""
    out = jnp.zeros((len(layers), *layers[0].shape), jnp.float32)
    for k, layer in enumerate(layers):
        out = jax.lax.dynamic_update_slice(out, layer[None], (k, 0, 0))
    return out


def _stack(*layers: jax.Array) -> jax.Array:
    """On a GPU the same recomputation is a few microseconds, and one kernel instead of seven (a pad and six
    in-place writes) saves more: each kernel costs launch time on the device and graph time on the host."""
    return jnp.stack(layers)


def _update(layers: jax.Array, origin_cell: jax.Array, scalars: jax.Array, points: jax.Array, mask: jax.Array,
            pose7: jax.Array, stamp: jax.Array, p: MapParams, res: float, counts: bool = True):
    state = MapState(layers, origin_cell, scalars, res)
    h, w = state.shape
    hw = h * w
    res = state.resolution
    pt, sensor, pose_ok, t_world = _point_stage(state, points, mask, pose7, p)
    idx, z, var, in_map = pt["idx"], pt["z"], pt["var"], pt["in_map"]

    cell_valid = state.is_valid >= 0.5
    valid_f = _at(state.is_valid, idx, 0.0) >= 0.5
    h_f = _at(state.elevation, idx, 0.0)
    v_f = _at(state.variance, idx, p.initial_variance)

    # -- drift compensation: integer sums of quantised errors (exact, order-independent), one variadic reduce --
    err = z - h_f
    dq = 2.0**-10  # 1 mm quanta; |err| <= 0.25 m keeps the int32 sum exact up to 8M points
    conf = in_map & valid_f & (v_f < p.drift_variance_thresh) & (jnp.abs(err) <= 0.25)
    errq = jnp.where(conf, jnp.round(err / dq), 0.0).astype(jnp.int32)
    n_conf, err_sum = jax.lax.reduce(
        (conf.astype(jnp.int32), errq), (np.int32(0), np.int32(0)), lambda a, b: (a[0] + b[0], a[1] + b[1]), (0,))
    mean_err = err_sum.astype(jnp.float32) * dq / jnp.maximum(n_conf, 1).astype(jnp.float32)
    mx, my, mz = (t_world[k] - state.last_sensor[k] for k in range(3))
    moved = jnp.sqrt(mx * mx + my * my + mz * mz) >= p.drift_min_motion
    apply = (
        p.enable_drift_compensation & moved & pose_ok & (n_conf >= p.drift_min_points) & (jnp.abs(mean_err) < p.max_drift)
    )
    shift = jnp.where(apply, p.drift_alpha * mean_err, 0.0)
    elevation = jnp.where(cell_valid, state.elevation + shift, state.elevation)
    upper_bound = state.upper_bound + shift * state.is_upper_bound
    h_f = h_f + jnp.where(valid_f, shift, 0.0)

    # -- outliers (Mahalanobis against the prior) ---------------------------------------------------------
    dz_prior = z - h_f
    outlier = in_map & valid_f & (dz_prior * dz_prior > p.mahalanobis_thresh**2 * (v_f + var))
    inl = in_map & ~outlier

    # -- pass 1: per-cell anchors (max height, min height, max weight) as exact integer maxima, and in the same
    # scatter the polar table of least ray slopes (a min, written as the max of the bitwise-not keys). Points
    # that contribute nothing get an out-of-bounds index and are dropped: a shared dummy slot would serialise
    # the atomics of every padded or rejected point on one address (on a GPU, a slow scatter).
    wgt = 1.0 / var
    n_table = p.n_azimuth * p.n_range
    size1 = 3 * hw + (n_table if p.enable_visibility_cleanup else 0)
    cols = [float_key(z), float_key(-z), float_key(wgt)]
    dest = [jnp.where(inl, 3 * idx + k, size1) for k in range(3)]
    if p.enable_visibility_cleanup:
        ray_ok = pt["valid"] & (pt["r_xy"] <= p.max_ray_length)
        bins, slope_key = ray_bins(pt["rel"], ray_ok, res, p.n_azimuth, p.n_range)
        cols.append(~slope_key)  # ~k reverses the order of int32 and ~INT_MIN = INT_MAX ("no ray")
        dest.append(jnp.where(bins < n_table, 3 * hw + bins, size1))
    maxima = jnp.full((size1,), INT_MIN, jnp.int32).at[jnp.stack(dest, 1)].max(jnp.stack(cols, 1), mode="drop")
    anchors = maxima[: 3 * hw].reshape(hw, 3)
    a_pt = anchors.at[idx].get(mode="clip")  # only read where the point is an inlier (idx < H*W)
    zmax_p, zmin_p, wref_p = key_float(a_pt[:, 0]), -key_float(a_pt[:, 1]), key_float(a_pt[:, 2])

    # -- edge sharpening -------------------------------------------------------------------------------
    wall = (z < zmax_p - p.wall_height_thresh - p.mahalanobis_thresh * jnp.sqrt(var)) & p.enable_edge_sharpen
    keep = inl & ~wall

    # -- pass 2: fixed-point precision-weighted sums ---------------------------------------------------------
    zq_p = jnp.maximum(zmax_p - zmin_p, 1e-9) / QSCALE
    dzi = jnp.where(keep, jnp.clip(jnp.round((z - zmin_p) / zq_p), 0, QSCALE), 0.0).astype(jnp.int32)
    qw = jnp.where(keep, jnp.clip(jnp.round(wgt / wref_p * QSCALE), 1, QSCALE), 0.0).astype(jnp.int32)
    term = qw * dzi  # < 2**24 + 1
    keep_i = keep.astype(jnp.int32)
    vals = jnp.stack([qw, term >> QBITS, term & (int(QSCALE) - 1), keep_i, outlier.astype(jnp.int32)], axis=1)
    idx2 = jnp.where(keep | outlier, idx, hw)  # hw is out of bounds: dropped
    sums = jnp.zeros((hw, 5), jnp.int32).at[idx2].add(vals, mode="drop")

    count = sums[:, 3].reshape(h, w)
    n_out = sums[:, 4].reshape(h, w).astype(jnp.float32)
    hit = count > 0
    a_c = anchors
    zmax_c = key_float(a_c[:, 0]).reshape(h, w)
    zmin_c = -key_float(a_c[:, 1]).reshape(h, w)
    wref_c = key_float(a_c[:, 2]).reshape(h, w)
    s0 = jnp.maximum(sums[:, 0].reshape(h, w).astype(jnp.uint32).astype(jnp.float32), 1.0)
    s1 = sums[:, 1].reshape(h, w).astype(jnp.float32) * QSCALE + sums[:, 2].reshape(h, w).astype(jnp.float32)
    zq_c = jnp.maximum(zmax_c - zmin_c, 1e-9) / QSCALE
    scan_mean = jnp.where(hit, jnp.clip(zmin_c + zq_c * (s1 / s0), zmin_c, zmax_c), 0.0)
    scan_prec = jnp.where(hit, s0 / QSCALE * jnp.where(hit, wref_c, 0.0), 0.0)

    # -- fusion: product of Gaussians --------------------------------------------------------------------
    prior_prec = jnp.where(cell_valid, 1.0 / state.variance, 0.0)
    post_prec = jnp.maximum(prior_prec + scan_prec, 1e-30)
    fused_h = jnp.where(cell_valid, elevation + (scan_mean - elevation) * (scan_prec / post_prec), scan_mean)
    fused_v = jnp.maximum(1.0 / post_prec, p.min_variance)
    elevation = jnp.where(hit, fused_h, elevation)
    variance = jnp.where(hit, fused_v, state.variance) + n_out * p.outlier_variance
    is_valid = jnp.where(hit, 1.0, state.is_valid)

    # -- visibility clearing and upper bounds ---------------------------------------------------------------
    n_cleared = jnp.int32(0)
    is_ub, ub = state.is_upper_bound, upper_bound
    if p.enable_visibility_cleanup:
        least = ~maxima[3 * hw :].reshape(p.n_azimuth, p.n_range)
        table = sparse_table(least)
        has_ray, z_ray, slope, ux, uy = lowest_ray(table, sensor[:2], sensor[2], (h, w), res)
        valid_now = is_valid >= 0.5
        cos = surface_cos(elevation, valid_now, slope, ux, uy, res)
        margin = p.cleanup_margin + p.mahalanobis_thresh * jnp.sqrt(variance)
        clear = valid_now & ~hit & has_ray & (z_ray < elevation - margin) & (cos >= p.cleanup_cos_thresh)
        is_valid = jnp.where(clear, is_valid - p.cleanup_step, is_valid)
        variance = jnp.where(clear, variance + p.cleanup_variance, variance)
        n_cleared = jnp.sum(clear.astype(jnp.int32))
        unknown = (is_valid < 0.5) & ~hit
        crossed = unknown & has_ray
        ub = jnp.where(crossed, jnp.where(is_ub > 0, jnp.minimum(ub, z_ray), z_ray), ub)
        is_ub = jnp.where(crossed, 1.0, is_ub)

    # -- time, variance growth, resets -------------------------------------------------------------------
    stamp = jnp.where(jnp.isfinite(stamp), stamp, state.stamp + p.default_dt)
    dt = jnp.clip(stamp - state.stamp, 0.0, 3600.0)
    time = jnp.where(hit, 0.0, state.time + dt)
    grow = (is_valid >= 0.5) & ~hit
    variance = jnp.where(grow, variance + p.time_variance * dt, variance)
    reset = (is_valid < 0.5) | (variance > p.max_variance)
    elevation = jnp.where(reset, 0.0, elevation)
    variance = jnp.where(reset, p.initial_variance, variance)
    is_valid = jnp.where(reset, 0.0, is_valid)
    is_ub = jnp.where(reset, is_ub, 0.0)  # a valid cell needs no bound
    ub = jnp.where(is_ub > 0, ub, 0.0)

    layers = jax.lax.platform_dependent(elevation, variance, is_valid, time, ub, is_ub, cpu=_write_in_place,
                                        default=_stack)
    last_sensor = jnp.where(pose_ok, t_world, state.last_sensor)
    scalars = jnp.concatenate([state.center_z[None], stamp[None], last_sensor])
    if not counts:  # the robot's hot path: no reductions that nobody reads
        return layers, scalars, shift, ()
    n = (
        jnp.sum(pt["valid"].astype(jnp.int32)),
        jnp.sum(in_map.astype(jnp.int32)),
        jnp.sum(keep_i),
        jnp.sum(outlier.astype(jnp.int32)),
        jnp.sum((inl & wall).astype(jnp.int32)),
        jnp.sum(hit.astype(jnp.int32)),
        n_cleared,
    )
    return layers, scalars, shift, n


update_core = jax.jit(_update, static_argnames=("p", "res", "counts"))
"""The compiled update itself, on the packed state: ``update_core(state.layers, state.origin_cell, state.scalars,
points, mask, pose7, stamp, p=params, res=state.resolution, counts=...)`` -> ``(layers, scalars, drift, counts (7
scalars, or () without counts))``. Few buffers in and out (on a GPU each one costs host time per call);
:func:`update_padded` wraps the result into a :class:`MapState` and :class:`UpdateInfo`."""

_NO_COUNTS = (np.int32(0),) * 7  # host constants: no device buffers on the hot path


def update_padded(state: MapState, points: ArrayLike, mask: ArrayLike, pose7: ArrayLike, stamp: ArrayLike, p: MapParams,
                  counts: bool = True) -> tuple[MapState, UpdateInfo]:
    """The jitted core on padded arrays: ``points (N, 3)`` float32 sensor frame (m), ``mask (N,)`` bool, ``pose7
    (7,)`` float32 wxyz_xyz sensor-to-world, ``stamp ()`` float32 s (NaN = last + dt) -> ``(state, UpdateInfo)``. Static shapes; use :func:`update` for any cloud size. ``counts=False`` skips the point/cell counts
    of :class:`UpdateInfo` (they read as 0; ``drift`` is still set). Traceable, so it can sit inside a user's jit."""
    layers, scalars, drift, n = update_core(state.layers, state.origin_cell, state.scalars, points, mask, pose7, stamp,
                                            p=p, res=state.resolution, counts=counts)
    n_valid, n_in_map, n_fused, n_outliers, n_edge_dropped, n_hit_cells, n_cleared = n if counts else _NO_COUNTS
    info = UpdateInfo(n_valid, n_in_map, n_fused, n_outliers, n_edge_dropped, n_hit_cells, n_cleared, drift=drift)
    return MapState(layers, state.origin_cell, scalars, state.resolution), info


def bucket_size(n: int, smallest: int = 4096) -> int:
    """Static cloud size for ``n`` points: ``smallest`` or the next of ``2**k`` and ``1.5 * 2**k``."""
    size = smallest
    while size < n:
        size = size * 3 // 2 if size & (size - 1) == 0 else size * 4 // 3
    return size


def pose_to_wxyz_xyz(sensor_pose) -> np.ndarray:
    """A jaxlie SE3, a ``(4, 4)`` matrix or a ``(7,)`` wxyz_xyz vector -> ``(7,)`` float32 wxyz_xyz, checked
    (finite, orthonormal rotation, quaternion norm near 1) at the boundary."""
    if isinstance(sensor_pose, jaxlie.SE3):
        vec = np.asarray(sensor_pose.wxyz_xyz, dtype=np.float64)
    else:
        arr = np.asarray(sensor_pose, dtype=np.float64)
        if arr.shape == (4, 4):
            rot = arr[:3, :3]
            if not np.isfinite(arr).all():
                raise ValueError("sensor_pose matrix has non-finite entries")
            err = np.abs(rot.T @ rot - np.eye(3)).max()
            if err > 1e-3 or np.linalg.det(rot) < 0:
                raise ValueError(
                    f"sensor_pose rotation is not orthonormal (max |R^T R - I| = {err:.3g}, det {np.linalg.det(rot):.3g}); "
                    "re-orthonormalise it, e.g. jaxlie.SO3.from_matrix(R).normalize()"
                )
            vec = np.asarray(jaxlie.SE3.from_matrix(arr.astype(np.float32)).wxyz_xyz, dtype=np.float64)
        elif arr.shape == (7,):
            vec = arr
        else:
            raise ValueError(f"sensor_pose must be a jaxlie.SE3, a (4, 4) matrix or a (7,) wxyz_xyz, got shape {arr.shape}")
    if not np.isfinite(vec).all():
        raise ValueError(f"sensor_pose {vec} is not finite")
    norm = np.linalg.norm(vec[:4])
    if not (1e-3 < norm < 1e3):
        raise ValueError(f"sensor_pose quaternion has norm {norm:.3g}; expected a unit quaternion (w, x, y, z)")
    return vec.astype(np.float32)


def update(state: MapState, points, sensor_pose, params: MapParams, stamp: float | None = None, mask=None, with_info: bool = False):
    """Fuse one cloud. ``points``: ``(N, 3)`` in the sensor frame (NaN/inf rows are ignored); ``sensor_pose``:
    sensor-to-world SE(3) (jaxlie.SE3, ``(4, 4)`` or ``(7,)`` wxyz_xyz); ``stamp``: cloud time (s), default last+dt;
    ``mask``: ``(N,)`` bool, False rows ignored.

    Pads the cloud to a static bucket size (:func:`bucket_size`) so only a few shapes are ever compiled.
    Returns the new state (and :class:`UpdateInfo` when ``with_info``).
    """
    if tuple(state.shape) != tuple(params.shape) or abs(state.resolution - params.resolution) > 1e-12:
        raise ValueError(f"state is {state.shape} at {state.resolution} m but params say {params.shape} at {params.resolution} m")
    pts: jax.Array | np.ndarray = np.asarray(points, dtype=np.float32) if not isinstance(points, jax.Array) else points
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3) (x, y, z in the sensor frame), got {tuple(pts.shape)}")
    n = pts.shape[0]
    m: jax.Array | np.ndarray | None = None if mask is None else np.asarray(mask, bool).reshape(-1)
    if m is not None and m.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {m.shape}")
    pose7 = pose_to_wxyz_xyz(sensor_pose)
    if stamp is not None and not np.isfinite(stamp):
        raise ValueError(f"stamp {stamp!r} is not finite")
    # Padding rows are NaN, which the core masks exactly like mask=False, so without a user mask the mask is a
    # cached all-true device array (no per-call mask to build or transfer).
    size = bucket_size(n)
    if isinstance(pts, jax.Array):
        pts = jnp.pad(pts, ((0, size - n), (0, 0)), constant_values=np.nan)
    else:
        buf = np.empty((size, 3), np.float32)
        buf[:n] = pts
        buf[n:] = np.nan
        pts = buf
    m = _all_points(size) if m is None else np.pad(m, (0, size - n))
    st = np.float32(np.nan if stamp is None else stamp)
    new, info = update_padded(state, pts, m, pose7, st, p=params, counts=with_info)
    return (new, info) if with_info else new


@functools.lru_cache(maxsize=16)
def _all_points(size: int) -> jax.Array:
    with jax.ensure_compile_time_eval():  # a concrete array even if first asked for under a trace
        return jnp.ones((size,), bool)

"""The depth camera model (pinhole intrinsics, mount, noise law) and its height-map backend, jitted.

One model, two backends that return the same depth image for the same terrain and pose:

* :func:`render_depth` (here) ray-marches a height map: every pixel's ray advances in fixed steps of depth (a
  static step count), the first step that ends below the terrain surface (bilinear in the height map) is
  refined by bisection. ``m4jax map`` and :mod:`m4jax.mapping.simulate` use it.
* :func:`m4jax.sensors.mujoco_rays.render_depth_mujoco` casts the same rays in C MuJoCo (``mj_multiRay``). The
  closed loop uses it.

Frames: the camera's *optical* frame has z forward (depth), x right, y down (ROS/REP 103 ``_optical``).
The robot body frame has x forward, y left, z up. Mounts on the M4 are :data:`m4jax.robot.CAMERA_MOUNTS`
(:func:`robot_mount`).

Noise law (:func:`depth_sigma`): Gaussian depth noise along the optical axis with
``sigma(z) = noise_floor_m + noise_coeff * z**2``; the point moves along its own ray. The quadratic term is stereo
triangulation (``z = f B / d``, so a disparity error ``sigma_d`` gives ``sigma_z = z**2 sigma_d / (f B)``); the
defaults ``noise_coeff = 0.001 /m`` and ``noise_floor_m = 2 mm`` correspond to a RealSense D435-class camera
(50 mm baseline, ~450 px focal length at 848 px) with 0.02 px disparity noise: 3 mm at 1 m, 2.7 cm at 5 m.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np

from m4jax._rotate import rotate
from m4jax.grid import GridSpec, bilinear

# optical axes (x right, y down, z forward) expressed in the body frame (x forward, y left, z up)
_OPTICAL_IN_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclasses.dataclass(frozen=True)
class DepthCamera:
    """A pinhole depth camera. Hashable: a static argument of the jitted renderer."""

    width: int = 212
    """Pixels across (a RealSense D435 streams 848; a quarter keeps CPU simulation quick)."""
    height: int = 120
    """Pixels down (480 / 4)."""
    hfov_deg: float = 87.0
    vfov_deg: float = 58.0
    min_depth: float = 0.3
    max_depth: float = 10.0
    noise_coeff: float = 0.001
    """Quadratic term of the depth sigma ``noise_floor_m + noise_coeff * z**2`` (1/m); 0 with a zero floor: noise-free."""
    noise_floor_m: float = 0.002
    """Constant term of the depth sigma (m)."""
    march_step: float = 0.05
    """Depth step of the coarse ray march (m); thinner features than this may be missed."""
    refine_iters: int = 12

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"DepthCamera needs at least 1x1 pixels, got {self.width}x{self.height}")
        if not (0 < self.hfov_deg < 180 and 0 < self.vfov_deg < 180):
            raise ValueError("DepthCamera field of view must be in (0, 180) degrees")
        if not (0 < self.min_depth < self.max_depth) or self.march_step <= 0:
            raise ValueError("DepthCamera needs 0 < min_depth < max_depth and march_step > 0")
        if not (self.noise_coeff >= 0 and self.noise_floor_m >= 0):
            raise ValueError("DepthCamera noise_coeff and noise_floor_m must be >= 0")

    @property
    def fx(self) -> float:
        """Horizontal focal length in pixels."""
        return self.width / 2 / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def fy(self) -> float:
        """Vertical focal length in pixels."""
        return self.height / 2 / math.tan(math.radians(self.vfov_deg) / 2)

    def pixel_rays(self) -> np.ndarray:
        """``(height*width, 3)`` optical-frame rays scaled to unit depth (z = 1), row-major over pixels."""
        u = (np.arange(self.width) + 0.5 - self.width / 2) / self.fx
        v = (np.arange(self.height) + 0.5 - self.height / 2) / self.fy
        uu, vv = np.meshgrid(u, v)
        return np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1).astype(np.float32)


def depth_sigma(cam: DepthCamera, z):
    """The noise law: depth sigma (m) at depth ``z`` (m; NumPy or JAX, e.g. ``(N,)`` or ``(H, W)``) -> the same shape,
    ``noise_floor_m + noise_coeff z**2``."""
    return cam.noise_floor_m + cam.noise_coeff * z * z


def optical_in_body(pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """``(3, 3)`` rotation body <- optical of a camera looking along the body's x axis turned left by ``yaw_deg``
    and tilted down by ``pitch_deg`` (columns: optical x right, y down, z forward, in body coordinates)."""
    p, a = math.radians(pitch_deg), math.radians(yaw_deg)
    z = np.array([math.cos(p) * math.cos(a), math.cos(p) * math.sin(a), -math.sin(p)])
    x = np.array([math.sin(a), -math.cos(a), 0.0])
    return np.column_stack([x, np.cross(z, x), z])


def mount(xyz=(0.0, 0.0, 0.0), pitch_deg: float = 0.0, yaw_deg: float = 0.0, facing: str = "forward") -> jaxlie.SE3:
    """Body-to-optical transform of a camera at ``xyz`` (body frame), looking ``facing`` ("forward" or "down"),
    pitched down by ``pitch_deg`` and yawed left by ``yaw_deg``: a jaxlie SE3 (a ``(7,)`` wxyz_xyz float32)."""
    if facing == "forward":
        base = _OPTICAL_IN_BODY
    elif facing == "down":
        # optical z = body -z, optical x = body -y (right), optical y = body -x
        base = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    else:
        raise ValueError(f"facing must be 'forward' or 'down', got {facing!r}")
    tilt = jaxlie.SO3.from_z_radians(math.radians(yaw_deg)) @ jaxlie.SO3.from_y_radians(math.radians(pitch_deg))
    rot = tilt @ jaxlie.SO3.from_matrix(jnp.asarray(base, jnp.float32))
    return jaxlie.SE3.from_rotation_and_translation(rot, jnp.asarray(xyz, jnp.float32))


def robot_mount(name: str) -> jaxlie.SE3:
    """Body-to-optical pose (SE3, a ``(7,)`` wxyz_xyz) of the M4's camera ``name`` in :data:`m4jax.robot.CAMERA_MOUNTS`."""
    from m4jax.robot import CAMERA_MOUNTS

    if name not in CAMERA_MOUNTS:
        raise ValueError(f"the M4 has cameras {', '.join(CAMERA_MOUNTS)}, not {name!r}")
    xyz, pitch, yaw = CAMERA_MOUNTS[name]
    rot = jaxlie.SO3.from_matrix(jnp.asarray(optical_in_body(pitch, yaw), jnp.float32))
    return jaxlie.SE3.from_rotation_and_translation(rot, jnp.asarray(xyz, jnp.float32))


def forward_mount() -> jaxlie.SE3:
    """The M4's front camera (:data:`m4jax.robot.CAMERA_MOUNTS` ``front``: at the chassis's front face, pitched
    25 degrees down; body-to-optical SE3, a ``(7,)`` wxyz_xyz)."""
    return robot_mount("front")


def down_mount() -> jaxlie.SE3:
    """The belly camera added for flight (thesis §4.1; :data:`m4jax.robot.CAMERA_MOUNTS` ``down``), under the body
    looking straight down (body-to-optical SE3, a ``(7,)`` wxyz_xyz)."""
    return robot_mount("down")


def body_pose(x: float, y: float, z: float, yaw: float) -> jaxlie.SE3:
    """Level body-to-world pose at world ``(x, y, z)`` metres with heading ``yaw`` (rad): SE3, a ``(7,)`` wxyz_xyz."""
    return jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3.from_z_radians(yaw), jnp.asarray([x, y, z], jnp.float32))


def _surface_z(height: jax.Array, origin: jax.Array, resolution: float, x: jax.Array, y: jax.Array) -> jax.Array:
    """Height at world (x, y) (:func:`m4jax.grid.bilinear`, float32); -inf beyond the map's edge (no ground)."""
    return bilinear(height, origin, resolution, x, y, outside=-jnp.inf, xp=jnp)


def height_at(height, grid: GridSpec, x, y) -> np.ndarray:
    """The renderer's surface (bilinear between cell centres) of ``height (H, W)`` metres on ``grid`` at world
    ``x``, ``y`` (m, any equal shapes): float32 heights of that shape, NaN outside the map."""
    z = _surface_z(jnp.asarray(height, jnp.float32), jnp.asarray(grid.origin, jnp.float32), grid.resolution,
                  jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32))
    zn = np.asarray(z)
    return np.where(np.isfinite(zn), zn, np.nan)


def _render(cam: DepthCamera, resolution: float, height, origin, pose7, key):
    pose = jaxlie.SE3(pose7)
    rays = jnp.asarray(cam.pixel_rays())  # (P, 3), z = 1
    dirs = rotate(rays, pose.rotation().as_matrix())  # world direction per unit depth (no TF32 matmul on a GPU)
    o = pose.translation()
    n_steps = int(math.ceil((cam.max_depth - cam.min_depth) / cam.march_step))

    def above(t):
        p = o + dirs * t[:, None]
        return p[:, 2] > _surface_z(height, origin, resolution, p[:, 0], p[:, 1])

    p_count = rays.shape[0]
    chunk = 16  # steps evaluated together: (P, chunk) samples per scan iteration
    n_chunks = -(-n_steps // chunk)
    offsets = jnp.arange(1, chunk + 1, dtype=jnp.float32) * cam.march_step

    def march(carry, i):
        hit_t, found = carry
        t = jnp.minimum(cam.min_depth + i * chunk * cam.march_step + offsets, cam.max_depth)  # (chunk,)
        pts = o + dirs[:, None, :] * t[None, :, None]  # (P, chunk, 3)
        below = pts[..., 2] <= _surface_z(height, origin, resolution, pts[..., 0], pts[..., 1])
        first = jnp.argmax(below, axis=1)
        any_below = jnp.any(below, axis=1)
        newly = ~found & any_below
        return (jnp.where(newly, t[first], hit_t), found | newly), None

    start_above = above(jnp.full(p_count, cam.min_depth, jnp.float32))
    (t_hi, found), _ = jax.lax.scan(march, (jnp.full(p_count, cam.max_depth, jnp.float32), ~start_above),
                                    jnp.arange(n_chunks))
    found = found & start_above  # a camera inside the ground sees nothing
    t_lo = jnp.maximum(t_hi - cam.march_step, cam.min_depth)

    def bisect(carry, _):
        lo, hi = carry
        mid = 0.5 * (lo + hi)
        up = above(mid)
        return (jnp.where(up, mid, lo), jnp.where(up, hi, mid)), None

    (lo, hi), _ = jax.lax.scan(bisect, (t_lo, t_hi), None, length=cam.refine_iters)
    depth = 0.5 * (lo + hi)
    depth = depth + depth_sigma(cam, depth) * jax.random.normal(key, depth.shape)
    ok = found & (depth >= cam.min_depth) & (depth <= cam.max_depth)
    return jnp.where(ok, depth, jnp.nan).reshape(cam.height, cam.width)


_render_jit = jax.jit(_render, static_argnums=(0, 1))


def render_depth(cam: DepthCamera, height, grid: GridSpec, camera_pose: jaxlie.SE3, key) -> jax.Array:
    """Depth image ``(cam.height, cam.width)`` float32 (m along the optical axis; NaN = no return) of the height
    map ``height (H, W)`` (m) on ``grid`` seen from ``camera_pose`` (optical-to-world); ``key``: a PRNG key for the
    depth noise."""
    return _render_jit(cam, float(grid.resolution), jnp.asarray(height, jnp.float32),
                       jnp.asarray(grid.origin, jnp.float32), jnp.asarray(camera_pose.wxyz_xyz, jnp.float32), key)


def depth_to_points(cam: DepthCamera, depth: jax.Array) -> jax.Array:
    """Optical-frame points ``(height*width, 3)`` float32 (m) from a ``(height, width)`` depth image (NaN rows where there is no return)."""
    return jnp.asarray(cam.pixel_rays()) * jnp.asarray(depth).reshape(-1, 1)


def simulate_cloud(cam: DepthCamera, height, grid: GridSpec, camera_pose: jaxlie.SE3, key) -> jax.Array:
    """Sensor-frame point cloud ``(height*width, 3)`` float32 (m) of one frame of ``height (H, W)`` on ``grid``; invalid pixels are NaN."""
    return depth_to_points(cam, render_depth(cam, height, grid, camera_pose, key))

"""The MuJoCo backend of the depth camera model: the same pixels, cast as rays in C MuJoCo.

:func:`render_depth_mujoco` takes a :class:`~m4jax.sensors.camera.DepthCamera` (its pixel rays, depth range and
noise law) and an optical-to-world pose, casts every pixel's ray with ``mj_multiRay`` against the geom groups
given (by default :data:`m4jax.robot.CAMERA_GROUP`, the terrain only), and returns the depth image the height-map
backend (:func:`m4jax.sensors.camera.render_depth`) returns for the same surface: depth along the optical axis
(m), NaN where a pixel has no return inside ``[min_depth, max_depth]``, Gaussian noise of sigma
:func:`~m4jax.sensors.camera.depth_sigma` drawn from a NumPy generator (the MuJoCo backend runs on the host).
"""

from __future__ import annotations

import mujoco
import numpy as np

from m4jax.robot import CAMERA_GROUP
from m4jax.sensors.camera import DepthCamera, depth_sigma


def quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """``(4,)`` unit quaternion (w, x, y, z) of a ``(3, 3)`` rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(rotation, np.float64).reshape(-1))
    return q


def render_depth_mujoco(cam: DepthCamera, model: mujoco.MjModel, data: mujoco.MjData, rotation: np.ndarray,
                        origin: np.ndarray, rng: np.random.Generator | None = None,
                        groups: tuple[int, ...] = (CAMERA_GROUP,)) -> np.ndarray:
    """Depth image ``(cam.height, cam.width)`` float32 (m along the optical axis; NaN = no return).

    Args:
        cam: the camera's intrinsics, depth range and noise law.
        model, data: a MuJoCo model and its state (``mj_forward`` or ``mj_step`` has run, so geoms are placed).
        rotation: ``(3, 3)`` world <- optical rotation of the camera.
        origin: ``(3,)`` world position of the optical centre (m).
        rng: draws the depth noise; None: noise-free.
        groups: geom groups the rays see.
    """
    rays = cam.pixel_rays().astype(np.float64)  # (P, 3), z = 1
    norm = np.linalg.norm(rays, axis=1)
    vec = (rays / norm[:, None]) @ np.asarray(rotation, np.float64).T
    n = len(vec)
    group = np.zeros(6, np.uint8)
    group[list(groups)] = 1
    dist = np.zeros(n)
    geom = np.zeros(n, np.int32)
    # a ray's range reaches max_depth along the optical axis at |ray| * max_depth
    cutoff = float(cam.max_depth * norm.max()) + 1.0
    mujoco.mj_multiRay(model, data, np.asarray(origin, np.float64), vec.reshape(-1), group, 1, -1, geom, dist, None, n,
                       cutoff)
    hit = geom >= 0
    depth = np.where(hit, dist / norm, np.nan)
    if rng is not None and (cam.noise_coeff > 0 or cam.noise_floor_m > 0):
        noise = rng.normal(0.0, 1.0, n)
        depth = np.where(hit, depth + depth_sigma(cam, depth) * noise, np.nan)
    ok = hit & (depth >= cam.min_depth) & (depth <= cam.max_depth)
    return np.where(ok, depth, np.nan).astype(np.float32).reshape(cam.height, cam.width)

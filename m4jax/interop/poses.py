"""Pose rows and quaternion orders: one order inside m4jax, explicit orders at its edges.

Inside m4jax a pose row is jaxlie's ``wxyz_xyz``: ``(qw, qx, qy, qz, x, y, z)``, unit quaternion first, scalar
first (what :class:`jaxlie.SE3` takes). Files and messages name their order:

=============  ==================================  ==============================================
order          row                                 used by
=============  ==================================  ==============================================
``wxyz``       ``qw qx qy qz x y z``               m4jax inside; sequence ``.npz`` poses; ``--extrinsic``
``ros``        ``x y z qx qy qz qw``               ROS ``geometry_msgs/Pose`` (position, orientation xyzw)
``xyz_wxyz``   ``x y z qw qx qy qz``               the closed loop's run log (``poses``)
=============  ==================================  ==============================================

A command line that reads pose rows takes ``--pose-order ros|wxyz`` and converts at once.
"""

from __future__ import annotations

import numpy as np

POSE_ORDERS = ("wxyz", "ros", "xyz_wxyz")
"""Names of the pose-row orders :func:`to_wxyz_xyz` and :func:`from_wxyz_xyz` convert."""

_PERM = {
    # index into the foreign row for each of (qw, qx, qy, qz, x, y, z)
    "wxyz": (0, 1, 2, 3, 4, 5, 6),
    "ros": (6, 3, 4, 5, 0, 1, 2),
    "xyz_wxyz": (3, 4, 5, 6, 0, 1, 2),
}


def _check(order: str) -> tuple[int, ...]:
    if order not in _PERM:
        raise ValueError(f"unknown pose order {order!r}; choose from {', '.join(POSE_ORDERS)}")
    return _PERM[order]


def to_wxyz_xyz(rows, order: str) -> np.ndarray:
    """``(..., 7)`` float64 pose rows in m4jax's ``(qw, qx, qy, qz, x, y, z)`` from rows in ``order``.

    The quaternion is normalised; a row whose quaternion has norm below 1e-6, or any non-finite value, is a
    ValueError naming the row.
    """
    arr = np.asarray(rows, np.float64)
    if arr.shape[-1:] != (7,):
        raise ValueError(f"pose rows must have 7 numbers ({_describe(order)}), got shape {arr.shape}")
    out = arr[..., list(_check(order))]
    flat = out.reshape(-1, 7)
    bad = ~np.isfinite(flat).all(axis=1)
    norm = np.linalg.norm(flat[:, :4], axis=1)
    bad |= norm < 1e-6
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"pose row {i} ({_describe(order)}) is not finite or has a zero quaternion: {arr.reshape(-1, 7)[i].tolist()}")
    flat = flat.copy()
    flat[:, :4] /= norm[:, None]
    return flat.reshape(out.shape)


def from_wxyz_xyz(rows, order: str) -> np.ndarray:
    """``(..., 7)`` pose rows in ``order`` from m4jax's ``(qw, qx, qy, qz, x, y, z)`` (the inverse of
    :func:`to_wxyz_xyz`, without normalising)."""
    arr = np.asarray(rows, np.float64)
    perm = _check(order)
    out = np.empty_like(arr)
    out[..., list(perm)] = arr
    return out


def _describe(order: str) -> str:
    return {"wxyz": "qw qx qy qz x y z", "ros": "x y z qx qy qz qw", "xyz_wxyz": "x y z qw qx qy qz"}.get(order, order)


def yaw_quaternion_wxyz(yaw_rad) -> np.ndarray:
    """``(..., 4)`` unit quaternions ``(qw, qx, qy, qz)`` of rotations by ``yaw_rad`` about +z."""
    yaw = np.asarray(yaw_rad, np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1)

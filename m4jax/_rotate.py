"""Rotating many points by one 3 x 3 matrix in full float32, on every backend."""

from __future__ import annotations

import jax


def rotate(points: jax.Array, rot: jax.Array) -> jax.Array:
    """``points @ rot.T``: ``(N, 3)`` float32 points rotated by a ``(3, 3)`` float32 matrix, ``(N, 3)`` out.

    Written as three products and sums because a GPU runs a float32 matmul in TF32 by default (a 10-bit
    mantissa), millimetres off at 10 m. Written out, the products are exact float32 and fuse into their
    neighbours (no gemm kernel); on the CPU the result is bit-identical to the matmul."""
    return points[:, 0:1] * rot[:, 0] + points[:, 1:2] * rot[:, 1] + points[:, 2:3] * rot[:, 2]

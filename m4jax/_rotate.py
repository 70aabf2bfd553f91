"""Rotating many points by one 3 x 3 matrix in full float32, on every backend."""

from __future__ import annotations

import jax


def rotate(points: jax.Array, rot: jax.Array) -> jax.Array:
    """``points @ rot.T`` for ``(N, 3)`` points, written as three products and sums.

    A GPU runs a float32 matmul in TF32 by default (a 10-bit mantissa): measured on an H100, points within 10 m
    came out up to 7 mm off. Written out, the products are exact float32 and fuse into their neighbours (no
    gemm kernel); on the CPU the result is bit-identical to the matmul."""
    return points[:, 0:1] * rot[:, 0] + points[:, 1:2] * rot[:, 1] + points[:, 2:3] * rot[:, 2]

"""Regenerate the small recorded-data fixtures of the mapping tests (deterministic):

    /work/venv/bin/python tests/data/make_mapping_bag.py

writes ``tests/data/mapping_bag/`` (a ROS 2 sqlite3 bag: PointCloud2 on /camera/depth/points, Odometry of the
camera's optical frame on /odom) and ``tests/data/mapping_sequence.npz`` (the same frames as an npz sequence,
with the ground-truth height map), both from a simulated 64x40 depth camera driving over a smooth 4 m x 4 m
terrain.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import numpy as np

from m4jax.grid import GridSpec
from m4jax.mapping.io import Frame, write_bag, write_npz_sequence
from m4jax.sensors import DepthCamera, body_pose, forward_mount, height_at, simulate_cloud

HERE = Path(__file__).resolve().parent


def terrain() -> tuple[np.ndarray, GridSpec]:
    grid = GridSpec(0.05, (80, 80), (0.0, 0.0))
    xs, ys = grid.cell_centers()
    h = 0.15 * np.sin(1.1 * xs) * np.cos(0.9 * ys) + 0.05 * ys + 0.2 * np.exp(-((xs - 2.8) ** 2 + (ys - 2.0) ** 2) / 0.1)
    return h.astype(np.float32), grid


def main() -> None:
    height, grid = terrain()
    cam = DepthCamera(width=64, height=40, noise_coeff=0.001, max_depth=4.0)
    key = jax.random.PRNGKey(3)
    frames = []
    for i, x in enumerate(np.linspace(0.3, 1.8, 6)):
        y = 2.0
        z = float(height_at(height, grid, x, y)) + 0.2
        pose = body_pose(x, y, z, 0.0) @ forward_mount()
        key, sub = jax.random.split(key)
        pts = np.asarray(simulate_cloud(cam, height, grid, pose, sub))
        pts = pts[np.isfinite(pts).all(1)]
        frames.append(Frame(pts.astype(np.float32), np.asarray(pose.wxyz_xyz, np.float32), 100.0 + 0.2 * i))
    bag = HERE / "mapping_bag"
    if bag.exists():
        shutil.rmtree(bag)
    write_bag(bag, frames)
    write_npz_sequence(HERE / "mapping_sequence.npz", frames, height, grid)
    print(f"wrote {bag} and {HERE / 'mapping_sequence.npz'}: {len(frames)} frames, {sum(len(f.points) for f in frames)} points")


if __name__ == "__main__":
    main()

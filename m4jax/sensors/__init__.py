"""Simulated sensors: pinhole depth cameras ray-cast against a ground-truth height map (jitted)."""

from m4jax.sensors.camera import (
    DepthCamera,
    body_pose,
    depth_to_points,
    down_mount,
    forward_mount,
    height_at,
    mount,
    render_depth,
    simulate_cloud,
)

__all__ = ["DepthCamera", "body_pose", "depth_to_points", "down_mount", "forward_mount", "height_at", "mount",
           "render_depth", "simulate_cloud"]

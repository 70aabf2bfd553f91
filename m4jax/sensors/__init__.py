"""Simulated sensors: one pinhole depth camera model (intrinsics, the M4's mounts, one noise law) with two backends:
a jitted height-map ray march (here) and MuJoCo rays (:mod:`m4jax.sensors.mujoco_rays`)."""

from m4jax.sensors.camera import (
    DepthCamera,
    body_pose,
    depth_sigma,
    depth_to_points,
    down_mount,
    forward_mount,
    height_at,
    mount,
    optical_in_body,
    render_depth,
    robot_mount,
    simulate_cloud,
)

__all__ = ["DepthCamera", "body_pose", "depth_sigma", "depth_to_points", "down_mount", "forward_mount", "height_at",
           "mount", "optical_in_body", "render_depth", "robot_mount", "simulate_cloud"]

"""Interop with the robotics world: ROS messages and bags, grid maps, rasters, clouds, TF, plan and config files.

One concept per module:

* :mod:`~m4jax.interop.poses`: pose-row orders (m4jax inside: ``qw qx qy qz x y z``; ROS: ``x y z qx qy qz qw``);
* :mod:`~m4jax.interop.ros_messages`: the ROS 2 type store (plus ``grid_map_msgs``) and message helpers;
* :mod:`~m4jax.interop.bag`: rosbag2 / MCAP writer and streaming reader;
* :mod:`~m4jax.interop.gridmap`: ``grid_map_msgs/GridMap`` layers in and out;
* :mod:`~m4jax.interop.occupancy`: costmaps as ``nav_msgs/OccupancyGrid``;
* :mod:`~m4jax.interop.path_msg`: plans as ``nav_msgs/Path`` with a modes sidecar;
* :mod:`~m4jax.interop.tf`: the TF tree with interpolation;
* :mod:`~m4jax.interop.raster`: GeoTIFF / raster DEMs (``geo`` extra);
* :mod:`~m4jax.interop.clouds`: PLY and PCD clouds;
* :mod:`~m4jax.interop.planfile`: the plan file of ``plan --save`` / ``view --plan``;
* :mod:`~m4jax.interop.config`: YAML configs, elevation_mapping_cupy's keys;
* :mod:`~m4jax.interop.export`: the bags m4jax writes (a plan with its costmaps; a closed-loop run).

No module imports ``rosbags``, ``rasterio``, ``plyfile`` or ``pypcd4`` until a function needs it.
"""

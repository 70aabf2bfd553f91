"""Settings as YAML files: ``--config FILE.yaml`` fills a command's options, ``--dump-config`` prints them.

A config file is a YAML mapping of a command's option names (``resolution: 0.05``; nested sections for nested
options, e.g. ``energy: {name: thesis, fly_power_W: 80}``). Flags on the command line override the file. A key the
command does not know is an error naming it and the keys it does know.

``m4jax map`` also reads elevation_mapping_cupy's ``parameters.yaml`` (flat, or under ``<node>:
ros__parameters:``): the keys of :data:`EM_CUPY_KEYS` that mean the same thing become m4jax mapping parameters;
the keys of :data:`EM_CUPY_IGNORED` (its ROS plumbing, rates, plugins and features m4jax has no counterpart
for) are reported and skipped.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

EM_CUPY_KEYS: dict[str, str] = {
    "resolution": "resolution", "map_length": "window", "sensor_noise_factor": "params.noise_factor",
    "mahalanobis_thresh": "params.mahalanobis_thresh", "outlier_variance": "params.outlier_variance",
    "time_variance": "params.time_variance", "max_variance": "params.max_variance",
    "initial_variance": "params.initial_variance", "min_valid_distance": "params.min_valid_distance",
    "max_height_range": "params.max_height_range", "ramped_height_range_a": "params.ramped_height_a",
    "ramped_height_range_b": "params.ramped_height_b", "ramped_height_range_c": "params.ramped_height_c",
    "max_ray_length": "params.max_ray_length", "cleanup_step": "params.cleanup_step",
    "cleanup_cos_thresh": "params.cleanup_cos_thresh", "drift_compensation_alpha": "params.drift_alpha",
    "max_drift": "params.max_drift", "drift_compensation_variance_inler": "params.drift_variance_thresh",
    "min_height_drift_cnt": "params.drift_min_points", "position_noise_thresh": "params.drift_min_motion",
    "enable_edge_sharpen": "params.enable_edge_sharpen", "enable_drift_compensation": "params.enable_drift_compensation",
    "enable_visibility_cleanup": "params.enable_visibility_cleanup", "map_frame": "frame_id",
}
"""elevation_mapping_cupy key -> m4jax ``map`` option (``params.X``: the mapping parameter ``MapParams.X``)."""

EM_CUPY_IGNORED = frozenset({
    "drift_compensation_variance_inlier", "traversability_inlier", "dilation_size", "wall_num_thresh",
    "orientation_noise_thresh", "position_lowpass_alpha", "orientation_lowpass_alpha", "update_variance_fps",
    "update_pose_fps", "time_interval", "map_acquire_fps", "publish_statistics_fps", "safe_thresh", "safe_min_thresh",
    "max_unsafe_n", "overlap_clear_range_xy", "overlap_clear_range_z", "base_frame", "corrected_map_frame",
    "enable_overlap_clearance", "enable_pointcloud_publishing", "enable_drift_corrected_TF_publishing",
    "enable_normal_color", "use_chainer", "weight_file", "use_only_above_for_upper_bound", "initialize_method",
    "initialize_frame_id", "initialize_tf_offset", "dilation_size_initialize", "initialize_tf_grid_size",
    "use_initializer_at_start", "plugin_config_file", "publishers", "subscribers", "pointcloud_channel_fusions",
    "image_channel_fusions", "cleanup_variance",
})
"""elevation_mapping_cupy keys that m4jax reads and skips (no counterpart)."""


def load_yaml(path: str | os.PathLike) -> dict:
    """A YAML file's top-level mapping (``yaml.safe_load``: no Python objects), unwrapping ROS 2's
    ``<node>: {ros__parameters: {...}}``."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such config file: {path}")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a readable YAML file ({err})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a config file is a YAML mapping of option names, got a {type(data).__name__}")
    if len(data) == 1:
        (inner,) = data.values()
        if isinstance(inner, dict) and "ros__parameters" in inner:
            data = inner["ros__parameters"]
    if "ros__parameters" in data:
        data = data["ros__parameters"]
    return dict(data)


def translate_em_cupy(data: dict) -> tuple[dict, list[str]]:
    """``(m4jax options, skipped keys)`` of a mapping config: em_cupy keys are renamed (:data:`EM_CUPY_KEYS`,
    ``params.X`` into a nested ``params`` mapping), :data:`EM_CUPY_IGNORED` keys are dropped and listed; every
    other key passes through unchanged."""
    out: dict[str, Any] = {}
    skipped = []
    for k, v in data.items():
        if k in EM_CUPY_IGNORED:
            skipped.append(k)
            continue
        target = EM_CUPY_KEYS.get(k, k)
        if target.startswith("params."):
            out.setdefault("params", {})[target.split(".", 1)[1]] = v
        elif k == "params" and isinstance(v, dict):
            out.setdefault("params", {}).update(v)
        else:
            out[target] = v
    return out, skipped


def _coerce(value, current, where: str):
    """``value`` (from YAML) as the type of ``current`` (the option's default)."""
    if isinstance(current, bool) or current is None or isinstance(current, str | int | float):
        if isinstance(current, bool) and not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {value!r}")
        if isinstance(current, float) and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if isinstance(current, int) and not isinstance(current, bool) and isinstance(value, float) and value.is_integer():
            return int(value)
        return value
    if isinstance(current, Path):
        return Path(value)
    if isinstance(current, tuple) and isinstance(value, list):
        return tuple(value)
    return value


def apply(obj, data: dict, where: str = "config"):
    """A copy of dataclass ``obj`` with ``data``'s entries (nested dataclasses from nested mappings)."""
    names = {f.name: f for f in dataclasses.fields(obj)}
    changes = {}
    for key, value in data.items():
        key = str(key).replace("-", "_")
        if key not in names:
            raise ValueError(f"{where}: unknown key {key!r}; known keys are {', '.join(sorted(names))}")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current) and not isinstance(current, type):
            if not isinstance(value, dict):
                raise ValueError(f"{where}.{key} must be a mapping of {type(current).__name__} options")
            changes[key] = apply(current, value, f"{where}.{key}")
        elif isinstance(current, dict) and isinstance(value, dict):
            changes[key] = {**current, **value}
        else:
            if isinstance(value, dict | list) and not isinstance(current, tuple | dict | type(None)):
                raise ValueError(f"{where}.{key} must be a single value, got {type(value).__name__}")
            changes[key] = _coerce(value, current, f"{where}.{key}")
    return dataclasses.replace(obj, **changes)


def config_path(argv: list[str]) -> Path | None:
    """The ``--config FILE`` of an argument list (``--config=FILE`` too), or None."""
    for i, a in enumerate(argv):
        if a == "--config" and i + 1 < len(argv):
            return Path(argv[i + 1])
        if a.startswith("--config="):
            return Path(a.split("=", 1)[1])
    return None


def to_plain(obj) -> Any:
    """A dataclass (nested) as YAML-ready plain values: paths as strings, tuples as lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dump(obj, skip=("config", "dump_config")) -> str:
    """The effective configuration of a dataclass as YAML that ``--config`` reads back."""
    import yaml

    plain = {k: v for k, v in to_plain(obj).items() if k not in skip}
    return yaml.safe_dump(plain, sort_keys=False)

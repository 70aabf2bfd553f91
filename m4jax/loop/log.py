"""The run log: written incrementally and atomically, so a crash mid-run leaves a readable ``.npz``.

Layout (what ``m4jax.viewer.io.load_run`` reads, plus the loop's extras; no pickle, strings are fixed-width
unicode)::

    times (T,), poses (T, 7) x y z qw qx qy qz, modes (T,) str      one frame per log tick (10 Hz)
    tasks (T,) str                      follower task per frame (drive, morph, takeoff, fly, land, idle)
    energy_actuator_J (T,), energy_model_J (T,)   cumulative energies at each frame
    energy_groups (G,) str, energy_group_J (T, G)  cumulative measured energy per actuator group at each frame
    predicted_t (n,), predicted_J (n,)  the true-map plan's cumulative energy over its own time (its prediction)
    cloud_points (N, 3), cloud_frame (N,)          camera points (world), subsampled, with their frame
    height, resolution, origin, start, goal        the ground-truth terrain under the run
    plan_waypoints (K, 3), plan_modes (K,)         the plan on the true map from the start (the "planned" row)
    plans_waypoints (P, 3), plans_modes (P,), plans_index (P,)   every plan the loop made, concatenated
    plans_time (n,), plans_energy_J (n,)
    map_times (S,), map_height (S, H, W) float16, map_known (S, H, W) bool   map snapshots at replans (sensed)
    status str ()  "running" | "done" | "crashed: <error>";  summary_json str ()  the summary as JSON
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path


class RunRecorder:
    """Accumulates frames, clouds, plans and map snapshots; :meth:`flush` rewrites the file atomically."""

    def __init__(self, path: str | os.PathLike | None, terrain, cloud_per_frame: int = 200, seed: int = 0):
        self.path = Path(path) if path is not None else None
        self.terrain = terrain
        self.cloud_per_frame = cloud_per_frame
        self.rng = np.random.default_rng(seed + 1)
        self.times: list[float] = []
        self.poses: list[np.ndarray] = []
        self.modes: list[str] = []
        self.tasks: list[str] = []
        self.e_act: list[float] = []
        self.e_model: list[float] = []
        self.e_groups: list[list[float]] = []
        self.group_names: tuple[str, ...] = ()
        self.predicted: tuple[np.ndarray, np.ndarray] | None = None
        self.cloud: list[np.ndarray] = []
        self.cloud_frame: list[np.ndarray] = []
        self.plans: list[tuple[float, float, np.ndarray, list[str]]] = []
        self.truth_plan: tuple[np.ndarray, list[str]] | None = None
        self.maps: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.status = "running"
        self.summary: dict = {}

    def frame(self, t: float, pose7: np.ndarray, mode: str, task: str, e_act: float, e_model: float,
              e_groups: dict[str, float] | None = None) -> int:
        """Append one frame; ``e_groups`` is the meter's cumulative energy per group (J), same keys every frame."""
        if e_groups is not None:
            self.group_names = tuple(e_groups)
            self.e_groups.append([float(v) for v in e_groups.values()])
        self.times.append(float(t))
        self.poses.append(np.asarray(pose7, np.float64).copy())
        self.modes.append(mode)
        self.tasks.append(task)
        self.e_act.append(float(e_act))
        self.e_model.append(float(e_model))
        return len(self.times) - 1

    def points(self, pts: np.ndarray) -> None:
        """Attach world points to the latest frame (subsampled to ``cloud_per_frame``)."""
        if not len(self.times) or not len(pts):
            return
        if len(pts) > self.cloud_per_frame:
            pts = pts[np.sort(self.rng.choice(len(pts), self.cloud_per_frame, replace=False))]
        self.cloud.append(np.asarray(pts, np.float32))
        self.cloud_frame.append(np.full(len(pts), len(self.times) - 1, np.int32))

    def plan(self, t: float, plan) -> None:
        if plan is None or not plan.reachable:
            return
        self.plans.append((float(t), float(plan.energy_J), np.asarray(plan.waypoints, np.float32), list(plan.modes)))

    def map_snapshot(self, t: float, height: np.ndarray, known: np.ndarray) -> None:
        self.maps.append((float(t), np.asarray(height, np.float16), np.asarray(known, bool)))

    def arrays(self) -> dict:
        t = self.terrain
        a = dict(
            times=np.asarray(self.times, np.float64),
            poses=np.asarray(self.poses, np.float64).reshape(-1, 7),
            modes=np.asarray(self.modes, dtype=str).reshape(-1),
            tasks=np.asarray(self.tasks, dtype=str).reshape(-1),
            energy_actuator_J=np.asarray(self.e_act), energy_model_J=np.asarray(self.e_model),
            height=t.height, resolution=np.float64(t.grid.resolution), origin=np.asarray(t.grid.origin),
            start=np.asarray(t.start, np.float64), goal=np.asarray(t.goal, np.float64),
            status=np.asarray(self.status), summary_json=np.asarray(json.dumps(self.summary)),
        )
        if self.e_groups and len(self.e_groups) == len(self.times):
            a["energy_groups"] = np.asarray(self.group_names, dtype=str)
            a["energy_group_J"] = np.asarray(self.e_groups, np.float64).reshape(len(self.times), -1)
        if self.predicted is not None:
            a["predicted_t"], a["predicted_J"] = self.predicted
        if self.cloud:
            a["cloud_points"] = np.concatenate(self.cloud)
            a["cloud_frame"] = np.concatenate(self.cloud_frame)
        if self.truth_plan is not None:
            a["plan_waypoints"] = self.truth_plan[0]
            a["plan_modes"] = np.asarray(self.truth_plan[1], dtype=str).reshape(-1)
        if self.plans:
            a["plans_waypoints"] = np.concatenate([p[2] for p in self.plans]).reshape(-1, 3)
            a["plans_modes"] = np.asarray([m for p in self.plans for m in p[3]], dtype=str)
            a["plans_index"] = np.concatenate([np.full(len(p[2]), i, np.int32) for i, p in enumerate(self.plans)])
            a["plans_time"] = np.asarray([p[0] for p in self.plans])
            a["plans_energy_J"] = np.asarray([p[1] for p in self.plans])
        if self.maps:
            a["map_times"] = np.asarray([m[0] for m in self.maps])
            a["map_height"] = np.stack([m[1] for m in self.maps])
            a["map_known"] = np.stack([m[2] for m in self.maps])
        return a

    def flush(self) -> None:
        """Write everything so far to ``path`` as a compressed ``.npz`` at exactly that name, atomically
        (:func:`m4jax._atomic.atomic_path`: readers never see half a file)."""
        if self.path is None or not self.times:
            return
        with atomic_path(self.path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, **self.arrays())

"""The closed loop's ground score per ground posture: what the loop's planner and its path checks may drive on.

The loop scores the ground with the classical geometric score (deterministic, independent of installed net
weights; :mod:`m4jax.loop.queries`), with each posture's own limits. Drive keeps the default
:class:`~m4jax.traversability.ClassicalParams` (25 deg, 0.08 m steps). Crouch (legs splayed 45 deg, body
0.04 m lower, track 0.42 m instead of 0.22 m) passes 35 deg: in C MuJoCo label rollouts (0.4 m/s) it climbs a
35 deg ramp (0.24 m advance in the 1 s window against the rover's 0.17 m) and holds a 35 deg side slope the
rover tips on from 20 deg (docs/sim.md); its lower belly mounts less: 0.06 m steps.
"""

from __future__ import annotations

import numpy as np

from m4jax.planning.modes import EnergyModel
from m4jax.traversability import ClassicalParams, classical_traversability

CLASSICAL: dict[str, ClassicalParams] = {
    "drive": ClassicalParams(),
    "crouch": ClassicalParams(max_slope_deg=35.0, max_step_m=0.06),
}
"""Classical score limits per ground mode name; a ground mode not listed uses the drive limits."""


def ground_scores(height, resolution: float, energy: EnergyModel, source: str = "classical", closed=None) -> dict:
    """``{layer: (H, W) score}`` for every ground mode of ``energy`` on the ``(H, W)`` map ``height``, keyed by the
    mode's traversability layer: drive's by ``source`` (:func:`m4jax.loop.queries.drive_score`), every other
    posture's the classical score with that mode's :data:`CLASSICAL` limits; 0 on the ``(H, W)`` bool ``closed``
    cells."""
    from m4jax.loop.queries import drive_score
    from m4jax.planning.unknown import close_scores

    out = {}
    for m in energy.modes:
        if m.ground and m.traversability not in out:
            if m.name == "drive":
                out[m.traversability] = drive_score(height, resolution, source, closed)
            else:
                out[m.traversability] = close_scores(
                    classical_traversability(height, resolution, CLASSICAL.get(m.name, CLASSICAL["drive"])), closed)
    return out


def start_in_posture(tasks: list, posture: str, energy: EnergyModel, height=None, grid=None) -> list:
    """``tasks`` (:func:`m4jax.loop.follow.tasks_from_plan`) started from the robot's ground ``posture``.

    The planner may start in any ground mode. Where the plan's first ground segment runs in another posture than
    the robot's: if ``height`` ``(H, W)`` on ``grid`` is given and the robot's posture may drive that segment
    (:func:`forbidden_for`), the segment runs in the robot's posture (and a morph back into it right after is
    dropped), so replanning never makes the robot morph back and forth; otherwise a morph comes first, timed by the
    energy model's switch between the two postures."""
    from m4jax.loop.follow import Task
    from m4jax.loop.queries import path_blocked

    if not tasks or tasks[0].kind != "drive" or posture == "fly":
        return tasks
    want = tasks[0].to_mode or "drive"
    if want == posture:
        return tasks
    if height is not None and grid is not None:
        path = np.asarray(tasks[0].waypoints)[:, :2]
        forb = forbidden_for(height, grid.resolution, energy, posture)
        if not path_blocked(path, path[0], forb, grid, skip_m=0.0, horizon_m=np.inf):
            rest = tasks[1:]
            if rest and rest[0].kind == "morph" and rest[0].to_mode == posture:
                rest = rest[1:]
            return [Task("drive", tasks[0].waypoints, to_mode=posture), *rest]
    sw = next((s for s in energy.switches if s.src == posture and s.dst == want), None)
    return [Task("morph", duration_s=sw.time_s if sw else 2.0, to_mode=want), *tasks]


def forbidden_for(height, resolution: float, energy: EnergyModel, mode: str, source: str = "classical",
                  closed=None, margin: float = 0.0):
    """``(H, W)`` bool: cells ground mode ``mode`` may not enter on this map (its :func:`ground_scores` layer below
    the threshold minus ``margin``, inflated by the robot radius; the map's edge does not inflate): drive's is
    :func:`m4jax.loop.queries.forbidden_cells`. A mode that is not a ground mode gets drive's."""
    from m4jax.loop.queries import forbidden_cells
    from m4jax.planning.costmap import ground_forbidden
    from m4jax.planning.unknown import close_scores

    name = mode if any(m.name == mode and m.ground for m in energy.modes) else "drive"
    if name == "drive":
        return forbidden_cells(height, resolution, energy, source, closed, margin)
    score = close_scores(classical_traversability(height, resolution, CLASSICAL.get(name, CLASSICAL["drive"])), closed)
    return np.asarray(ground_forbidden(score, energy.traversability_threshold - margin,
                                       energy.robot_radius_m / resolution, edge=False))

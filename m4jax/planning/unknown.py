"""What the planner assumes about cells a map has never observed: one policy set, chosen by name.

A sensed or saved elevation map knows only some cells (``known``, the mapper's ``is_valid``). A policy says
what the others are, as Nav2's ``allow_unknown`` does for a ground robot, extended to flight:

* ``optimistic`` (default everywhere: ``m4jax plan``, ``m4jax view``, ``m4jax run``) -- unknown cells are drivable
  ground at the height of the nearest observed *drivable ground* (:func:`inpaint_ground`: never a wall's face
  or top carried into the unseen space behind it), and are scored like observed cells. Ground and flight may
  use them. The closed loop replans as its cameras see them, so this is what lets the M4 drive into space it
  has not seen yet instead of flying over everything beyond its cameras' range. Nav2: ``allow_unknown: true``.
* ``fly`` -- unknown cells are closed to ground modes (score 0, so the robot radius inflates them like any bad
  cell); flight crosses them at the height of the nearest observed cell + clearance. For a map that will not be
  updated before the robot gets there (a saved map, planned once).
* ``fly-high`` -- closed to ground modes as with ``fly``; flight crosses them at the *highest* observed height
  of the map + clearance, so no obstacle as tall as the tallest seen can hide in them.

Every policy honours an upper bound where the mapper has one (a ray passed over the cell: the terrain is at
most there), and no policy forbids flight (the planner allows flight over the whole map).

The policy acts on the planner's *inputs*: :func:`fill_heights` gives unknown cells a height and
:func:`closed_to_ground` the cells ground modes may not enter; :func:`planner_inputs` puts them together with a
traversability scorer into the ``(height, traversability)`` pair that :func:`m4jax.planning.plan` takes.
"""

from __future__ import annotations

import numpy as np

from m4jax.grid import GridSpec

POLICIES: dict[str, str] = {
    "optimistic": "unknown = drivable ground at the nearest observed ground's height (drive and fly)",
    "fly": "unknown closed to the ground; flight over it at the nearest observed height",
    "fly-high": "unknown closed to the ground; flight over it at the map's highest observed height",
}
"""Policy name -> one-line description."""
DEFAULT_POLICY = "optimistic"
"""The policy of every command unless ``--unknown`` says otherwise."""


def check_policy(name: str) -> str:
    """``name`` if it is a policy of :data:`POLICIES`, else ``ValueError`` naming the choices."""
    if name not in POLICIES:
        raise ValueError(f"unknown-cell policy must be one of {', '.join(POLICIES)}, got {name!r}")
    return name


def inpaint_nearest(height: np.ndarray, known: np.ndarray, fallback: float) -> np.ndarray:
    """``(H, W)``: unknown cells take the value of the nearest known cell (``fallback`` everywhere when none is known)."""
    if known.all():
        return height.astype(np.float32)
    if not known.any():
        return np.full(height.shape, fallback, np.float32)
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return height[idx[0], idx[1]].astype(np.float32)


def inpaint_ground(height: np.ndarray, known: np.ndarray, fallback: float, resolution: float,
                   robot_rc: tuple[int, int] | None = None, threshold: float = 0.5, rise_m: float = 0.25,
                   source_fill: float | None = None, lone_rise_m: float = 0.08) -> np.ndarray:
    """Unknown cells take the height of the nearest known cell of the robot's *drivable ground*, not of the nearest
    known cell: the sources are the known cells with classical traversability >= ``threshold`` (on the
    nearest-neighbour map) that are 8-connected to the robot's (at ``robot_rc``; every drivable known cell when
    None), or not higher than the robot's ground + ``rise_m``. A wall face, or a patch of wall top seen from below,
    is never copied into the unseen space behind it; lower ground seen beyond a drop is, so a drop-off shows up
    as a cliff in the unknown before the robot reaches it. With ``source_fill`` (the robot's ground height), the
    sources' traversability is scored on the map with the unknown cells at that height instead of on the
    nearest-neighbour map: a wall face seen only up to the cameras' height is a line of known cells that the
    nearest-neighbour map widens into a flat, "drivable" ledge (and then a plateau behind the wall, whose edges
    block the planner); against robot-level unknowns it is a step and no source. A known cell with fewer than 3
    known neighbours is a source only up to ``lone_rise_m`` above ``source_fill`` (a single low hit on a wall
    passes the step test). Broad known patches (ground, a plateau top seen from above, lower ground beyond a
    drop) keep all but their rim. The source test is the classical score whatever scores the plan: it asks
    "is this observed ground", a geometric question, and keeps the fill independent of installed weights.
    Known cells keep their value; with no drivable known cell this is :func:`inpaint_nearest`."""
    from scipy import ndimage

    from m4jax.traversability import classical_traversability

    nn = inpaint_nearest(height, known, fallback)
    if known.all() or not known.any():
        return nn
    scored = nn if source_fill is None else np.where(known, height, source_fill).astype(np.float32)
    free = known & (np.asarray(classical_traversability(scored, resolution)) >= threshold)
    if source_fill is not None:
        # A lone known cell (a ray that hit a wall face low down) passes the step test against robot-level
        # unknowns when it is lower than the step limit; it is a source only near the robot's level.
        support = ndimage.convolve(known.astype(np.int32), np.ones((3, 3), np.int32), mode="constant") - 1
        free &= (height <= source_fill + lone_rise_m) | (support >= 3)
    if not free.any():
        return nn
    if robot_rc is not None:
        labels, _ = ndimage.label(free, structure=np.ones((3, 3), bool))
        r = int(np.clip(robot_rc[0], 0, free.shape[0] - 1))
        c = int(np.clip(robot_rc[1], 0, free.shape[1] - 1))
        idx = ndimage.distance_transform_edt(~free, return_distances=False, return_indices=True)
        rr, cc = idx[0][r, c], idx[1][r, c]
        free = free & ((labels == labels[rr, cc]) | (nn <= nn[rr, cc] + rise_m))
    return np.where(known, height, inpaint_nearest(height, free, fallback)).astype(np.float32)


def fill_heights(policy: str, height, known, resolution: float, *, upper_bound=None, fallback: float | None = None,
                 ground_z: float | None = None, robot_rc: tuple[int, int] | None = None) -> np.ndarray:
    """``(H, W)`` float32 heights with every unknown cell given the policy's height (known cells unchanged).

    Args:
        policy: a name of :data:`POLICIES`.
        height: ``(H, W)`` metres; values at unknown cells are ignored (may be NaN).
        known: ``(H, W)`` bool, True where observed.
        resolution: cell edge, m.
        upper_bound: ``(H, W)`` metres the terrain is known to lie below (NaN or inf where there is none); unknown
            cells are capped by it.
        fallback: height of every cell when none is known (default 0).
        ground_z: ``optimistic`` only: the robot's ground height (inpainting sources are scored against unknown
            cells at that height, :func:`inpaint_ground`'s ``source_fill``); None: on the nearest-neighbour map.
        robot_rc: ``optimistic`` only: keep only sources connected to the robot's cell (``robot_rc`` of
            :func:`inpaint_ground`); None: every drivable observed cell.
    """
    check_policy(policy)
    known = np.asarray(known, bool)
    h = np.where(known, np.asarray(height, np.float64), 0.0)
    if known.shape != h.shape:
        raise ValueError(f"known mask has shape {known.shape}, height has {h.shape}")
    base = float(0.0 if fallback is None else fallback)
    if known.all():
        return h.astype(np.float32)
    if not known.any():
        out = np.full(h.shape, base, np.float64)
    elif policy == "optimistic":
        out = inpaint_ground(h, known, base, resolution, robot_rc, source_fill=ground_z).astype(np.float64)
    elif policy == "fly":
        out = inpaint_nearest(h, known, base).astype(np.float64)
    else:  # fly-high
        out = np.where(known, h, h[known].max())
    if upper_bound is not None:
        ub = np.asarray(upper_bound, np.float64)
        if ub.shape != h.shape:
            raise ValueError(f"upper_bound has shape {ub.shape}, height has {h.shape}")
        cap = ~known & np.isfinite(ub)
        out = np.where(cap, np.minimum(out, ub), out)
    return np.where(known, h, out).astype(np.float32)


def closed_to_ground(policy: str, known) -> np.ndarray | None:
    """``(H, W)`` bool: the cells the policy closes to ground modes (None: none, as for ``optimistic``)."""
    check_policy(policy)
    known = np.asarray(known, bool)
    if policy == "optimistic" or known.all():
        return None
    return ~known


def close_scores(scores, closed):
    """Traversability ``scores`` (one ``(H, W)`` array or a dict of them) with the ``closed`` cells set to 0."""
    if closed is None:
        return scores
    if isinstance(scores, dict):
        return {k: np.where(closed, 0.0, np.asarray(v)).astype(np.float32) for k, v in scores.items()}
    return np.where(closed, 0.0, np.asarray(scores)).astype(np.float32)


def planner_inputs(policy: str, height, known, grid: GridSpec, layers, *, source: str = "net", upper_bound=None,
                   fallback: float | None = None, ground_z: float | None = None) -> tuple[np.ndarray, dict]:
    """``(height (H, W), {layer: (H, W) score})`` for :func:`m4jax.planning.plan` on a partly known map.

    Unknown cells get the policy's heights (:func:`fill_heights`); every cell is scored on those heights by
    :func:`m4jax.traversability.default_traversability` (``source`` ``"net"`` or ``"classical"``), and the cells
    the policy closes to the ground score 0.
    """
    from m4jax.traversability import default_traversability

    h = fill_heights(policy, height, known, grid.resolution, upper_bound=upper_bound, fallback=fallback,
                     ground_z=ground_z)
    scores = {k: np.asarray(v) for k, v in default_traversability(h, grid, list(layers), source=source).items()}
    return h, close_scores(scores, closed_to_ground(policy, known))

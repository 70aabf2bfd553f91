"""The M4's escape hop: when no plan can start where it stands, fly to the nearest cell the map allows."""

from __future__ import annotations

import dataclasses

import numpy as np

from m4jax.loop.follow import Task, tasks_from_plan
from m4jax.loop.queries import forbidden_cells
from m4jax.planning import drone_plan


def escape_hop(r, s):
    """The M4's way out when no plan can start where it stands (its cell and every cell within the snap tolerance
    forbidden: high-centred on a rail it was blocked by, landed where the map now forbids): morph, fly to the
    nearest cell the map allows (at least 0.5 m away), land, morph back; the loop replans once it is done.

    ``r`` is the run (:class:`m4jax.loop.run._Run`: its map, follower, recorder), ``s`` its
    :class:`~m4jax.loop.run.LoopState`; returns the new state (``s`` itself when no hop can be planned)."""
    grid, xy = r.terrain.grid, r.world.data.qpos[:2].copy()
    h = r.mapper.height()
    closed = r.mapper.closed()
    closed = r.blocked if closed is None else (closed | r.blocked)
    ok = ~forbidden_cells(h, grid.resolution, r.energy, r.cfg.traversability, closed) & ~closed
    cand = np.argwhere(ok)
    if not len(cand):
        return s
    centres = np.asarray(grid.cell_to_world(cand), float)
    d = np.linalg.norm(centres - xy, axis=1)
    d = np.where(d < 0.5, np.inf, d)
    if not np.isfinite(d.min()):
        return s
    target = tuple(centres[int(np.argmin(d))])
    try:
        p = drone_plan(h, grid, xy, target, energy=r.plan_energy)
    except (ValueError, RuntimeError):
        return s
    if not p.reachable:
        return s
    sw = {(w.src, w.dst): w for w in r.energy.switches}
    fly = next(m.name for m in r.energy.modes if not m.ground)
    drive = r.follower.posture if r.follower.posture in {m.name for m in r.energy.modes} else "drive"
    tasks = [Task("morph", duration_s=sw[(drive, fly)].time_s, to_mode="fly"),
             *tasks_from_plan(p, r.energy, drone=True),
             Task("morph", duration_s=sw[(fly, drive)].time_s, to_mode="drive")]
    r.rec.plan(s.t, p)
    r.follower.set_tasks(tasks)
    return dataclasses.replace(s, escape_pending=True, escapes=s.escapes + 1, cur_task=None, plans=s.plans + 1)

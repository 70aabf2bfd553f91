"""A closed-loop run's summary (the dict :func:`m4jax.loop.run.run` returns and the log stores) and the plan's
energy prediction over time."""

from __future__ import annotations

import time

import numpy as np

from m4jax.loop.metrics import model_energy, path_length, plan_energy_by_mode
from m4jax.loop.outcome import cause
from m4jax.traversability import traversability_source


def predicted_curve(p) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, energy_J)`` (n,) each: a plan's cumulative energy at the ends of its segments and switches, in the
    order it executes them, from ``(0, 0)``; piecewise linear in between."""
    t, e = [0.0], [0.0]
    events = list(p.events)
    for i, seg in enumerate(p.segments):
        t.append(t[-1] + float(seg.time_s))
        e.append(e[-1] + float(seg.energy_J))
        if i < len(events):
            t.append(t[-1] + float(events[i][3]))
            e.append(e[-1] + float(events[i][2]))
    return np.asarray(t), np.asarray(e)


def summary(r, s) -> dict:
    """The summary so far of the run ``r`` (:class:`m4jax.loop.run._Run`) in state ``s`` (:class:`~m4jax.loop.run.LoopState`):
    the keys of :func:`m4jax.loop.run.run`'s result."""
    terrain, cfg, energy, world, rec, meter = r.terrain, r.cfg, r.energy, r.world, r.rec, r.meter
    truth_plan, follower = r.truth_plan, r.follower
    times = np.asarray(rec.times)
    pos = np.asarray(rec.poses).reshape(-1, 7)[:, :3]
    modes = rec.modes
    path = np.asarray(s.path_pts).reshape(-1, 3) if len(s.path_pts) == len(times) else pos
    me = model_energy(times, path, modes, energy) if len(times) else {"total_J": 0.0, "J": {}, "m": {}, "s": {}}
    xy = world.data.qpos[:2]
    R = world.rotation()
    goal_dist = float(np.hypot(*(np.asarray(terrain.goal) - xy)))
    on_ground = (follower.posture == "fly") == (cfg.robot == "drone") and follower.done
    success = bool(rec.status == "done" and follower.done and goal_dist <= cfg.goal_tol_m and R[2, 2] > 0.8 and on_ground)
    fp = s.first_plan
    out = {
        "scenario": terrain.name, "robot": cfg.robot, "map": cfg.map, "seed": cfg.seed, "status": rec.status,
        "traversability": traversability_source("drive", cfg.traversability), "unknown": cfg.unknown,
        "success": success, "goal_dist_m": round(goal_dist, 3), "time_s": round(float(s.t), 2),
        "distance_m": round(path_length(pos), 2),
        "distance_by_mode_m": {k: round(v, 2) for k, v in me["m"].items()},
        "time_by_mode_s": {k: round(v, 2) for k, v in me["s"].items()},
        "morphs": int(s.morphs),
        "energy_actuator_J": round(meter.total_J, 1),
        "energy_actuator_by_group_J": {k: round(v, 1) for k, v in meter.J.items()},
        "energy_actuator_by_mode_J": {k: round(v, 1) for k, v in meter.J_by_mode.items()},
        "power_model": meter.params.name,
        "energy_model_J": round(me["total_J"], 1),
        "energy_model_by_mode_J": {k: round(v, 1) for k, v in me["J"].items()},
        "planned": {"energy_J": round(truth_plan.energy_J, 1), "time_s": round(truth_plan.time_s, 2),
                    "length_m": round(truth_plan.length_m, 2), "switches": truth_plan.mode_switches,
                    "modes": sorted({s.mode for s in truth_plan.segments})},
        "first_loop_plan_energy_J": round(fp.energy_J, 1) if fp is not None else None,
        # predicted (the plan on the true map, in the loop's energy model) vs measured (the meter), per mode
        "predicted_J": round(truth_plan.energy_J, 1),
        "predicted_by_mode_J": {k: round(v, 1) for k, v in plan_energy_by_mode(truth_plan, r.energy).items()},
        "first_loop_plan_by_mode_J": ({k: round(v, 1) for k, v in plan_energy_by_mode(fp, r.plan_energy).items()}
                                      if fp is not None else None),
        "prediction_error_pct": (round(100.0 * (truth_plan.energy_J / meter.total_J - 1.0), 2)
                                 if meter.total_J > 0 else None),
        "plans": s.plans, "plan_failures": s.plan_failures, "invalid_replans": s.invalid_replans,
        "fly_timeouts": follower.fly_timeouts, "plans_kept": s.kept, "blocked_events": follower.blocked_events,
        "escapes": s.escapes, "unseen_blocks": s.unseen_blocks,
        "modes_used": sorted(set(modes)), "wall_s": round(time.perf_counter() - r.wall0, 1),
        "plan_wall_s": round(s.plan_wall_s, 1),
        "tipped": bool(R[2, 2] <= 0.8), "last_plan_failed": bool(s.last_failed),
        "last_plan_error": s.last_plan_error,
    }
    out["cause"] = cause(out)
    return out

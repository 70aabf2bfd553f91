"""``m4jax bench energy``: predicted (the plan's energy) vs measured (the physical meter) energy of closed-loop runs.

The 4 thesis scenarios and a seeded suite of generated worlds (:func:`m4jax.terrain.generate`, three sizes and
four feature mixes), M4 and drone, each run by :func:`m4jax.loop.run.run` on the **true** map with the default
(calibrated) energy model. Per run: the plan's energy (``predicted_J``), the meter's (``energy_actuator_J``) and
their error ``predicted / measured - 1``, also per mode; per robot: median and max |error|. Runs are independent
processes (``--workers``). Writes the ``energy-cpu`` section of BENCHMARKS.md (``--no-write``: print only).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from m4jax.grid import GridSpec
from m4jax.terrain import SCENARIOS, Terrain

SIZES_M = ((12.0, 8.0), (16.0, 12.0), (20.0, 14.0))
"""World sizes (x, y), metres, at 0.1 m cells."""
MIXES = {
    "smooth": dict(bumps=False, holes=False, steps=False, rails=False, bars=False, walls=False),
    "bumpy": dict(steps=False, rails=False, bars=False, walls=False),
    "steps": dict(bumps=False, holes=False, rails=False, bars=False, walls=True),
    "all": {},
}
"""Feature mixes of :func:`m4jax.terrain.generate`."""


def world(i: int, seed0: int = 0) -> Terrain:
    """Generated world ``i`` of the suite: size ``SIZES_M[i % 3]``, mix ``list(MIXES)[i % 4]``, seed ``seed0 + i``;
    start and goal 1.5 m inside the west and east edges, at mid-height, on a flattened 1 m pad each."""
    from m4jax.terrain.generate import generate

    sx, sy = SIZES_M[i % len(SIZES_M)]
    mix = list(MIXES)[i % len(MIXES)]
    res = 0.1
    shape = (int(sy / res), int(sx / res))
    h = generate(seed0 + i, shape, res, **MIXES[mix]).astype(np.float32)
    grid = GridSpec(res, shape)
    start, goal = (1.5, sy / 2), (sx - 1.5, sy / 2)
    x, y = grid.cell_centers()
    for p in (start, goal):  # a flat pad so the start and goal are drivable
        pad = (x - p[0]) ** 2 + (y - p[1]) ** 2 <= 0.7**2
        h[pad] = float(np.median(h[pad]))
    return Terrain(f"gen{i:02d}-{mix}-{int(sx)}x{int(sy)}", h, grid, start, goal)


WHERE = """Where it misses (predicted below measured):

* **Turning** is not in the planner's graph (it has no heading): the M4 turns on the spot at every corner of its
  path (the calibration measures 20 + 26.9 |w| W on the spot, ~63 J/rad at the 0.55 rad/s it reaches) and slows
  to 0.3 m/s before each corner, so worlds whose path bends (steps, walls, the maze) cost more than a straight
  drive of the same length; on straight paths (smooth and open worlds) the M4 is within a few percent. The
  column (measured - predicted) / turned is the unexplained energy per radian turned while driving: mostly
  above the on-the-spot 63 J/rad, so turning on the spot alone does not explain it all; the corner slow-downs,
  turning while driving on slopes (the follower's fallback, 11.6 W even at almost no yaw rate) and step edges
  (which the cell-centre graph sees as a smooth slope) are the other candidates, not separated here. Charging
  turns is the next issue's job (the calibration's `turn_spot_W` and `turn_moving_extra_W` are its numbers).
* **Flight near obstacles**: the follower keeps its altitude for 2 m past terrain it has just cleared (look-ahead,
  raise-only), lags on steep climbs and lands from there, which the planner's flight-altitude layer does not
  model; flights that cross walls (enclosure, some generated steps worlds) cost 5-20 % more than planned.
* A run that does not reach its goal is reported but left out of the statistics."""


def _one(job) -> dict:
    kind, i, robot = job
    import tempfile
    from pathlib import Path

    from m4jax.loop.run import LoopConfig, run
    from m4jax.terrain import scenario

    t = scenario(i) if kind == "scenario" else world(i)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run.npz"
        try:
            s = run(t, LoopConfig(robot=robot, map="truth"), log_path=log)
        except (ValueError, RuntimeError, FloatingPointError) as err:
            return {"world": t.name, "robot": robot, "error": f"{type(err).__name__}: {err}"[:200]}
        with np.load(log, allow_pickle=False) as d:
            q, modes = d["poses"][:, 3:7], d["modes"]
    yaw = np.arctan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2))
    dyaw = np.abs((np.diff(yaw) + np.pi) % (2 * np.pi) - np.pi)
    turned = float(dyaw[np.asarray(modes[:-1]) == "drive"].sum()) if len(yaw) > 1 else 0.0
    meas, pred = s["energy_actuator_J"], s["predicted_J"]
    return {"world": t.name, "robot": robot, "success": s["success"], "predicted_J": pred, "measured_J": meas,
            "error_pct": round(100.0 * (pred / meas - 1.0), 2) if meas else None,
            "predicted_by_mode_J": s["predicted_by_mode_J"], "measured_by_mode_J": s["energy_actuator_by_mode_J"],
            "modes": s["modes_used"], "time_s": s["time_s"], "planned_time_s": s["planned"]["time_s"],
            "drive_turned_rad": round(turned, 2),
            "wall_s": round(time.perf_counter() - t0, 1)}


def _stats(rows, robot):
    errs = [abs(r["error_pct"]) for r in rows if r["robot"] == robot and r.get("success")]
    failed = [r["world"] for r in rows if r["robot"] == robot and not r.get("success")]
    if not errs:
        return None
    return {"n": len(errs), "failed": failed, "median_abs_pct": float(np.median(errs)), "max_abs_pct": float(np.max(errs)),
            "within_10": int(sum(e <= 10 for e in errs)), "within_25": int(sum(e <= 25 for e in errs))}


def report(rows: list[dict], command: str) -> str:
    from m4jax._table import markdown_table
    from m4jax.bench._report import machine

    table = []
    for r in rows:
        if "error" in r:
            table.append((r["world"], r["robot"], "-", "-", "-", "-", "-", r["error"][:60]))
            continue
        pm, mm = r["predicted_by_mode_J"], r["measured_by_mode_J"]
        per_mode = "; ".join(f"{m} {pm.get(m, 0):.0f}/{mm.get(m, 0):.0f}" for m in ("drive", "morph", "fly")
                             if m in pm or m in mm)
        miss = r["measured_J"] - r["predicted_J"]
        per_rad = f"{miss / r['drive_turned_rad']:.0f}" if r["robot"] == "m4" and r["drive_turned_rad"] > 0.5 else "-"
        table.append((r["world"], r["robot"], "yes" if r["success"] else "NO", f"{r['predicted_J']:.0f}",
                      f"{r['measured_J']:.0f}", f"{r['error_pct']:+.1f}%", f"{r['time_s']:.1f} / {r['planned_time_s']:.1f}",
                      f"{r['drive_turned_rad']:.1f}" if r["robot"] == "m4" else "-", per_rad, per_mode))
    head = ("world", "robot", "goal", "predicted J", "measured J", "error", "time s (run / plan)",
            "turned rad (driving)", "(measured - predicted) / turned, J/rad", "per mode predicted/measured J")
    lines = [f"Machine: {machine()}", "", f"Command: {command}. Closed loop on the true map, calibrated energy "
             "model (models/energy_m4.json), physical meter. error = predicted / measured - 1.", "",
             markdown_table(list(head), table), "", WHERE, ""]
    for robot in ("m4", "drone"):
        st = _stats(rows, robot)
        if st:
            lines.append(f"* **{robot}**: {st['n']} runs that reached the goal, median |error| {st['median_abs_pct']:.1f} %, "
                         f"max {st['max_abs_pct']:.1f} %; within 10 %: {st['within_10']}, within 25 %: {st['within_25']}"
                         + (f"; did not reach the goal (not in the statistics): {', '.join(st['failed'])}" if st["failed"]
                            else "") + ".")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="m4jax bench energy", description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=20, help="generated worlds in the suite (>= 20 for the issue)")
    ap.add_argument("--no-scenarios", action="store_true", help="skip the 4 thesis scenarios")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=str, default=None, help="also write the rows to this JSON file")
    ap.add_argument("--no-write", action="store_true", help="print, do not rewrite BENCHMARKS.md")
    ap.add_argument("--from-json", type=str, default=None,
                    help="render the report from rows a run wrote with --json (no runs); the command line names it")
    a = ap.parse_args(argv)
    jobs = [] if a.no_scenarios else [("scenario", n, r) for n in SCENARIOS for r in ("m4", "drone")]
    jobs += [("world", i, r) for i in range(a.worlds) for r in ("m4", "drone")]
    rows = []
    stored = None
    if a.from_json:
        doc = json.loads(open(a.from_json).read())
        rows, jobs = (doc["rows"], []) if isinstance(doc, dict) else (doc, [])
        stored = doc.get("command") if isinstance(doc, dict) else None
    if a.workers > 1 and jobs:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(a.workers) as pool:
            for r in pool.imap(_one, jobs):
                rows.append(r)
                print(json.dumps({k: v for k, v in r.items() if not isinstance(v, dict)}), file=sys.stderr, flush=True)
    else:
        for j in jobs:
            rows.append(_one(j))
            print(json.dumps({k: v for k, v in rows[-1].items() if not isinstance(v, dict)}), file=sys.stderr, flush=True)
    command = ("m4jax bench energy " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    command_md = f"`{command}`"
    if a.from_json:
        command_md = (f"`{stored or 'm4jax bench energy'}` (its rows, rendered by "
                      f"`m4jax bench energy --from-json {a.from_json}`)")
    body = report(rows, command_md)
    print(body)
    if a.json and not a.from_json:
        from m4jax._atomic import write_text

        write_text(a.json, json.dumps({"command": command, "rows": rows}, indent=1))
    if not a.no_write:
        from m4jax.bench._report import write_section

        write_section("energy-cpu", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())

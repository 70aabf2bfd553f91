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
from pathlib import Path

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


WHERE = """Where it misses (predicted below measured; the mechanisms, measured in docs/energy.md):

* **Turning** is in the graph: the calibrated drive mode has 8 heading states and prices each 45 deg turn in
  place by the ground of its cell (the corner rollouts on an ideal plane, on tilted planes and on rough ground),
  and the follower turns in place where the plan turns. The column (measured - predicted) / turned shows the
  turning the price does not capture: re-alignments after a drift above the follower's threshold, turns that
  stall on twisted ground (two diagonal wheels carry the chassis; the follower then finishes the turn while
  driving), and the direction of a slope, which the isotropic price cannot see.
* **Step edges and rails** (steps and all mixes): the graph prices a step as the slope between two cell centres,
  while the wheels climb a vertical edge (wheel slip, stalls, the blocked-while-driving back-off and replans, each
  new plan starting with a turn).
* **Flight near obstacles**: the follower keeps its altitude for 2 m past terrain it has just cleared (look-ahead,
  raise-only), lags on steep climbs and lands from there, which the planner's flight-altitude layer does not
  model.
* A run that does not reach its goal is reported but left out of the statistics."""


def _name(job) -> str:
    """The world name of a job ``(kind, index, robot, map)``."""
    kind, i = job[0], job[1]
    if kind == "scenario":
        return str(i)
    sx, sy = SIZES_M[i % len(SIZES_M)]
    return f"gen{i:02d}-{list(MIXES)[i % len(MIXES)]}-{int(sx)}x{int(sy)}"


def _one(job) -> dict:
    kind, i, robot, map_, headings = job
    import tempfile
    from pathlib import Path

    from m4jax.loop.run import LoopConfig, run
    from m4jax.terrain import scenario

    t = scenario(i) if kind == "scenario" else world(i)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run.npz"
        try:
            from m4jax.planning.calibrated import calibrated_modes

            s = run(t, LoopConfig(robot=robot, map=map_), energy=calibrated_modes(headings=headings), log_path=log)
        except (ValueError, RuntimeError, FloatingPointError) as err:
            return {"world": t.name, "robot": robot, "map": map_, "headings": headings,
                    "error": f"{type(err).__name__}: {err}"[:200]}
        with np.load(log, allow_pickle=False) as d:
            q, modes = d["poses"][:, 3:7], d["modes"]
    yaw = np.arctan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2))
    dyaw = np.abs((np.diff(yaw) + np.pi) % (2 * np.pi) - np.pi)
    turned = float(dyaw[np.asarray(modes[:-1]) == "drive"].sum()) if len(yaw) > 1 else 0.0
    meas, truth_pred = s["energy_actuator_J"], s["predicted_J"]
    # true map: the plan is the one the robot follows; sensed map: the promise is the first plan, made on what the
    # cameras had seen at the start
    pred = truth_pred if map_ == "truth" else s["first_loop_plan_energy_J"]
    if pred is None:
        pred = float("nan")
    return {"world": t.name, "robot": robot, "map": map_, "headings": headings, "success": s["success"],
            "predicted_J": pred,
            "truth_plan_J": truth_pred, "measured_J": meas, "plans": s["plans"],
            "error_pct": round(100.0 * (pred / meas - 1.0), 2) if meas else None,
            "predicted_by_mode_J": (s["predicted_by_mode_J"] if map_ == "truth" else s["first_loop_plan_by_mode_J"]) or {},
            "measured_by_mode_J": s["energy_actuator_by_mode_J"],
            "modes": s["modes_used"], "time_s": s["time_s"], "planned_time_s": s["planned"]["time_s"],
            "drive_turned_rad": round(turned, 2),
            "wall_s": round(time.perf_counter() - t0, 1)}


def _stats(rows, robot, map_="truth"):
    errs = [abs(r["error_pct"]) for r in rows if r["robot"] == robot and r.get("map", "truth") == map_
            and r.get("success") and r.get("error_pct") is not None]
    failed = [r["world"] for r in rows if r["robot"] == robot and r.get("map", "truth") == map_ and not r.get("success")]
    if not errs:
        return None
    return {"n": len(errs), "failed": failed, "median_abs_pct": float(np.median(errs)), "max_abs_pct": float(np.max(errs)),
            "within_10": int(sum(e <= 10 for e in errs)), "within_25": int(sum(e <= 25 for e in errs))}


def decompose(sensed: dict, truth: dict) -> dict:
    """Split a sensed-map run's miss (measured - first plan) into three parts that add up to it exactly, using the
    true-map run of the same world and robot: ``exploration`` (measured sensed - measured true: replanning and the
    detours what the cameras had not seen forced), ``model`` (measured true - true-map plan: what the energy model
    misses on a known map) and ``first_plan`` (true-map plan - first sensed plan: the first plan's optimism about
    unseen terrain). J; ``replanning_share``: exploration / miss (None for a miss under 1 J)."""
    miss = sensed["measured_J"] - sensed["predicted_J"]
    parts = {"exploration_J": sensed["measured_J"] - truth["measured_J"],
             "model_J": truth["measured_J"] - truth["predicted_J"],
             "first_plan_J": truth["predicted_J"] - sensed["predicted_J"]}
    return parts | {"miss_J": miss, "replanning_share": parts["exploration_J"] / miss if abs(miss) >= 1.0 else None}


def _row(r) -> tuple:
    if "error" in r:
        return (r["world"], r["robot"], r.get("map", "truth"), "-", "-", "-", "-", "-", "-", r["error"][:60])
    pm, mm = r["predicted_by_mode_J"], r["measured_by_mode_J"]
    per_mode = "; ".join(f"{m} {pm.get(m, 0):.0f}/{mm.get(m, 0):.0f}" for m in ("drive", "morph", "fly")
                         if m in pm or m in mm)
    miss = r["measured_J"] - r["predicted_J"]
    per_rad = f"{miss / r['drive_turned_rad']:.0f}" if r["robot"] == "m4" and r["drive_turned_rad"] > 0.5 else "-"
    return (r["world"], r["robot"], r.get("map", "truth"), "yes" if r["success"] else "NO", f"{r['predicted_J']:.0f}",
            f"{r['measured_J']:.0f}", f"{r['error_pct']:+.1f}%" if r.get("error_pct") is not None else "-",
            f"{r['time_s']:.1f} / {r['planned_time_s']:.1f}",
            f"{r['drive_turned_rad']:.1f}" if r["robot"] == "m4" else "-", per_rad, per_mode)


def report(rows: list[dict], command: str) -> str:
    """The BENCHMARKS.md section of ``rows``: the run table, where the model misses, the statistics per robot and
    map, and for sensed-map runs the split of each miss (:func:`decompose`)."""
    from m4jax._table import markdown_table
    from m4jax.bench._report import machine

    head = ("world", "robot", "map", "goal", "predicted J", "measured J", "error", "time s (run / plan)",
            "turned rad (driving)", "(measured - predicted) / turned, J/rad", "per mode predicted/measured J")
    lines = [f"Machine: {machine()}", "", f"Command: {command}. Closed loop, calibrated energy model "
             "(models/energy_m4.json), physical meter. error = predicted / measured - 1. Predicted: on the true map "
             "the plan the robot follows; on the sensed map the first plan, made on what the cameras had seen at the "
             "start (the promise a user reads).", "",
             markdown_table(list(head), [_row(r) for r in rows]), "", WHERE, ""]
    for map_ in ("truth", "sensed"):
        for robot in ("m4", "drone"):
            st = _stats(rows, robot, map_)
            if st:
                lines.append(f"* **{robot}, {map_} map**: {st['n']} runs that reached the goal, median |error| "
                             f"{st['median_abs_pct']:.1f} %, max {st['max_abs_pct']:.1f} %; within 10 %: {st['within_10']}, "
                             f"within 25 %: {st['within_25']}" + (f"; did not reach the goal (not in the statistics): "
                                                                 f"{', '.join(st['failed'])}" if st["failed"] else "") + ".")
    truth = {(r["world"], r["robot"]): r for r in rows if r.get("map", "truth") == "truth" and r.get("success")}
    split = []
    for r in rows:
        t = truth.get((r["world"], r["robot"]))
        if r.get("map") == "sensed" and r.get("success") and t is not None and np.isfinite(r["predicted_J"]):
            d = decompose(r, t)
            split.append((r["world"], r["robot"], f"{d['miss_J']:.0f}", f"{d['exploration_J']:.0f}",
                          f"{d['model_J']:.0f}", f"{d['first_plan_J']:.0f}",
                          "-" if d["replanning_share"] is None else f"{100 * d['replanning_share']:.0f}%", r["plans"]))
    if split:
        lines += ["", "Sensed map: each miss (measured - first plan, J) = exploration (measured sensed - measured true: "
                  "replanning and detours) + model (measured true - true-map plan) + first plan (true-map plan - first "
                  "sensed plan: optimism about unseen terrain).", "",
                  markdown_table(["world", "robot", "miss J", "exploration J", "model J", "first plan J",
                                  "share of the miss due to replanning", "plans"], split)]
    return "\n".join(lines) + "\n"


def compare_headings(aware: list[dict], free: list[dict], source: str) -> str:
    """The M4's true-map runs planned with heading states (``aware``) beside the same tasks planned without
    (``free``, the rows of a ``--no-headings`` run): measured ground (drive) energy and the plan's ground error."""
    from m4jax._table import markdown_table

    def key(r):
        return (r["world"], r["robot"], r.get("map", "truth"))

    other = {key(r): r for r in free if r.get("success")}
    rows, pairs = [], []
    for r in aware:
        f = other.get(key(r))
        if r["robot"] != "m4" or r.get("map", "truth") != "truth" or not r.get("success") or f is None:
            continue
        ma, mf = r["measured_by_mode_J"].get("drive", 0.0), f["measured_by_mode_J"].get("drive", 0.0)
        pa, pf = r["predicted_by_mode_J"].get("drive", 0.0), f["predicted_by_mode_J"].get("drive", 0.0)
        ea = 100.0 * (pa / ma - 1.0) if ma else float("nan")
        ef = 100.0 * (pf / mf - 1.0) if mf else float("nan")
        pairs.append((ma, mf, abs(ea), abs(ef)))
        rows.append((r["world"], f"{mf:.0f}", f"{ma:.0f}", f"{100.0 * (ma / mf - 1.0):+.1f}%" if mf else "-",
                     f"{ef:+.1f}%", f"{ea:+.1f}%", f"{r['measured_J']:.0f} / {f['measured_J']:.0f}"))
    if not pairs:
        return ""
    p = np.array(pairs)
    rel = p[:, 0] / p[:, 1] - 1.0
    lower, higher = int(np.sum(rel < -0.01)), int(np.sum(rel > 0.01))
    head = ["world", "ground J, heading-free plan", "ground J, heading-aware plan", "change",
            "ground error, heading-free", "ground error, heading-aware", "total J (aware / free)"]
    return "\n".join([
        f"Heading-aware vs heading-free plans (M4, true map; heading-free rows from `{source}`, the same command with "
        "`--no-headings`). Ground J: the meter's drive energy; ground error: the plan's drive energy / measured - 1.",
        "", markdown_table(head, rows), "",
        f"* {len(pairs)} tasks both reached: ground energy with heading-aware plans lower (by more than 1 %) on "
        f"{lower}, higher on {higher}, within 1 % on {len(pairs) - lower - higher}; summed "
        f"{p[:, 0].sum():.0f} J vs {p[:, 1].sum():.0f} J ({100.0 * (p[:, 0].sum() / p[:, 1].sum() - 1.0):+.1f} %); "
        f"median |ground error| {np.nanmedian(p[:, 2]):.1f} % (aware) vs {np.nanmedian(p[:, 3]):.1f} % (free).", ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="m4jax bench energy", description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=20, help="generated worlds in the suite (>= 20 for the issue)")
    ap.add_argument("--no-scenarios", action="store_true", help="skip the 4 thesis scenarios")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--m4-only", action="store_true", help="run the M4 alone (no drone runs)")
    ap.add_argument("--compare", type=str, default=None,
                    help="rows of a --no-headings run (its --json file): add the heading-aware vs heading-free table")
    ap.add_argument("--no-headings", action="store_true",
                    help="plan with the heading-free calibrated model (drive without heading states, turns not charged)")
    ap.add_argument("--map", choices=("truth", "sensed", "both"), default="both",
                    help="the loop's map: the true terrain, what the cameras mapped, or both (the sensed-map split)")
    ap.add_argument("--json", type=str, default=None, help="also write the rows to this JSON file")
    ap.add_argument("--no-write", action="store_true", help="print, do not rewrite BENCHMARKS.md")
    ap.add_argument("--from-json", type=str, default=None,
                    help="render the report from rows a run wrote with --json (no runs); the command line names it")
    a = ap.parse_args(argv)
    maps = ("truth", "sensed") if a.map == "both" else (a.map,)
    hd = not a.no_headings
    robots = ("m4",) if a.m4_only else ("m4", "drone")
    jobs = [] if a.no_scenarios else [("scenario", n, r, m, hd) for m in maps for n in SCENARIOS for r in robots]
    jobs += [("world", i, r, m, hd) for m in maps for i in range(a.worlds) for r in robots]
    rows: list[dict] = []
    stored = None
    if a.json and not a.from_json and Path(a.json).exists():  # resume: keep the rows already run
        rows = [r for r in json.loads(Path(a.json).read_text())["rows"] if "error" not in r]
        done = {(r["world"], r["robot"], r.get("map", "truth")) for r in rows}
        jobs = [j for j in jobs if (_name(j), j[2], j[3]) not in done]
        print(f"bench energy: {len(rows)} runs in {a.json}, {len(jobs)} to run", file=sys.stderr)
    if a.from_json:
        doc = json.loads(open(a.from_json).read())
        rows, jobs = (doc["rows"], []) if isinstance(doc, dict) else (doc, [])
        stored = doc.get("command") if isinstance(doc, dict) else None
    command = ("m4jax bench energy " + " ".join(argv if argv is not None else sys.argv[1:])).strip()

    def keep(r):
        rows.append(r)
        print(json.dumps({k: v for k, v in r.items() if not isinstance(v, dict)}), file=sys.stderr, flush=True)
        if a.json:  # after every run, so an interrupted suite resumes where it stopped
            from m4jax._atomic import write_text

            write_text(a.json, json.dumps({"command": command, "rows": rows}, indent=1))

    if a.workers > 1 and jobs:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(a.workers) as pool:
            for r in pool.imap_unordered(_one, jobs):
                keep(r)
    else:
        for j in jobs:
            keep(_one(j))
    order = {(_name(j), j[2], j[3]): k for k, j in enumerate(
        ([] if a.no_scenarios else [("scenario", n, r, m, hd) for m in maps for n in SCENARIOS for r in robots])
        + [("world", i, r, m, hd) for m in maps for i in range(a.worlds) for r in robots])}
    rows.sort(key=lambda r: order.get((r["world"], r["robot"], r.get("map", "truth")), len(order)))
    command_md = f"`{command}`"
    if a.from_json:
        command_md = (f"`{stored or 'm4jax bench energy'}` (its rows, rendered by "
                      f"`m4jax bench energy --from-json {a.from_json}`)")
    body = report(rows, command_md)
    if a.compare:
        body += "\n" + compare_headings(rows, json.loads(Path(a.compare).read_text())["rows"], a.compare)
    print(body)
    if not a.no_write:
        from m4jax.bench._report import write_section

        write_section("energy-cpu", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())

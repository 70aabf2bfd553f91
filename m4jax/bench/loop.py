"""``m4jax bench loop``: how often the closed loop gets there, and at what energy, on a seeded suite of worlds.

The suite (:func:`suite`) is fixed: every tier of :data:`m4jax.loop.worlds.TIERS` (open, cluttered, walled,
enclosed goals, steps and cliffs) at every size of :data:`SIZES_M` (16 m to 50 m), :data:`SEEDS_PER_CELL` seeds
each (50 worlds). Per world the M4 and the drone each run :func:`m4jax.loop.run.run` on the **sensed** map with
the calibrated energy model and the physical meter. Per run: success and its cause
(:data:`m4jax.loop.outcome.CAUSES`: a raised exception is a ``crash``), time, distance, morphs, measured energy;
per world the M4/drone energy ratio. Worlds run in parallel processes (``--workers``). Results are appended per
run to a JSON file (``--results``, rewritten atomically after each run); a rerun skips the runs it holds, so a
stopped suite resumes. ``--quick``: two small worlds, CI-sized. Writes the ``loop-cpu`` section of BENCHMARKS.md
(``--no-write``: print only) and a figure of success and energy ratios per tier (``--png``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from m4jax.loop.worlds import TIERS, WorldSpec

SIZES_M = ((16.0, 12.0), (24.0, 16.0), (32.0, 20.0), (40.0, 25.0), (50.0, 30.0))
"""World sizes (x, y), metres, at 0.1 m cells."""
SEEDS_PER_CELL = 2
ROBOTS = ("m4", "drone")
QUICK = (WorldSpec(0, (10.0, 6.0), "open"), WorldSpec(1, (10.0, 6.0), "walled"))
"""The ``--quick`` suite."""
TARGET_SUCCESS = 0.95


def suite() -> list[WorldSpec]:
    """The full suite, tier-major: world ``k`` of a (tier, size) cell has seed ``1000 * tier + 100 * size + k``."""
    return [WorldSpec(1000 * ti + 100 * si + k, size, tier) for ti, tier in enumerate(TIERS)
            for si, size in enumerate(SIZES_M) for k in range(SEEDS_PER_CELL)]


def _key(row: dict) -> tuple[str, str]:
    return row["world"], row["robot"]


def run_one(job: tuple[dict, str]) -> dict:
    """One run of the suite: ``(WorldSpec fields, robot)`` -> its result row (a crash is a row, not a raise)."""
    fields, robot = job
    spec = WorldSpec(fields["seed"], tuple(fields["size_m"]), fields["tier"])
    from m4jax.loop.run import LoopConfig, run
    from m4jax.loop.worlds import generated_world

    t0 = time.perf_counter()
    row = {"world": spec.name, "tier": spec.tier, "size_m": list(spec.size_m), "seed": spec.seed, "robot": robot}
    try:
        s = run(generated_world(spec), LoopConfig(robot=robot, map="sensed"))
    except Exception as err:  # the benchmark counts a crash; it must not stop the suite
        return {**row, "success": False, "cause": "crash", "error": f"{type(err).__name__}: {err}"[:300],
                "wall_s": round(time.perf_counter() - t0, 1)}
    keep = ("success", "cause", "status", "goal_dist_m", "time_s", "distance_m", "morphs", "energy_actuator_J",
            "energy_actuator_by_group_J", "energy_actuator_by_mode_J", "predicted_J", "modes_used", "plans",
            "plan_failures", "fly_timeouts")
    return {**row, **{k: s[k] for k in keep}, "wall_s": round(time.perf_counter() - t0, 1)}


def load_rows(path: Path) -> list[dict]:
    """The rows a previous run appended to ``path`` ([] when there is none)."""
    if not path.exists():
        return []
    doc = json.loads(path.read_text())
    return list(doc.get("rows", []))


def save_rows(path: Path, rows: list[dict], command: str) -> None:
    """Rewrite ``path`` with every row so far, atomically."""
    from m4jax._atomic import write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps({"command": command, "rows": rows}, indent=1))


def _med(vals, nd: int = 1) -> str:
    vals = [v for v in vals if v is not None]
    return f"{np.median(vals):.{nd}f}" if vals else "-"


def ratios(rows: list[dict]) -> dict[str, float]:
    """``{world: M4 / drone measured energy}`` where both reached the goal."""
    by = {_key(r): r for r in rows}
    out = {}
    for (world, robot), r in by.items():
        d = by.get((world, "drone"))
        if robot == "m4" and r.get("success") and d and d.get("success") and d["energy_actuator_J"] > 0:
            out[world] = r["energy_actuator_J"] / d["energy_actuator_J"]
    return out


def report(rows: list[dict], command: str, worlds: list[WorldSpec]) -> str:
    """The BENCHMARKS.md section: per-tier summary, failure breakdown, per-world table, verdicts."""
    from m4jax._table import markdown_table
    from m4jax.bench._report import machine
    from m4jax.loop.outcome import CAUSES

    rat = ratios(rows)
    names = [w.name for w in worlds]
    tiers = [t for t in TIERS if any(w.tier == t for w in worlds)]
    summary = []
    for tier in [*tiers, "all"]:
        for robot in ROBOTS:
            rs = [r for r in rows if r["robot"] == robot and (tier == "all" or r["tier"] == tier)]
            if not rs:
                continue
            ok = [r for r in rs if r["success"]]
            rr = [rat[r["world"]] for r in ok if robot == "m4" and r["world"] in rat]
            summary.append((tier, robot, f"{len(ok)}/{len(rs)}", f"{100 * len(ok) / len(rs):.0f}%",
                            _med([r["time_s"] for r in ok]), _med([r["distance_m"] for r in ok]),
                            _med([r["morphs"] for r in ok]), _med([r["energy_actuator_J"] for r in ok]),
                            _med(rr, 3) if robot == "m4" else "-"))
    head = ("tier", "robot", "success", "rate", "median time s", "median dist m", "median morphs",
            "median measured J", "median M4/drone J")
    causes = [c for c in CAUSES if c != "success"]
    fails = []
    for robot in ROBOTS:
        rs = [r for r in rows if r["robot"] == robot]
        if rs:
            fails.append((robot, *(sum(r["cause"] == c for r in rs) for c in causes)))
    per_world = []
    by = {_key(r): r for r in rows}
    for name in names:
        m, d = by.get((name, "m4")), by.get((name, "drone"))
        if m is None and d is None:
            continue

        def cell(r):
            if r is None:
                return ("not run", "-", "-", "-")
            return ("yes" if r["success"] else r["cause"], f"{r.get('time_s', 0):.0f}",
                    f"{r.get('energy_actuator_J', 0):.0f}", f"{r.get('goal_dist_m', float('nan')):.1f}")

        ground = m is not None and m.get("success") and m.get("modes_used") == ["drive"]
        per_world.append((name, *cell(m), m.get("morphs", "-") if m else "-", *cell(d)[:3],
                          f"{rat[name]:.3f}" if name in rat else "-", "yes" if ground else "-"))
    wh = ("world", "M4", "M4 s", "M4 J", "M4 to goal m", "M4 morphs", "drone", "drone s", "drone J", "M4/drone J",
          "M4 ground only")
    m4 = [r for r in rows if r["robot"] == "m4"]
    m4_ok = sum(r["success"] for r in m4)
    crashes = sum(r["cause"] == "crash" for r in rows)
    above = [w for w, v in rat.items() if v >= 1.0 and by[(w, "m4")].get("modes_used") == ["drive"]]
    done = len({r["world"] for r in rows})
    lines = [
        f"Machine: {machine()}", "",
        f"Command: {command}. {done} of {len(names)} worlds run; each: M4 and drone, sensed map (cameras -> "
        "mapper -> optimistic unknowns), calibrated energy model (models/energy_m4.json), physical meter. Times are "
        "simulated seconds (the machine's load does not enter them). Causes: docs/loop.md (Navigation benchmark).",
        "",
        markdown_table(list(head), summary), "",
        "Failures by cause:", "",
        markdown_table(["robot", *causes], fails), "",
        markdown_table(list(wh), per_world), "",
        f"* M4 success {m4_ok}/{len(m4)} ({100 * m4_ok / max(len(m4), 1):.0f} %; target >= {100 * TARGET_SUCCESS:.0f} "
        f"% on the full suite of >= 50 worlds): {'met' if m4 and m4_ok >= TARGET_SUCCESS * len(m4) else 'NOT met'}"
        f"{'' if done >= 50 else ' (partial suite)'}.",
        f"* Crashes: {crashes} (target 0).",
        f"* M4 below the drone in measured energy wherever both succeed and the M4 stays on the ground: "
        f"{'yes' if not above else 'NO, not on ' + ', '.join(above)} "
        f"({sum(by[(w, 'm4')].get('modes_used') == ['drive'] for w in rat)} such worlds).",
    ]
    return "\n".join(lines) + "\n"


def draw(png: Path, rows: list[dict]) -> Path:
    """Success rate per tier (M4, drone) and the M4/drone energy ratio per world by tier (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from m4jax._atomic import atomic_path

    rat = ratios(rows)
    tiers = [t for t in TIERS if any(r["tier"] == t for r in rows)]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    x = np.arange(len(tiers))
    for k, (robot, colour) in enumerate((("m4", "#7b2cbf"), ("drone", "#1d4ed8"))):
        rate = [np.mean([r["success"] for r in rows if r["tier"] == t and r["robot"] == robot] or [np.nan]) for t in tiers]
        a.bar(x + (k - 0.5) * 0.38, np.asarray(rate) * 100, 0.38, color=colour, label=robot)
    a.axhline(100 * TARGET_SUCCESS, color="k", ls="--", lw=1, label=f"target {100 * TARGET_SUCCESS:.0f} % (M4)")
    a.set_xticks(x, tiers)
    a.set_ylabel("success %")
    a.set_ylim(0, 105)
    a.set_title("success per tier (sensed map)")
    a.legend(fontsize=8, loc="lower left")
    tier_of = {r["world"]: r["tier"] for r in rows}
    ground = {r["world"] for r in rows if r["robot"] == "m4" and r.get("modes_used") == ["drive"]}
    for i, t in enumerate(tiers):
        ws = [w for w in rat if tier_of[w] == t]
        jitter = np.linspace(-0.15, 0.15, max(len(ws), 1))[: len(ws)]
        b.scatter(i + jitter, [rat[w] for w in ws], c=["#7b2cbf" if w in ground else "#2a9d8f" for w in ws], s=22)
    b.axhline(1.0, color="k", ls="--", lw=1)
    b.set_yscale("log")
    b.set_xticks(np.arange(len(tiers)), tiers)
    b.set_ylabel("M4 / drone measured energy")
    b.set_title("energy ratio per world (purple: M4 drove only; teal: M4 flew too)")
    with atomic_path(png, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return png


def main(argv: list[str] | None = None) -> int:
    """``m4jax bench loop [--quick] [--workers N] [--results FILE] [--worlds N] [--no-write] [--png FILE]``."""
    ap = argparse.ArgumentParser(prog="m4jax bench loop", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two small worlds (CI-sized)")
    ap.add_argument("--worlds", type=int, default=None, help="run only the first N worlds of the suite")
    ap.add_argument("--tiers", type=str, default=None, help="comma list of tiers to run (default: all)")
    ap.add_argument("--max-size", type=float, default=None, help="run only worlds whose longer side is at most this (m)")
    ap.add_argument("--workers", type=int, default=2, help="parallel processes (one run each)")
    ap.add_argument("--results", type=Path, default=None,
                    help="JSON file of rows, appended per run and read back on a rerun (default out/bench_loop/"
                         "results.json, quick_results.json with --quick)")
    ap.add_argument("--png", type=Path, default=Path("out/bench_loop/suite.png"))
    ap.add_argument("--no-write", action="store_true", help="print, do not rewrite BENCHMARKS.md")
    ap.add_argument("--no-run", action="store_true", help="run nothing: report the rows the results file holds")
    a = ap.parse_args(argv)
    worlds = list(QUICK) if a.quick else suite()
    if a.tiers:
        want = [t.strip() for t in a.tiers.split(",") if t.strip()]
        bad = [t for t in want if t not in TIERS]
        if bad:
            print(f"m4jax bench loop: unknown tier(s) {bad}; choose from {', '.join(TIERS)}", file=sys.stderr)
            return 2
        worlds = [w for w in worlds if w.tier in want]
    if a.max_size is not None:
        worlds = [w for w in worlds if max(w.size_m) <= a.max_size]
    if a.worlds is not None:
        worlds = worlds[: a.worlds]
    results = a.results or Path("out/bench_loop") / ("quick_results.json" if a.quick else "results.json")
    command = ("m4jax bench loop " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    rows = load_rows(results)
    done = {_key(r) for r in rows}
    jobs = [({"seed": w.seed, "size_m": list(w.size_m), "tier": w.tier}, robot) for w in worlds for robot in ROBOTS
            if (w.name, robot) not in done and not a.no_run]
    if rows:
        print(f"[bench loop] {results}: {len(rows)} runs done, {len(jobs)} to go", file=sys.stderr, flush=True)

    def take(row: dict) -> None:
        rows.append(row)
        save_rows(results, rows, command)
        print(json.dumps({k: v for k, v in row.items() if not isinstance(v, (dict, list))}), file=sys.stderr, flush=True)

    if a.workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(a.workers, maxtasksperchild=4) as pool:
            for row in pool.imap_unordered(run_one, jobs):
                take(row)
    else:
        for job in jobs:
            take(run_one(job))
    names = {w.name for w in worlds}
    rows_here = [r for r in rows if r["world"] in names]
    body = report(rows_here, f"`{command}`", worlds)
    print(body)
    if a.png:
        draw(a.png, rows_here)
    if not a.no_write:
        from m4jax.bench._report import write_section

        write_section("loop-cpu", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Seeded fuzz of m4jax's boundaries: every case ends ``ok``, ``error`` (clean) or ``BAD``.

Targets: :func:`m4jax.planning.plan` (energy numbers, heights, shapes, resolutions, starts and goals, costmap
presets, mode sets), the mapping :func:`m4jax.mapping.update`, and the height-map loader on corrupted files.

- ``ok``: the call returned, and its answer checks out against an independent reference: a plan's value at
  the start equals scipy's Dijkstra on the graph it solved (relative 1e-4, same reachability), its reported
  graph cost equals that value, and a height offset of the whole map leaves the energy-costmap answer unchanged;
  a map update keeps every layer finite.
- ``error``: a ``ValueError`` / ``KeyError`` / ``FileNotFoundError`` raised by m4jax's own code (the raising
  frame is in the package), with a message.
- ``BAD``: anything else: another exception type, an error raised from inside numpy/JAX (a message the user
  cannot act on), a wrong answer, or a case slower than ``--slow-s``.

Usage: ``python tools/fuzz.py --cases 10000 --seed 1`` prints a table per target and every BAD case with its
repro, and exits 1 if any case is BAD. Shapes come from a small fixed set so compiles are shared.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import math
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's m4jax, not an installed one

SHAPES = ((24, 32), (32, 32), (18, 40))
CLEAN = (ValueError, KeyError, FileNotFoundError)


@dataclasses.dataclass
class Case:
    target: str
    seed: int
    desc: str
    outcome: str = ""
    detail: str = ""
    seconds: float = 0.0


def _raised_by_us(err: BaseException) -> bool:
    tb = traceback.extract_tb(err.__traceback__)
    return bool(tb) and "/m4jax/" in tb[-1].filename.replace("\\", "/")


def _classify(case: Case, fn, slow_s: float) -> Case:
    t0 = time.perf_counter()
    try:
        problem = fn()
        case.outcome, case.detail = ("BAD", problem) if problem else ("ok", "")
    except CLEAN as err:
        clean = _raised_by_us(err) and str(err).strip()
        case.outcome = "error" if clean else "BAD"
        case.detail = f"{type(err).__name__}: {err}"[:300]
    except SystemExit as err:  # a CLI's usage error
        case.outcome, case.detail = ("error", f"SystemExit {err.code}") if err.code not in (0, None) else ("ok", "")
    except Exception as err:
        case.outcome, case.detail = "BAD", f"{type(err).__name__}: {err}"[:300]
    case.seconds = time.perf_counter() - t0
    if case.seconds > slow_s and case.outcome != "BAD":
        case.outcome, case.detail = "BAD", f"took {case.seconds:.1f} s (> {slow_s} s): {case.detail}"
    return case


# ------------------------------------------------------------------------------------------------ plan


def _terrain(rng, shape):
    h, w = shape
    kind = rng.choice(["flat", "bumps", "wall", "pit", "noise"])
    z = np.zeros(shape, np.float64)
    if kind == "bumps":
        yy, xx = np.mgrid[0:h, 0:w]
        for _ in range(3):
            cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(1, 4)
            z += rng.uniform(0.05, 0.6) * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))
    elif kind == "wall":
        z[:, w // 2] = rng.choice([0.3, 1.0, 3.0, 50.0])
    elif kind == "pit":
        z[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3] = -rng.choice([0.3, 2.0])
    elif kind == "noise":
        z = rng.normal(0, rng.choice([0.01, 0.05, 0.2]), shape)
    return z, kind


GOOD = {"drive_W": 1.0, "fly_W": 60.0, "speed_mps": 1.0, "morph_W": 30.0, "morph_s": 5.0, "climb_efficiency": 0.5,
        "clearance_m": 0.5, "robot_radius_m": 0.15}
ODD = {"drive_W": [1e-3, 1e4], "fly_W": [1e-3, 1e5], "speed_mps": [1e-3, 1e3], "morph_W": [1e-3, 1e5],
       "morph_s": [1e-3, 1e4], "climb_efficiency": [0.0, 1.0], "clearance_m": [0.0, 3.0, 100.0],
       "robot_radius_m": [0.0, 0.1, 1.0, 100.0]}
"""Legal but extreme values of each energy number; the illegal ones are 0, -1, inf and nan."""


def _energy_kw(rng) -> dict:
    kw = dict(GOOD)
    for name in kw:
        roll = rng.random()
        if roll < 0.06:
            kw[name] = float(rng.choice([0.0, -1.0, math.inf, math.nan]))
        elif roll < 0.18:
            kw[name] = float(rng.choice(ODD[name]))
    return kw


def _plan_case(rng):
    from m4jax.grid import GridSpec

    shape = SHAPES[rng.integers(len(SHAPES))]
    height, kind = _terrain(rng, shape)
    res = float(rng.choice([0.1] * 12 + [0.05, 0.5, 0.0, -0.1, math.nan, 1e-30, 1e30]))
    mutate = rng.choice(["none"] * 14 + ["nan", "inf", "offset", "huge", "1d", "3d", "empty", "int", "bool"])
    if mutate == "nan":
        height[rng.integers(shape[0]), rng.integers(shape[1])] = np.nan
    elif mutate == "inf":
        height[0, 0] = np.inf
    elif mutate == "offset":
        height = height + rng.choice([-10.0, 100.0, -1e3])
    elif mutate == "huge":
        height[rng.integers(shape[0]), rng.integers(shape[1])] = 1e10
    elif mutate == "1d":
        height = height[0]
    elif mutate == "3d":
        height = height[None]
    elif mutate == "empty":
        height = np.zeros((0, 4))
    elif mutate == "int":
        height = (height * 10).astype(np.int32)
    elif mutate == "bool":
        height = height > 0.1
    energy_kw = _energy_kw(rng)
    cell = res if math.isfinite(res) and 1e-4 <= res <= 1e4 else 0.1
    extent = (shape[1] * cell, shape[0] * cell)

    def point():
        k = rng.choice(["in"] * 14 + ["out", "nan", "edge"])
        if k == "in":
            return (float(rng.uniform(0, extent[0])), float(rng.uniform(0, extent[1])))
        if k == "out":
            return (extent[0] + 5.0, -3.0)
        if k == "nan":
            return (math.nan, 1.0)
        return (0.0, 0.0)

    start, goal = point(), point()
    costmap = str(rng.choice(["energy", "energy", "thesis"]))
    modes = str(rng.choice(["drive,fly", "drive,fly", "fly", "drive"]))
    snap = float(rng.choice([0.0, 0.0, 0.5, 5.0]))
    desc = (f"shape={shape} terrain={kind} res={res} mutate={mutate} energy={energy_kw} start={start} goal={goal} "
            f"costmap={costmap} modes={modes} snap={snap}")

    def run():
        from m4jax.planning import plan, thesis_modes

        grid = GridSpec(res, np.shape(height) if np.ndim(height) == 2 else (1, 1))
        energy = thesis_modes(**energy_kw).restrict(tuple(modes.split(",")))
        p = plan(height, grid, start, goal, energy=energy, costmap=costmap, snap_tolerance_m=snap)
        problem = _check_plan(p, energy)
        if problem or costmap != "energy" or not p.reachable:
            return problem
        q = plan(np.asarray(height, np.float64) + 7.0, grid, start, goal, energy=energy, costmap=costmap,
                 snap_tolerance_m=snap)
        if not q.reachable or not math.isclose(q.graph_cost_J, p.graph_cost_J, rel_tol=1e-4, abs_tol=1e-3):
            return f"a +7 m height offset changed the answer: {p.graph_cost_J} J -> {q.graph_cost_J} J"
        return None

    return desc, run


def _check_plan(p, energy) -> str | None:
    from m4jax.planning.reference import dijkstra_value

    move, switch = np.asarray(p.graph.move), np.asarray(p.graph.switch)
    goal_modes = [i for i, m in enumerate(energy.modes) if m.ground or not energy.ground_goal]
    ref = dijkstra_value(move, switch, tuple(p.goal_rc), goal_modes)
    sr, sc = p.start_rc
    ground = [i for i, m in enumerate(energy.modes) if m.ground and np.asarray(p.graph.allowed)[i, sr, sc]]
    best = min((ref[i, sr, sc] for i in ground), default=math.inf)
    if not np.isfinite(best):
        return None if not p.reachable else f"plan says reachable ({p.graph_cost_J} J) but Dijkstra says not"
    if not p.reachable:
        return f"plan says unreachable but Dijkstra reaches the goal for {best} J"
    if not math.isclose(p.graph_cost_J, best, rel_tol=1e-4, abs_tol=1e-3):
        return f"graph cost {p.graph_cost_J} J != Dijkstra {best} J"
    if not (np.isfinite(p.energy_J) and np.isfinite(p.time_s) and len(p.waypoints) >= 1):
        return f"non-finite plan numbers: energy {p.energy_J}, time {p.time_s}"
    return None


# ------------------------------------------------------------------------------------------------ map update


def _update_case(rng):
    n = int(rng.choice([0, 1, 50, 500]))
    pts = rng.normal(0, 2.0, (n, 3)).astype(np.float32)
    pts[:, 2] -= 1.0
    mutate = rng.choice(["none", "none", "nan", "inf", "huge", "2d", "pose_nan", "pose_far", "stamp_nan"])
    pose = np.array([1.0, 0, 0, 0, 0, 0, 1.0], np.float32)
    stamp = 1.0
    if mutate == "nan" and n:
        pts[rng.integers(n)] = np.nan
    elif mutate == "inf" and n:
        pts[0, 1] = np.inf
    elif mutate == "huge" and n:
        pts[0] = 1e30
    elif mutate == "2d":
        pts = pts[:, :2]
    elif mutate == "pose_nan":
        pose[4] = np.nan
    elif mutate == "pose_far":
        pose[4] = 1e9
    elif mutate == "stamp_nan":
        stamp = math.nan
    desc = f"points={pts.shape} mutate={mutate}"

    def run():
        from m4jax.mapping import MapParams, init_state, update

        params = MapParams(resolution=0.1, shape=(32, 32))
        state = update(init_state(params), pts, pose, params, stamp=stamp)
        layers = np.asarray(state.layers)
        if not np.isfinite(layers).all():
            return "a map layer holds NaN/inf after the update"
        return None

    return desc, run


# ------------------------------------------------------------------------------------------------ loader


def _loader_case(rng, tmp: Path):
    kind = rng.choice(["random", "truncated", "pickle", "nokey", "png-colour", "badres", "npy-random"])
    path = tmp / f"case_{rng.integers(1 << 30)}{'.png' if kind == 'png-colour' else '.npy' if kind == 'npy-random' else '.npz'}"
    if kind in ("random", "npy-random"):
        path.write_bytes(rng.bytes(int(rng.integers(0, 400))))
    elif kind == "truncated":
        buf = io.BytesIO()
        np.savez(buf, height=np.zeros((8, 8), np.float32), resolution=0.1)
        raw = buf.getvalue()
        path.write_bytes(raw[: int(rng.integers(1, len(raw) - 1))])
    elif kind == "pickle":
        np.savez(path, height=np.array([object()], dtype=object), resolution=0.1)
    elif kind == "nokey":
        np.savez(path, z=np.zeros((8, 8)), z2=np.ones((8, 8)), resolution=0.1)  # which one is the height?
    elif kind == "badres":
        np.savez(path, height=np.zeros((8, 8)), resolution=float(rng.choice([0.0, -1.0, math.nan, 1e30])))
    elif kind == "png-colour":
        from PIL import Image

        Image.fromarray(rng.integers(0, 255, (8, 8, 3), dtype=np.uint8)).save(path)
    desc = f"load_heightmap({kind})"

    def run():
        from m4jax.terrain.io import load_heightmap

        load_heightmap(path, scale=1.0) if path.suffix == ".png" else load_heightmap(path)
        return "a corrupted file loaded without complaint" if kind not in ("badres",) else "bad resolution accepted"

    return desc, run


TARGETS = {"plan": _plan_case, "update": _update_case, "loader": _loader_case}


def fuzz(cases: int, seed: int, targets=("plan", "update", "loader"), slow_s: float = 60.0, tmp: Path | None = None,
         log=None) -> list[Case]:
    """Run ``cases`` cases per target from ``seed``; return every case with its outcome."""
    import tempfile

    tmp = Path(tmp or tempfile.mkdtemp(prefix="m4jax-fuzz-"))
    out = []
    for target in targets:
        for i in range(cases):
            rng = np.random.default_rng([seed, i, len(target)])
            make = TARGETS[target]
            desc, fn = make(rng, tmp) if target == "loader" else make(rng)
            case = _classify(Case(target, i, desc), fn, slow_s)
            out.append(case)
            if log is not None:
                log(case)
    return out


def table(cases: list[Case]) -> str:
    counts = Counter((c.target, c.outcome) for c in cases)
    rows = ["| target | cases | ok | error | BAD |", "|---|---|---|---|---|"]
    for t in dict.fromkeys(c.target for c in cases):
        n = sum(v for (tt, _), v in counts.items() if tt == t)
        rows.append(f"| {t} | {n} | {counts[(t, 'ok')]} | {counts[(t, 'error')]} | {counts[(t, 'BAD')]} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200, help="cases per target")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--targets", default="plan,update,loader")
    ap.add_argument("--slow-s", type=float, default=60.0, help="a case slower than this is BAD (compiles included)")
    args = ap.parse_args(argv)
    cases = fuzz(args.cases, args.seed, tuple(args.targets.split(",")), args.slow_s)
    print(table(cases))
    bad = [c for c in cases if c.outcome == "BAD"]
    for c in bad:
        print(f"BAD {c.target} #{c.seed} ({c.seconds:.1f} s): {c.detail}\n    {c.desc}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

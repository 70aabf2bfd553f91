"""Seeded fuzz of m4jax's boundaries: every case ends ``ok``, ``error`` (clean) or ``BAD``.

Targets: :func:`m4jax.planning.plan` (energy numbers, heights, shapes, resolutions, starts and goals, costmap
presets, mode sets), the mapping :func:`m4jax.mapping.update`, the height-map loader on corrupted files, the
``m4jax plan`` and ``m4jax map`` CLIs in-process (random flags and files: ok when the exit code is a documented one,
the error one clean line, no temporary file left), the closed loop :func:`m4jax.loop.run.run` on tiny generated
terrains with hostile start / goal / energy (a few simulated seconds), and the label writer (MJX and C MuJoCo
backends, tiny batches, hostile counts and configs).

- ``ok``: the call returned, and its answer checks out against an independent reference: a plan's value at
  the start equals scipy's Dijkstra on the graph it solved (relative 1e-4, same reachability), its reported
  graph cost equals that value and so does the energy it reports, and a height offset of the whole map leaves
  the energy-costmap answer unchanged;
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


class CleanExit(Exception):
    """A CLI case that exited with a documented error code and one clean line: outcome ``error``."""


def _classify(case: Case, fn, slow_s: float) -> Case:
    t0 = time.perf_counter()
    try:
        problem = fn()
        case.outcome, case.detail = ("BAD", problem) if problem else ("ok", "")
    except CleanExit as err:
        case.outcome, case.detail = "error", str(err)[:300]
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
    if not math.isclose(p.energy_J, p.graph_cost_J, rel_tol=1e-5, abs_tol=1e-3):
        return f"reported energy {p.energy_J} J != the graph cost it minimised {p.graph_cost_J} J"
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


# ------------------------------------------------------------------------------------------------ CLIs


def _exit_ok(rc: int, err: str, allowed: set[int]) -> str | None:
    """A CLI case is fine when it exits with a documented code and, for an error, prints one clean line."""
    if rc not in allowed:
        return f"exit {rc} not among {sorted(allowed)}; stderr: {err[-300:]}"
    if rc not in (0, 2) and "Traceback" in err:
        return f"exit {rc} with a traceback: {err[-300:]}"
    if "allow_pickle" in err:
        return f"numpy's allow_pickle advice leaked: {err[-300:]}"
    return None


def _call_cli(main, argv) -> tuple[int, str]:
    import contextlib

    buf_out, buf_err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
        rc = main(argv)
    return int(rc), buf_err.getvalue()


def _cli_plan_case(rng, tmp: Path):
    h = np.zeros((24, 32), np.float32)
    kind = rng.choice(["flat", "wall", "huge", "nan", "garbage", "missing", "1d"])
    path = tmp / f"p_{rng.integers(1 << 30)}.npz"
    if kind == "wall":
        h[:, 16] = float(rng.choice([1.0, 1e4]))
    if kind == "huge":
        h[3, 3] = 1e10
    if kind == "nan":
        h[5, 5] = np.nan
    if kind == "garbage":
        path.write_bytes(rng.bytes(int(rng.integers(0, 200))))
    elif kind == "1d":
        np.savez(path, height=h[0], resolution=0.1)
    elif kind != "missing":
        np.savez(path, height=h + float(rng.choice([0.0, 0.0, -10.0, 500.0])), resolution=0.1)
    argv = ["--heightmap", str(path), "--json"]
    pt = lambda: f"{rng.choice([0.5, 1.5, 2.9, 99.0, -1.0])},{rng.choice([0.5, 1.2, 2.3])}"  # noqa: E731
    if rng.random() < 0.9:
        argv += ["--start", pt(), "--goal", pt()]
    flags = {"--energy.drive-power-W": ["0", "-1", "nan", "inf", "1e-3", "5"],
             "--energy.robot-radius-m": ["0", "0.1", "100", "-1", "nan"], "--energy.clearance-m": ["0", "nan", "3"],
             "--energy.climb-efficiency": ["0", "1", "-1", "2"], "--modes": ["drive", "fly", "drive,fly", "walk", ""],
             "--costmap": ["energy", "thesis", "bogus"], "--snap-tolerance-m": ["0", "0.5", "-1"],
             "--png": [str(tmp), "/dev/full", str(path) + "/x.png", str(tmp / "o.png")],
             "--save": [str(tmp), str(tmp / "o.npz")], "--bogus": [""], "--resolution": ["0", "0.1"]}
    for flag, values in flags.items():
        if rng.random() < 0.15:
            v = str(rng.choice(values))
            argv += [flag] + ([v] if v else [])
    desc = f"m4jax plan {' '.join(argv)} (file: {kind})"

    def run():
        from m4jax.planning.cli import main

        rc, err = _call_cli(main, argv)
        problem = _exit_ok(rc, err, {0, 2, 64, 65, 66, 74}) or _leftover(tmp)
        if problem is None and rc not in (0, 2):
            raise CleanExit(f"exit {rc}: {err.strip().splitlines()[-1] if err.strip() else ''}")
        return problem

    return desc, run


def _leftover(tmp: Path) -> str | None:
    left = [p.name for p in tmp.rglob("*") if ".tmp" in p.name]
    return f"temporary files left behind: {left}" if left else None


def _cli_map_case(rng, tmp: Path):
    t = int(rng.integers(1, 4))
    pts = rng.normal(0, 1, (t, 30, 3)).astype(np.float32)
    pts[..., 2] = -1.0 - np.abs(pts[..., 2])
    poses = np.tile(np.array([1.0, 0, 0, 0, 0, 0, 1.0]), (t, 1))
    arrays = {"points": pts, "poses": poses, "stamps": 0.1 * np.arange(t)}
    kind = rng.choice(["ok", "empty", "truncated", "random", "stamps2d", "stamps_short", "truth_nores", "neg_counts",
                       "nan_pose", "all_nan_pose", "no_poses", "pickle"])
    path = tmp / f"s_{rng.integers(1 << 30)}.npz"
    if kind == "stamps2d":
        arrays["stamps"] = np.zeros((t, 2))
    elif kind == "stamps_short":
        arrays["stamps"] = np.zeros(max(t - 1, 0))
    elif kind == "truth_nores":
        arrays["truth_height"] = np.zeros((8, 8))
    elif kind == "neg_counts":
        arrays = {"points_flat": np.zeros((3, 3), np.float32), "counts": np.array([4] + [-1] * (t - 1) if t > 1 else [-3]),
                  "poses": poses}
    elif kind == "nan_pose":
        arrays["poses"][0, 4] = np.nan
    elif kind == "all_nan_pose":
        arrays["poses"][:] = np.nan
    elif kind == "no_poses":
        del arrays["poses"]
    elif kind == "pickle":
        arrays["points"] = np.array([{}], dtype=object)
    np.savez(path, **arrays)
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(path.read_bytes()[: int(rng.integers(1, 200))])
    elif kind == "random":
        path.write_bytes(rng.bytes(int(rng.integers(1, 300))))
    argv = ["--sequence", str(path), "--json", "--out", str(tmp / f"m_{rng.integers(1 << 30)}")]
    if rng.random() < 0.2:
        argv += ["--resolution", str(rng.choice(["0", "-1", "nan", "0.05", "1e-9"]))]
    if rng.random() < 0.1:
        argv[-1] = str(rng.choice([str(tmp), "/dev/full", str(path) + "/m"]))
    if rng.random() < 0.1:
        argv += ["--scenario", "step"]
    desc = f"m4jax map {' '.join(argv)} (file: {kind})"

    def run():
        from m4jax.mapping.cli import main

        rc, err = _call_cli(main, argv)
        problem = _exit_ok(rc, err, {0, 64, 65, 66, 74}) or _leftover(tmp)
        if problem is None and rc == 0 and kind in ("stamps2d", "stamps_short", "neg_counts", "truth_nores", "empty",
                                                     "truncated", "random", "all_nan_pose", "no_poses", "pickle"):
            return f"a {kind} sequence was accepted"
        if problem is None and rc != 0:
            raise CleanExit(f"exit {rc}: {err.strip().splitlines()[-1] if err.strip() else ''}")
        return problem

    return desc, run


# ------------------------------------------------------------------------------------------------ closed loop


def _loop_case(rng):
    from m4jax.grid import GridSpec

    shape = (40, 40)
    h = np.zeros(shape, np.float32)
    kind = rng.choice(["flat", "wall", "bump", "pit"])
    if kind == "wall":
        h[:, 20] = float(rng.choice([0.5, 1.5]))
    elif kind == "bump":
        yy, xx = np.mgrid[0:40, 0:40]
        h += 0.3 * np.exp(-((yy - 20) ** 2 + (xx - 20) ** 2) / 30.0)
    elif kind == "pit":
        h[15:25, 15:25] = -0.5
    grid = GridSpec(0.1, shape)

    def pt():
        k = rng.choice(["in"] * 6 + ["edge", "off", "nan"])
        if k == "in":
            return (float(rng.uniform(0.6, 3.4)), float(rng.uniform(0.6, 3.4)))
        return {"edge": (0.01, 0.01), "off": (9.0, 9.0), "nan": (math.nan, 1.0)}[k]

    start, goal = pt(), pt()
    energy_kw = _energy_kw(rng)
    robot = str(rng.choice(["m4", "drone"]))
    max_t = float(rng.choice([1.0, 2.0]))
    desc = f"loop terrain={kind} start={start} goal={goal} robot={robot} energy={energy_kw} max_time_s={max_t}"

    def run():
        from m4jax.loop.run import LoopConfig
        from m4jax.loop.run import run as loop_run
        from m4jax.planning import thesis_modes
        from m4jax.terrain import Terrain

        energy = thesis_modes(**energy_kw)
        terrain = Terrain(f"fuzz-{kind}", h, grid, start, goal)
        out = loop_run(terrain, LoopConfig(robot=robot, map="truth", max_time_s=max_t), energy=energy)
        if not isinstance(out, dict) or "success" not in out:
            return f"run returned {type(out).__name__} without 'success'"
        e = out.get("energy_actuator_J", 0.0)
        if e is not None and not np.isfinite(e):
            return f"non-finite actuator energy {e}"
        return None

    return desc, run


# ------------------------------------------------------------------------------------------------ labels


def _label_case(rng, tmp: Path):
    out = tmp / f"labels_{rng.integers(1 << 30)}"
    n = int(rng.choice([1, 4, 0, -2]))
    kw = {"shard_size": int(rng.choice([4, 2, 0])), "labels_per_terrain": int(rng.choice([4, 1, 0]))}
    mode = str(rng.choice(["drive", "drive", "crouch", "hop"]))
    it = int(rng.choice([4, 4, 0, -1]))
    backend = str(rng.choice(["mujoco", "mujoco", "mujoco", "mjx"]))
    desc = f"label n={n} mode={mode} {kw} iterations={it} backend={backend} out={out}"

    def run():
        from m4jax.sim.dataset import DatasetConfig, read_dataset, write_dataset
        from m4jax.sim.labels import LabelConfig
        from m4jax.sim.model import ModelConfig

        lcfg = LabelConfig(mode=mode, model=ModelConfig(iterations=it, ls_iterations=4))
        man = write_dataset(out, n, lcfg, DatasetConfig(**kw), 0, backend=backend, per_device_batch=2,
                            patches=True)
        _, arrays = read_dataset(out)
        lab = np.asarray(arrays["label"])
        if len(lab) != n or not np.isin(lab, (0, 1)).all() or not man["complete"]:
            return f"dataset of {len(lab)} labels (asked {n}), complete={man['complete']}"
        if (out / ".m4jax.lock").exists():
            return "lock file left behind"
        return None

    return desc, run


TARGETS = {"plan": _plan_case, "update": _update_case, "loader": _loader_case, "cli-plan": _cli_plan_case,
           "cli-map": _cli_map_case, "loop": _loop_case, "label": _label_case}
WITH_TMP = {"loader", "cli-plan", "cli-map", "label"}


def fuzz(cases: int, seed: int, targets=("plan", "update", "loader", "cli-plan", "cli-map"), slow_s: float = 60.0, tmp: Path | None = None,
         log=None) -> list[Case]:
    """Run ``cases`` cases per target from ``seed``; return every case with its outcome."""
    import tempfile

    tmp = Path(tmp or tempfile.mkdtemp(prefix="m4jax-fuzz-"))
    out = []
    for target in targets:
        for i in range(cases):
            rng = np.random.default_rng([seed, i, len(target)])
            make = TARGETS[target]
            desc, fn = make(rng, tmp) if target in WITH_TMP else make(rng)
            case = _classify(Case(target, i, f"[seed {seed}, case {i}] {desc}"), fn, slow_s)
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


def _worker(args) -> list[Case]:
    cases, seed, targets, slow_s = args
    return fuzz(cases, seed, targets, slow_s)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200, help="cases per target (per worker)")
    ap.add_argument("--seed", type=int, default=0, help="worker k uses seed + k")
    ap.add_argument("--workers", type=int, default=1, help="processes, each with its own seed")
    ap.add_argument("--targets", default="plan,update,loader,cli-plan,cli-map,loop,label",
                    help=f"comma list of {', '.join(TARGETS)}")
    ap.add_argument("--slow-s", type=float, default=60.0, help="a case slower than this is BAD (compiles included)")
    args = ap.parse_args(argv)
    targets = tuple(args.targets.split(","))
    jobs = [(args.cases, args.seed + k, targets, args.slow_s) for k in range(args.workers)]
    if args.workers == 1:
        cases = _worker(jobs[0])
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.workers) as ex:
            cases = [c for part in ex.map(_worker, jobs) for c in part]
    print(table(cases))
    bad = [c for c in cases if c.outcome == "BAD"]
    for c in bad:
        print(f"BAD {c.target} ({c.seconds:.1f} s): {c.detail}\n    {c.desc}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

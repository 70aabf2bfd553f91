"""``python tools/heading_probe.py``: first-call and warm times of each solver variant on one heading-lattice graph
(a measuring harness, not part of the package).

``build N OUT.npz``: the graph of the planner benchmark's generated ``N x N`` map with 8 drive headings (built with the
``"scan"`` schedule), saved with its ``"scan"`` value array. ``time CASE.npz NAME`` (NAME: :func:`variant`) loads
it, solves once (compile included) and then repeatedly, compares the values with the saved ones, and prints one JSON
line. Each variant runs in its own process so that a variant whose compile takes too long can be stopped alone.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

VARIANTS = {
    "scan": {"method": "scan"},
    "tiles_xla": {"method": "tiles", "kernel": False},
    "tiles_kernel_lean": {"method": "tiles", "options": {"depth": 1, "inner": 1, "steps": 1}},
    "tiles_kernel": {"method": "tiles"},
    **{f"tiles_xla_t{t}": {"method": "tiles", "kernel": False, "tile": t} for t in (16, 24, 48, 64)},
}


def variant(name: str) -> dict:
    """A name of :data:`VARIANTS`, or ``xla:t32:b256:lr2:s4`` (the XLA path of ``tiles`` with tile side, batch, local
    rounds and batches per loop trip; each field optional)."""
    if not name.startswith("xla:"):
        return VARIANTS[name]
    keys = {"t": "tile", "b": "batch", "lr": "local_rounds", "s": "steps"}
    out: dict = {"method": "tiles", "kernel": False}
    for part in name.split(":")[1:]:
        key = next(k for k in sorted(keys, key=len, reverse=True) if part.startswith(k))
        out[keys[key]] = int(part[len(key):])
    if "steps" in out:
        out["options"] = {"steps": out.pop("steps")}
    return out


def build(n: int, out: str) -> None:
    import jax

    from m4jax.bench.planner import Config, generated_case

    t0 = time.perf_counter()
    case = generated_case(n, Config(), method="scan", headings=True)
    (v, _), _, _ = _solve(case, VARIANTS["scan"])
    np.savez(out, move=case.move, switch=case.switch, goal_value=case.goal_value, value=np.asarray(v))
    print(json.dumps({"built": n, "s": time.perf_counter() - t0, "backend": jax.default_backend(),
                      "device": str(jax.devices()[0])}), flush=True)


def _solve(case, variant):
    import jax

    from m4jax.planning.calibrated import calibrated_modes
    from m4jax.planning.lattice import lattice
    from m4jax.planning.solve import KernelOptions, solve_tiles, solve_value

    lat = lattice(calibrated_modes(headings=True))
    args = [jax.device_put(np.asarray(x)) for x in (case.move, case.switch, case.goal_value)]
    if variant["method"] == "tiles" and ("kernel" in variant or "options" in variant):
        opts = KernelOptions(**variant["options"]) if "options" in variant else None  # None: the defaults
        fn = jax.jit(lambda m, s, g: solve_tiles(m, s, g, kernel=variant.get("kernel"), options=opts, lattice=lat,
                                                 tile=variant.get("tile"), batch=variant.get("batch"),
                                                 local_rounds=variant.get("local_rounds")))
    else:
        fn = jax.jit(lambda m, s, g: solve_value(m, s, g, method=variant["method"], lattice=lat))
    return jax.block_until_ready(fn(*args)), fn, args


def time_variant(path: str, name: str) -> None:
    import jax

    d = np.load(path)

    class Case:
        move, switch, goal_value = d["move"], d["switch"], d["goal_value"]

    t0 = time.perf_counter()
    (v, rounds), fn, args = _solve(Case, variant(name))
    first = time.perf_counter() - t0
    times = []
    for _ in range(10):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    ref, v = d["value"].astype(np.float64), np.asarray(v, np.float64)
    both = np.isfinite(ref) & np.isfinite(v)
    err = float((np.abs(v[both] - ref[both]) / np.maximum(np.abs(ref[both]), 1e-9)).max()) if both.any() else 0.0
    print(json.dumps({"variant": name, "shape": list(d["move"].shape), "first_s": first,
                      "warm_ms": 1e3 * float(np.median(times)), "min_ms": 1e3 * min(times), "rounds": int(rounds),
                      "max_rel_err_vs_scan": err, "reach_diff": int((np.isfinite(v) != np.isfinite(ref)).sum()),
                      "device": str(jax.devices()[0])}), flush=True)


if __name__ == "__main__":
    if sys.argv[1] == "build":
        build(int(sys.argv[2]), sys.argv[3])
    else:
        time_variant(sys.argv[2], sys.argv[3])

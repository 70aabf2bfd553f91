"""The first plan on a new map shape, as a user meets it: each measurement in a fresh process.

``python -m m4jax.bench.first_call H W [--cache DIR] [--seed S]`` generates an ``(H, W)`` map at 0.1 m, then times
:func:`m4jax.planning.plan` (the calibrated M4 with 8 drive headings, the default traversability and solver) twice:
the first call (every compile included) and a second, warm one on the same map. It prints one JSON line.
With ``--cache DIR`` JAX's persistent compilation cache lives in ``DIR`` (what the ``m4jax`` command does by
default), so a later process finds what an earlier one compiled; without it nothing is cached on disk.

:func:`measure` runs a list of shapes one after another, each in its own process, sharing one fresh cache folder:
the first shape pays the whole compile, later ones show what a new process pays when the cache already holds the
solver for its bucket (``m4jax.planning.solve.bucket_shape``) or not.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time


def _one(h: int, w: int, seed: int) -> dict:
    t0 = time.perf_counter()
    import jax
    import jax.numpy as jnp

    jnp.zeros(1).block_until_ready()  # backend start, reported apart from the plan
    init_s = time.perf_counter() - t0

    from m4jax.grid import GridSpec
    from m4jax.planning import calibrated_modes, plan
    from m4jax.planning.solve import bucket_shape, default_method
    from m4jax.terrain.generate import generate

    res = 0.1
    grid = GridSpec(res, (h, w))
    height = generate(seed, (h, w), res)
    start, goal = (0.05 * w * res, 0.05 * h * res), (0.95 * w * res, 0.95 * h * res)
    energy = calibrated_modes(headings=True)
    times, cost = [], None
    for _ in range(2):
        t = time.perf_counter()
        p = plan(height, grid, start, goal, energy=energy, snap_tolerance_m=0.2 * min(h, w) * res)
        times.append(time.perf_counter() - t)
        cost = float(p.graph_cost_J)
    solver_shape = bucket_shape((h, w)) if jax.default_backend() == "gpu" else (h, w)
    return {"shape": [h, w], "solver_shape": list(solver_shape), "method": default_method((h, w)),
            "backend": jax.default_backend(), "init_s": init_s, "first_s": times[0], "warm_s": times[1],
            "cost_J": cost, "cache": jax.config.jax_compilation_cache_dir}


def measure(shapes, seed: int = 0, timeout_s: float = 900.0) -> list[dict]:
    """Run :func:`_one` for each ``(H, W)`` of ``shapes`` in a fresh process, in order, with one new cache folder
    shared by all; a process that fails or runs past ``timeout_s`` gives ``{"shape", "error"}``."""
    out = []
    with tempfile.TemporaryDirectory(prefix="m4jax-first-call-") as cache:
        for h, w in shapes:
            cmd = [sys.executable, "-m", "m4jax.bench.first_call", str(h), str(w), "--cache", cache,
                   "--seed", str(seed)]
            try:
                res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                                     env={**os.environ, "JAX_COMPILATION_CACHE_DIR": ""})
            except subprocess.TimeoutExpired:
                out.append({"shape": [h, w], "error": f"past {timeout_s:g} s"})
                continue
            lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
            if res.returncode or not lines:
                out.append({"shape": [h, w], "error": (res.stderr.strip().splitlines() or ["no output"])[-1]})
            else:
                out.append(json.loads(lines[-1]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m m4jax.bench.first_call", description=__doc__.split("\n\n")[0])
    ap.add_argument("h", type=int)
    ap.add_argument("w", type=int)
    ap.add_argument("--cache", default=None, help="persistent compilation cache folder (default: none)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.h < 8 or a.w < 8:
        ap.error("H and W must be at least 8 cells")
    if a.cache:
        import jax

        jax.config.update("jax_compilation_cache_dir", a.cache)
    print(json.dumps(_one(a.h, a.w, a.seed)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

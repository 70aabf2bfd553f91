"""``m4jax bench mapping``: time one full ``update`` (transform, validity, drift, outliers, fusion, clearing,
time/variance) for clouds of 10k .. 3M points into 200² and 1000² maps, ray clearing on and off.

The cloud is a synthetic depth-camera-like scan of wavy ground (all points valid, within 10 m), fused into
a map already primed by one scan, so outlier tests, fusion with priors and clearing all do real work. The
timed call is the jitted core on device-resident, bucket-padded arrays (``update_padded``), as a robot would
keep them; the median of ``--repeat`` calls after a warm-up. Writes ``mapping-cpu`` or ``mapping-gpu``.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.bench._report import machine, markdown_table, time_fn, write_section
from m4jax.mapping.state import MapParams, init_state
from m4jax.mapping.update import bucket_size, update_core, update_padded

# elevation_mapping_cupy on an H100 (docs/anchors.md), ms, clearing on, 200² map
CUPY_H100_MS = {10_000: 1.64, 100_000: 1.69, 300_000: 1.68, 1_000_000: 2.70}
TARGET_GPU_MS = {100_000: 0.34, 1_000_000: 0.9}
TARGET_CPU_MS = {100_000: 33.0}


def synthetic_cloud(n: int, half_extent: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 3)`` float32 sensor-frame points (m) on wavy ground seen from 1 m up, and the ``(4, 4)`` sensor-to-world
    pose (identity rotation)."""
    rng = np.random.default_rng(seed)
    reach = min(half_extent, 9.5)
    r = np.sqrt(rng.uniform(0.6**2, reach**2, n))
    a = rng.uniform(-np.pi, np.pi, n)
    x, y = r * np.cos(a), r * np.sin(a)
    z = 0.1 * np.sin(1.3 * x) * np.cos(0.7 * y) + 0.003 * rng.standard_normal(n)
    sensor = np.array([0.0, 0.0, 1.0])
    pts = (np.stack([x, y, z], 1) - sensor).astype(np.float32)
    return pts, np.r_[1.0, 0.0, 0.0, 0.0, sensor].astype(np.float32)


def bench_one(n: int, side: int, clearing: bool, repeat: int, overhead: bool = False, dump: str | None = None) -> dict:
    """One table row: median seconds of ``update_padded`` for ``n`` points into a ``(side, side)`` map (and, with
    ``overhead``, of the whole :func:`~m4jax.mapping.update`); ``dump`` saves the final layers to an ``.npz``."""
    params = MapParams(shape=(side, side), enable_visibility_cleanup=clearing, max_height_range=2.0,
                       ramped_height_c=2.0)
    size = bucket_size(n)
    pts, pose = synthetic_cloud(n, side * params.resolution / 2)
    pad = np.zeros((size, 3), np.float32)
    pad[:n] = pts
    mask = np.zeros(size, bool)
    mask[:n] = True
    dev = jax.devices()[0]
    pts_d, mask_d = jax.device_put(pad, dev), jax.device_put(mask, dev)
    pose_d = jax.device_put(pose, dev)
    state = init_state(params)
    state, _ = update_padded(state, pts_d, mask_d, pose_d, jnp.float32(0.1), p=params)  # prime the map
    pts2, _ = synthetic_cloud(n, side * params.resolution / 2, seed=1)
    pad2 = pad.copy()
    pad2[:n] = pts2
    pts2_d = jax.device_put(pad2, dev)
    stamp = jnp.float32(0.2)

    def call(counts: bool = False):
        out, info = update_padded(state, pts2_d, mask_d, pose_d, stamp, p=params, counts=counts)
        jax.block_until_ready(out)
        return info

    def chain(k: int = 20):  # k dependent updates dispatched back to back, as a robot streaming clouds would
        s = state
        for _ in range(k):
            s, _ = update_padded(s, pts2_d, mask_d, pose_d, stamp, p=params, counts=False)
        jax.block_until_ready(s)

    info = call(True)
    t = time_fn(call, repeat=repeat, warmup=1)
    t_stream = time_fn(chain, repeat=max(3, repeat // 10), warmup=1) / 20
    row = {"points": n, "map": side, "clearing": clearing, "bucket": size, "ms": t * 1e3, "ms_streamed": t_stream * 1e3,
           "fused": int(info.n_fused), "cleared": int(info.n_cleared)}
    if overhead:  # the same inputs through a jitted function that only copies the state: dispatch + sync floor
        floor = jax.jit(lambda s, a, b, c, d: jax.tree.map(lambda x: x + 0, s))
        jax.block_until_ready(floor(state, pts2_d, mask_d, pose_d, stamp))
        row["floor_ms"] = time_fn(lambda: jax.block_until_ready(floor(state, pts2_d, mask_d, pose_d, stamp)),
                                  repeat=repeat) * 1e3
        row["ms_with_counts"] = time_fn(lambda: call(True), repeat=repeat) * 1e3
        if dump and n == 100_000 and side == 200 and clearing:
            text = update_core.lower(state.layers, state.origin_cell, state.scalars, pts2_d, mask_d, pose_d, stamp, p=params,
                                     res=state.resolution, counts=False).compile().as_text()
            with open(f"{dump}/update_{side}_{n}_{int(clearing)}.hlo.txt", "w") as f:
                f.write(text)
    return row


def determinism_check(n: int = 300_000, side: int = 200) -> dict:
    """Same ``(n, 3)`` cloud, shuffled and repeated on this backend into a ``(side, side)`` map: are all layers
    bit-identical? (Float atomics would not be.)"""
    params = MapParams(shape=(side, side), max_height_range=2.0, ramped_height_c=2.0)
    size = bucket_size(n)
    state = init_state(params)
    pts, pose = synthetic_cloud(n, side * params.resolution / 2)
    outs = []
    for seed in (None, 1, 2, None):
        order = np.arange(n) if seed is None else np.random.default_rng(seed).permutation(n)
        pad = np.zeros((size, 3), np.float32)
        pad[:n] = pts[order]
        mask = np.arange(size) < n
        s1, _ = update_padded(state, jnp.asarray(pad), jnp.asarray(mask), jnp.asarray(pose), jnp.float32(0.1), p=params)
        pts2, _ = synthetic_cloud(n, side * params.resolution / 2, seed=5)
        pad[:n] = pts2[order]
        s2, _ = update_padded(s1, jnp.asarray(pad), jnp.asarray(mask), jnp.asarray(pose), jnp.float32(0.2), p=params)
        outs.append({name: np.asarray(getattr(s2, name)) for name in ("elevation", "variance", "is_valid", "upper_bound")})
    same = all(np.array_equal(o[k], outs[0][k]) for o in outs[1:] for k in o)
    return {"points": n, "runs": len(outs), "bit_identical": bool(same)}


def _ratio(a: float | None, b: float) -> str:
    return "" if a is None else f"{a / b:.2f}x"


def main(argv: list[str] | None = None) -> int:
    """``m4jax bench mapping [options]``: time, print and write the section; returns 0."""
    ap = argparse.ArgumentParser(prog="m4jax bench mapping", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10k and 100k points into 200² only (a minute on 2 CPU cores)")
    ap.add_argument("--sizes", type=str, default=None, help="comma-separated cloud sizes (default by backend)")
    ap.add_argument("--maps", type=str, default="200,1000", help="comma-separated map sides in cells")
    ap.add_argument("--repeat", type=int, default=None, help="timed calls per row (median)")
    ap.add_argument("--section", type=str, default=None, help="BENCHMARKS.md section (default mapping-cpu/-gpu)")
    ap.add_argument("--json", type=str, default=None, help="also write the rows to this JSON file")
    ap.add_argument("--no-check", action="store_true", help="skip the determinism check")
    ap.add_argument("--overhead", action="store_true", help="also time the dispatch floor and the update with counts")
    ap.add_argument("--dump-hlo", type=str, default=None, help="folder for the optimised HLO of each row (with --overhead)")
    ap.add_argument("--clearing", type=str, default="on,off", help="which of on,off to run")
    args = ap.parse_args(argv)
    gpu = jax.default_backend() != "cpu"
    check = None if args.no_check else determinism_check(100_000 if args.quick else 300_000)
    if check is not None:
        print(json.dumps({"determinism": check}), flush=True)
    if args.sizes:
        sizes = [int(float(s)) for s in args.sizes.split(",")]
    elif args.quick:
        sizes = [10_000, 100_000]
    else:
        sizes = [10_000, 100_000, 300_000, 1_000_000, 3_000_000]
    maps = [200] if args.quick else [int(s) for s in args.maps.split(",")]
    repeat = args.repeat or (50 if gpu else 5)
    rows, raw = [], []
    for side in maps:
        for clearing in [c == "on" for c in args.clearing.split(",")]:
            for n in sizes:
                r = bench_one(n, side, clearing, repeat, args.overhead, args.dump_hlo)
                raw.append(r)
                cupy = CUPY_H100_MS.get(n) if side == 200 and clearing else None
                target = (TARGET_GPU_MS if gpu else TARGET_CPU_MS).get(n) if side == 200 and clearing else None
                rows.append([f"{side}²", f"{n:,}", "on" if clearing else "off", f"{r['ms']:.3f}", f"{r['ms_streamed']:.3f}",
                             f"{n / r['ms'] * 1e3 / 1e6:.1f}", "" if cupy is None else f"{cupy:.2f}",
                             _ratio(cupy, r["ms"]) if gpu else "", "" if target is None else f"{target:.2f}",
                             "" if target is None else f"{r['ms'] / target:.2f}"])
                print(json.dumps(r), flush=True)
    header = ["map", "points", "clearing", "ms (median)", "ms streamed", "M points/s", "cupy H100 ms", "cupy/ours",
              "target ms", "ours/target"]
    body = (f"Machine: {machine()}\n\n"
            "Full `update` (jitted core on device-resident padded arrays, `counts=False`; warm map): `ms` = one call and "
            "wait for its result (median); `ms streamed` = 20 dependent updates dispatched back to back, per update (host "
            "dispatch overlaps the device). Anchors: elevation_mapping_cupy "
            "on an H100 1.64/1.69/1.68/2.70 ms at 10k/100k/300k/1M (200² map, clearing on); targets H100 100k <= 0.34 ms, "
            "1M <= 0.9 ms; CPU (2 cores) 100k <= 33 ms. `cupy/ours` > 1 means faster than elevation_mapping_cupy (only meaningful on "
            "an H100); `ours/target` <= 1 meets the target.\n\n" + markdown_table(header, rows)
            + ("" if check is None else f"\n\nDeterminism: {check['runs']} updates of a {check['points']:,}-point cloud "
               f"(in order, two shuffles, repeated) gave bit-identical layers: {'yes' if check['bit_identical'] else 'NO'}."))
    print(body)
    write_section(args.section or ("mapping-gpu" if gpu else "mapping-cpu"), body)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(raw, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The GPU job behind the shipped weights: rebuild the label patches, train, benchmark (one process).

Usage (on a GPU machine, repo root, ``$OUT`` = output folder, default ``out/device``)::

    python train/device_job.py data/drive_compact.npz data/labels_drive

``data/drive_compact.npz`` is ``m4jax.traversability.data.write_compact(data/labels_drive, ...)``: the label set
without its patches (4 MB instead of 1.1 GB). The patches are regenerated from the terrain seeds with the
labeller's own crop code (:mod:`m4jax.terrain.patches`) and checked bit for bit against the originals' sha256, so the
net trains on exactly the labels on disk here. Runs: the deep net, then (time allowing) a longer shallow run;
then ``m4jax bench net`` on the GPU. Copies weights, metrics and the bench table into ``$OUT``.
"""

import functools
import os
import shutil
import sys
import time
from pathlib import Path

BUDGET_S = float(os.environ.get("JOB_BUDGET_S", "250"))
SMOKE = bool(os.environ.get("JOB_SMOKE"))  # tiny settings, to check the job on a CPU first


def _print_record(name, r):
    print(name, {k: r[k] for k in ("step", "train_loss", "val_auc", "val_acc")}, flush=True)


def main(compact: str, data_dir: str) -> int:
    t0 = time.time()
    out = Path(os.environ.get("OUT", "out/device"))
    out.mkdir(parents=True, exist_ok=True)
    import jax

    from m4jax.traversability.data import read_compact
    from m4jax.traversability.train import TrainConfig, train
    from m4jax.traversability.weights import default_model

    print("devices", jax.devices(), flush=True)
    data = read_compact(compact, workers=os.cpu_count() or 8)
    print(f"rebuilt {len(data.label)} patches in {time.time() - t0:.0f}s (sha256 verified)", flush=True)
    runs = [
        # The deep run comes first and is exported before anything else; the shallow run follows while the
        # budget (JOB_BUDGET_S) allows.
        ("deep", dict(arch="deep", epochs=4, batch_size=512, lr=3e-3)),
        ("shallow", dict(arch="shallow", epochs=6, batch_size=512, lr=1e-2)),
    ]
    if SMOKE:
        runs = [(n, {**kw, "epochs": 1, "batch_size": 64}) for n, kw in runs]
    for i, (name, kw) in enumerate(runs):
        if i > 0 and time.time() - t0 > BUDGET_S * 0.55:
            print(f"skipping run {name}: {time.time() - t0:.0f}s used", flush=True)
            continue
        run_dir = Path("/tmp/m4jax_runs") / name
        shutil.rmtree(run_dir, ignore_errors=True)
        cfg = TrainConfig(data=Path(data_dir), out=run_dir, export=out / f"drive_{name}.safetensors",
                            progress=False, ckpt_every=2000, **kw)
        t1 = time.time()
        res = train(cfg, data, log=functools.partial(_print_record, name))
        shutil.copy(run_dir / "metrics.jsonl", out / f"metrics_{name}.jsonl")
        print(f"{name}: {res['steps']} steps in {time.time() - t1:.0f}s; val_auc {res['metrics']['val_auc']:.4f}; "
              f"classical {res['metrics'].get('classical_min_auc')}, {res['metrics'].get('classical_mean_auc')}", flush=True)
        if name == "deep":  # bench right after the first run, with it as the shipped model
            shutil.copy(out / "drive_deep.safetensors", "models/traversability_drive.safetensors")
            default_model.cache_clear()
            from m4jax.bench.net import BenchConfig, run

            sizes = (64,) if SMOKE else (200, 1000, 2000)
            print(run(BenchConfig(sizes=sizes, out=str(out / "bench_gpu.md"))), flush=True)
    print(f"total {time.time() - t0:.0f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))

"""The label dataset: shards of labelled terrain patches plus a manifest.

Layout of ``DIR``::

    manifest.json       {"mode", "resolution_m", "patch_cells", "n", "seed", "config", "shards": [...], "complete"}
    shard_00000.npz     patches (N,P,P) f32, label u8, advance_m f32, energy_J f32, terrain_seed i64, yaw f32,
                        plus valid u8 (0 = the rollout blew up numerically: drop it; its label is 0),
                        x_m, y_m (start on the terrain), tail_m, min_up (recipe terms)

Determinism: shard ``i`` depends only on (seed, i, config). Its terrains are ``generate(terrain_seed, ...)`` with
``terrain_seed = SeedSequence([seed, global terrain index])``; its start poses come from
``default_rng([seed, i])``. So a run can stop anywhere and ``resume=True`` recomputes exactly the missing
shards: each shard file is written atomically (:func:`m4jax._atomic.atomic_path`), then the manifest is
rewritten the same way, so a finished shard is never half-written and a shard is only trusted once the manifest
lists it with its sha256.

Patches are cut on the host from the float64 crop of the regenerated terrain (:func:`m4jax.terrain.patches.crop_np`),
so ``patches=False`` (compact shards, e.g. to bring a GPU run home) loses nothing: :func:`fill_patches`
rebuilds them bit-for-bit later from ``terrain_seed``, ``x_m``, ``y_m`` and ``yaw``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from m4jax._atomic import write_bytes
from m4jax.sim.labels import LabelConfig, validity
from m4jax.sim.model import hfield_xy
from m4jax.terrain.patches import crop_np, patch_from_crop

FORMAT_VERSION = 1


@dataclasses.dataclass(frozen=True)
class DatasetConfig:
    """How labels are sampled and stored (everything but the physics, which is :class:`LabelConfig`)."""

    shard_size: int = 8192
    """Labels per shard (a multiple of ``labels_per_terrain``)."""
    labels_per_terrain: int = 64
    """Start poses drawn on each generated terrain."""
    terrain_cells: int = 256
    """Generated terrain side in cells (at the height-field spacing; 256 x 0.05 m = 12.8 m)."""
    margin_m: float = 1.7
    """Starts keep this far from the terrain edge (a rotated crop's corner reaches 1.66 m)."""
    generator: dict = dataclasses.field(default_factory=dict)
    """Keyword options for m4jax.terrain.generate.generate (empty = its defaults: the generator's mix)."""

    def __post_init__(self) -> None:
        if self.labels_per_terrain < 1 or self.shard_size < 1 or self.shard_size % self.labels_per_terrain:
            raise ValueError(f"shard_size={self.shard_size} must be a positive multiple of labels_per_terrain={self.labels_per_terrain}")
        if self.terrain_cells < 8:
            raise ValueError("terrain_cells must be >= 8")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_savez(path: Path, arrays: dict) -> None:
    """``np.savez(path, **arrays)``, atomically (built in memory, then :func:`m4jax._atomic.write_bytes`)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes(path, buf.getvalue())


def terrain_seed(seed: int, terrain_index: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(terrain_index)]).generate_state(1, np.uint32)[0])


def shard_plan(seed: int, shard: int, lcfg: LabelConfig, dcfg: DatasetConfig, n: int):
    """Terrain seeds and start poses of shard ``shard`` holding ``n`` labels (n <= shard_size)."""
    per = dcfg.labels_per_terrain
    n_terr = -(-n // per)
    first = shard * (dcfg.shard_size // per)
    seeds = np.array([terrain_seed(seed, first + k) for k in range(n_terr)], np.int64)
    rng = np.random.default_rng([int(seed), int(shard)])
    size = dcfg.terrain_cells * lcfg.model.resolution_m
    lo, hi = dcfg.margin_m, size - dcfg.margin_m
    if hi <= lo:
        raise ValueError(f"terrain {size:.2f} m is too small for margin {dcfg.margin_m} m; raise terrain_cells")
    xyz = rng.uniform([lo, lo, -np.pi], [hi, hi, np.pi], size=(dcfg.shard_size, 3))[:n]
    xyz = xyz.astype(np.float32).astype(np.float64)  # stored as float32: keep physics and rebuilt patches exact
    tidx = np.arange(n) // per
    return seeds, tidx, xyz[:, 0], xyz[:, 1], xyz[:, 2]


def make_terrains(seeds, lcfg: LabelConfig, dcfg: DatasetConfig) -> np.ndarray:
    from m4jax.terrain.generate import generate

    shape = (dcfg.terrain_cells, dcfg.terrain_cells)
    return np.stack([generate(int(s), shape, lcfg.model.resolution_m, **dcfg.generator) for s in seeds])


def host_crops(terrains, tidx, x, y, yaw, lcfg: LabelConfig) -> np.ndarray:
    xs = hfield_xy(lcfg.model)
    return np.stack([crop_np(terrains[t], lcfg.model.resolution_m, a, b, c, xs) for t, a, b, c in zip(tidx, x, y, yaw)])


def _manifest(out: Path, lcfg, dcfg, n, seed, backend, per_device_batch, shards, patches) -> dict:
    from m4jax.robot import ground_physics_sha256

    return {
        "format": FORMAT_VERSION,
        "mode": lcfg.mode,
        "ground_physics_sha256": ground_physics_sha256(),
        "resolution_m": lcfg.model.resolution_m,
        "patch_cells": lcfg.patch_cells,
        "n": int(n),
        "seed": int(seed),
        "config": {
            "label": lcfg.to_dict(),
            "dataset": dataclasses.asdict(dcfg),
            "backend": backend,
            "per_device_batch": per_device_batch,
            "patches": patches,
        },
        "shards": shards,
        "complete": sum(s["n"] for s in shards) == n,
    }


def write_dataset(
    out: str | Path,
    n: int,
    lcfg: LabelConfig = LabelConfig(),
    dcfg: DatasetConfig = DatasetConfig(),
    seed: int = 0,
    *,
    backend: str = "mjx",
    per_device_batch: int = 1024,
    devices=None,
    resume: bool = False,
    patches: bool = True,
    progress: Callable[[int, dict], None] | None = None,
) -> dict:
    """Label ``n`` rollouts into ``out`` (see module doc). Returns the final manifest.

    ``progress(k, stats)`` is called after every chunk of ``k`` labels (stats: labels done, positives, seconds);
    an exception raised from it stops the run like a kill would. ``backend`` is ``"mjx"`` (batched, sharded over
    ``devices``, default all local) or ``"mujoco"`` (C MuJoCo on the host, one rollout at a time). One run per
    folder: a second concurrent run on ``out`` raises :class:`m4jax._lock.FolderLocked`.
    """
    from m4jax._lock import folder_lock

    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if backend not in ("mjx", "mujoco"):
        raise ValueError(f"backend must be 'mjx' or 'mujoco', got {backend!r}")
    with folder_lock(out, "m4jax label"):
        return _write_dataset(out, n, lcfg, dcfg, seed, backend=backend, per_device_batch=per_device_batch,
                              devices=devices, resume=resume, patches=patches, progress=progress)


def _write_dataset(out, n, lcfg, dcfg, seed, *, backend, per_device_batch, devices, resume, patches, progress) -> dict:
    """:func:`write_dataset`'s work, its arguments already checked and the folder's lock held."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mpath = out / "manifest.json"
    fresh = _manifest(out, lcfg, dcfg, n, seed, backend, per_device_batch, [], patches)
    done: dict[int, dict] = {}
    if mpath.exists():
        if not resume:
            raise FileExistsError(f"{mpath} exists; pass resume=True (--resume) to continue it, or choose a new --out")
        old = json.loads(mpath.read_text())
        for key in ("mode", "n", "seed", "config"):
            if old.get(key) != fresh[key]:
                raise ValueError(f"cannot resume {out}: its {key!r} differs from this run's ({old.get(key)!r} vs {fresh[key]!r})")
        for s in old["shards"]:
            p = out / s["file"]
            if p.exists() and _sha256(p) == s["sha256"]:
                done[int(s["file"][6:11])] = s
    else:  # claim the folder for these settings at once, so a resume after an early stop is checked too
        write_bytes(mpath, json.dumps(fresh, indent=1).encode())
    n_shards = -(-n // dcfg.shard_size)

    if backend == "mjx":
        from m4jax.sim.rollout import Labeler

        labeler = Labeler(lcfg, devices, per_device_batch)
    todo = [i for i in range(n_shards) if i not in done]
    stats = {"labels": 0, "positives": 0, "seconds": 0.0, "env_steps": 0}
    t0 = time.perf_counter()

    def prepare(i):
        k = min(dcfg.shard_size, n - i * dcfg.shard_size)
        seeds, tidx, x, y, yaw = shard_plan(seed, i, lcfg, dcfg, k)
        return seeds, tidx, x, y, yaw, make_terrains(seeds, lcfg, dcfg)

    with ThreadPoolExecutor(max_workers=1) as pool:  # generate the next shard's terrains while this one runs
        future = pool.submit(prepare, todo[0]) if todo else None
        for j, i in enumerate(todo):
            seeds, tidx, x, y, yaw, terrains = future.result()
            future = pool.submit(prepare, todo[j + 1]) if j + 1 < len(todo) else None

            def chunk_done(k, _lab=None):
                stats["labels"] += k
                stats["env_steps"] += k * lcfg.n_steps
                stats["seconds"] = time.perf_counter() - t0
                if progress is not None:
                    progress(k, dict(stats))

            crops = host_crops(terrains, tidx, x, y, yaw, lcfg) if (patches or backend == "mujoco") else None
            if backend == "mjx":
                res = labeler.from_poses(terrains, tidx, x, y, yaw, progress=chunk_done)
            else:
                from m4jax.sim.rollout import reference_labels

                res = reference_labels(lcfg, crops)
                chunk_done(len(tidx))
            valid = validity(lcfg, res.advance_m, res.tail_m, res.energy_J)
            label = res.label.astype(np.uint8) & valid.astype(np.uint8)
            stats["positives"] += int(label.sum())
            stats["invalid"] = stats.get("invalid", 0) + int((~valid).sum())
            arrays = {
                "label": label,
                "valid": valid.astype(np.uint8),
                "advance_m": res.advance_m.astype(np.float32),
                "energy_J": res.energy_J.astype(np.float32),
                "terrain_seed": seeds[tidx].astype(np.int64),
                "yaw": yaw.astype(np.float32),
                "x_m": x.astype(np.float32),
                "y_m": y.astype(np.float32),
                "tail_m": res.tail_m.astype(np.float32),
                "min_up": res.min_up.astype(np.float32),
            }
            if patches:
                arrays["patches"] = patch_from_crop(crops, lcfg.patch_cells).astype(np.float32)
            fname = f"shard_{i:05d}.npz"
            _atomic_savez(out / fname, arrays)
            done[i] = {"file": fname, "n": int(len(tidx)), "sha256": _sha256(out / fname),
                       "n_positive": int(label.sum()), "n_invalid": int((~valid).sum())}
            man = _manifest(out, lcfg, dcfg, n, seed, backend, per_device_batch, [done[k] for k in sorted(done)], patches)
            write_bytes(mpath, json.dumps(man, indent=1).encode())
    man = _manifest(out, lcfg, dcfg, n, seed, backend, per_device_batch, [done[k] for k in sorted(done)], patches)
    write_bytes(mpath, json.dumps(man, indent=1).encode())
    man["_stats"] = stats
    return man


def read_dataset(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Load a dataset: ``(manifest, arrays)`` with every array concatenated over the shards (``patches``
    ``(N, P, P)`` float32, ``label (N,)`` uint8, ...). Checks every shard's sha256."""
    path = Path(path)
    man = json.loads((path / "manifest.json").read_text())
    parts = []
    for s in man["shards"]:
        p = path / s["file"]
        if _sha256(p) != s["sha256"]:
            raise ValueError(f"{p}: sha256 does not match the manifest (corrupt or partial shard)")
        with np.load(p, allow_pickle=False) as z:
            parts.append({k: z[k] for k in z.files})
    arrays = {k: np.concatenate([q[k] for q in parts]) for k in parts[0]} if parts else {}
    return man, arrays


def fill_patches(path: str | Path) -> dict:
    """Rebuild the ``(n, P, P)`` float32 ``patches`` of each shard of a dataset written with ``patches=False``
    (deterministic, host only); holds the folder's lock like :func:`write_dataset`. Returns the manifest."""
    from m4jax._lock import folder_lock

    path = Path(path)
    if not (path / "manifest.json").is_file():
        raise FileNotFoundError(f"{path}: no label dataset here (no manifest.json)")
    with folder_lock(path, "m4jax label --fill-patches"):
        return _fill_patches(path)


def _fill_patches(path: Path) -> dict:
    man = json.loads((path / "manifest.json").read_text())
    lcfg = LabelConfig.from_dict(man["config"]["label"])
    dcfg = DatasetConfig(**man["config"]["dataset"])
    shards = []
    for s in man["shards"]:
        p = path / s["file"]
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        changed = False
        if "valid" not in arrays:  # datasets written before the validity flag existed
            valid = validity(lcfg, arrays["advance_m"], arrays["tail_m"], arrays["energy_J"])
            arrays["valid"] = valid.astype(np.uint8)
            arrays["label"] = arrays["label"] & arrays["valid"]
            changed = True
        if "patches" not in arrays:
            seeds, inv = np.unique(arrays["terrain_seed"], return_inverse=True)
            terrains = make_terrains(seeds, lcfg, dcfg)
            crops = host_crops(terrains, inv, arrays["x_m"].astype(np.float64), arrays["y_m"].astype(np.float64),
                               arrays["yaw"].astype(np.float64), lcfg)
            arrays["patches"] = patch_from_crop(crops, lcfg.patch_cells).astype(np.float32)
            changed = True
        if changed:
            _atomic_savez(p, arrays)
        shards.append({"file": s["file"], "n": s["n"], "sha256": _sha256(p), "n_positive": int(arrays["label"].sum()),
                       "n_invalid": int((arrays["valid"] == 0).sum())})
    man["shards"] = shards
    man["config"]["patches"] = True
    man["config"]["patches_rebuilt"] = True
    write_bytes(path / "manifest.json", json.dumps(man, indent=1).encode())
    return man

"""Label data for training: read a label dataset, split it by terrain, write a synthetic one, carry it compactly.

A label dataset is a directory (written by :func:`m4jax.sim.write_dataset`, or :func:`write_synthetic_dataset`)::

    manifest.json       {"mode", "resolution_m", "patch_cells", "n", "seed", "config", "source", "shards": [
                         {"file": "shard_00000.npz", "n": rows, "sha256": hex digest of the file}, ...]}
    shard_00000.npz     patches (N, P, P) float32 heights in metres relative to the start, heading along +x
                        (axis 0 = y to the left, axis 1 = x forward); label (N,) uint8, 1 = traversable;
                        advance_m (N,) float32; terrain_seed (N,) int64; yaw (N,) float32;
                        optional: valid (N,) uint8 (0 = drop the row), x_m, y_m (N,) start on the terrain, ...

``config`` holds the labeller's settings; :func:`read_compact` needs its ``"label"`` (``model.resolution_m``,
``model.hfield_cells``, ``patch_cells``) and ``"dataset"`` (``terrain_cells``, ``generator``) entries.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path, write_text
from m4jax.terrain.patches import crop_np, patch_from_crop
from m4jax.traversability.config import NetConfig, footprint_mask


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of the file at ``path`` (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclasses.dataclass(frozen=True)
class LabelSet:
    """A label dataset in memory."""

    patches: np.ndarray
    """``(N, P, P)`` float32 heights relative to the centre, heading along +x."""
    label: np.ndarray
    """``(N,)`` uint8, 1 = traversable."""
    terrain_seed: np.ndarray
    """``(N,)`` int64, the generated terrain each row was cut from (the unit of the train/val split)."""
    yaw: np.ndarray
    """``(N,)`` float32 heading of the start pose on that terrain, radians."""
    advance_m: np.ndarray
    """``(N,)`` float32 distance the rollout advanced."""
    manifest: dict
    """The dataset's ``manifest.json``."""
    data_hash: str
    """sha256 over the shards' sha256 in manifest order: names this exact data."""

    @property
    def resolution_m(self) -> float:
        """Cell size of the patches in metres (the manifest's ``resolution_m``)."""
        return float(self.manifest["resolution_m"])


def load_labels(directory: str | os.PathLike, mode: str | None = None, verify: bool = True) -> LabelSet:
    """Read and check a label dataset directory (format above) into a :class:`LabelSet` (``(N, P, P)`` float32
    patches, ``(N,)`` labels); rows with ``valid == 0`` are dropped.

    ``mode``: the manifest must be for this ground mode. ``verify``: check each shard's sha256 against the
    manifest. Raises ``FileNotFoundError`` (no manifest, a missing shard) or ``ValueError`` (anything malformed).
    """
    directory = Path(directory)
    mpath = directory / "manifest.json"
    if not mpath.is_file():
        raise FileNotFoundError(f"{directory}: no manifest.json; is this a label dataset (m4jax label)?")
    try:
        manifest = json.loads(mpath.read_text())
        shards = manifest["shards"]
        res, pcells = float(manifest["resolution_m"]), int(manifest["patch_cells"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{mpath}: malformed manifest ({err})") from None
    if mode is not None and manifest.get("mode") != mode:
        raise ValueError(f"{directory} holds labels for mode {manifest.get('mode')!r}, not {mode!r}")
    if not shards:
        raise ValueError(f"{mpath}: lists no shards")
    cols = {k: [] for k in ("patches", "label", "terrain_seed", "yaw", "advance_m")}
    digest = hashlib.sha256()
    for sh in shards:
        path = directory / sh["file"]
        if not path.is_file():
            raise FileNotFoundError(f"{directory}: shard {sh['file']} listed in the manifest is missing")
        if verify:
            got = file_sha256(path)
            if got != sh["sha256"]:
                raise ValueError(f"{path}: sha256 {got[:12]}... does not match the manifest's {sh['sha256'][:12]}...")
        digest.update(sh["sha256"].encode())
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in cols if k not in z.files]
            if missing:
                raise ValueError(f"{path}: missing arrays {missing}")
            keep = np.asarray(z["valid"]).astype(bool) if "valid" in z.files else None
            for k in cols:
                arr = np.asarray(z[k])
                cols[k].append(arr if keep is None else arr[keep])
    # Optional ``valid`` field (the MJX labeller flags rollouts that blew up numerically): those rows say
    # nothing about the terrain and are dropped.
    data = {k: np.concatenate(v) for k, v in cols.items()}
    n = len(data["label"])
    if n == 0:
        raise ValueError(f"{directory}: no valid labels")
    if data["patches"].shape != (n, pcells, pcells):
        raise ValueError(f"{directory}: patches have shape {data['patches'].shape}, expected ({n}, {pcells}, {pcells})")
    if any(len(v) != n for v in data.values()):
        raise ValueError(f"{directory}: shard arrays have different lengths")
    if not np.all(np.isfinite(data["patches"])):
        raise ValueError(f"{directory}: patches contain non-finite heights")
    if not np.isin(data["label"], (0, 1)).all():
        raise ValueError(f"{directory}: labels must be 0 or 1")
    return LabelSet(
        patches=data["patches"].astype(np.float32), label=data["label"].astype(np.uint8),
        terrain_seed=data["terrain_seed"].astype(np.int64), yaw=data["yaw"].astype(np.float32),
        advance_m=data["advance_m"].astype(np.float32), manifest=manifest,
        data_hash=digest.hexdigest() + f":{res}:{pcells}",
    )


def split_by_seed(terrain_seed: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(train (N_t,), val (N_v,))`` int64 into ``terrain_seed`` ``(N,)``: a seeded random
    ``val_fraction`` of the distinct terrain seeds is held out."""
    seeds = np.unique(terrain_seed)
    if len(seeds) < 2:
        raise ValueError(f"need patches from >= 2 terrain seeds to hold terrain out, got {len(seeds)}")
    n_val = min(len(seeds) - 1, max(1, int(round(val_fraction * len(seeds)))))
    held = np.random.default_rng([seed, 7]).permutation(seeds)[:n_val]
    is_val = np.isin(terrain_seed, held)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


# ------------------------------------------------------------------------------------------ synthetic labels


def synthetic_rule(patches: np.ndarray, resolution: float, region: np.ndarray, max_step_m: float = 0.06) -> np.ndarray:
    """A known labelling rule for tests: ``(N,)`` uint8, 1 iff no height jump over 1-2 cells of the ``(N, P, P)``
    patches (m) inside ``region`` ``(P, P)`` bool exceeds ``max_step_m``. Brute-force NumPy, independent of the net."""
    p = np.pad(patches, ((0, 0), (2, 2), (2, 2)), mode="edge")
    n, h, w = patches.shape
    worst = np.zeros_like(patches)
    for dr in range(-2, 3):
        for dc in range(-2, 3):
            worst = np.maximum(worst, np.abs(p[:, 2 + dr : 2 + dr + h, 2 + dc : 2 + dc + w] - patches))
    return (np.where(region[None], worst, 0.0).max(axis=(1, 2)) <= max_step_m).astype(np.uint8)


def write_synthetic_dataset(directory: str | os.PathLike, n: int, *, seed: int = 0, patch_cells: int = 16,
                            resolution: float = 0.05, terrains: int = 8, shard_size: int = 4096,
                            mode: str = "drive") -> Path:
    """Write a label dataset (format above) of ``n`` rows (``(n, P, P)`` patches, ``P = patch_cells``) whose labels
    follow :func:`synthetic_rule`; returns ``directory``.

    Patches are cut, at random centres and headings, out of :func:`m4jax.terrain.generate.generate` maps
    (``terrains`` seeds), rotated so the heading is +x and centre-subtracted, like the MJX labeller does.
    """
    from scipy.ndimage import map_coordinates

    from m4jax.terrain.generate import generate

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    side = 160
    ncfg = NetConfig(patch_cells=patch_cells, resolution_m=resolution)
    region = footprint_mask(ncfg)
    per = int(math.ceil(n / terrains))
    offs = (np.arange(patch_cells) - (patch_cells - 1) / 2)
    oy, ox = np.meshgrid(offs, offs, indexing="ij")
    pats, seeds, yaws, xy = [], [], [], []
    gen_opts = {"walls": False, "noise_amplitude": 0.05}
    for t in range(terrains):
        tseed = seed * 1000 + t
        hmap = generate(tseed, (side, side), resolution, **gen_opts)
        for _ in range(per):
            cy, cx = rng.uniform(patch_cells, side - patch_cells, size=2)
            yaw = rng.uniform(-np.pi, np.pi)
            c, s = math.cos(yaw), math.sin(yaw)
            wx, wy = cx + c * ox - s * oy, cy + s * ox + c * oy
            patch = map_coordinates(hmap, [wy, wx], order=1, mode="nearest")
            centre = map_coordinates(hmap, [[cy], [cx]], order=1, mode="nearest")[0]
            pats.append((patch - centre).astype(np.float32))
            seeds.append(tseed)
            yaws.append(yaw)
            xy.append(((cx + 0.5) * resolution, (cy + 0.5) * resolution))  # world x, y of the start
    pats = np.stack(pats)[:n]
    label = synthetic_rule(pats, resolution, region)
    cols = {"patches": pats, "label": label, "advance_m": label.astype(np.float32) * 0.2,
            "energy_J": np.zeros(len(pats), np.float32), "terrain_seed": np.asarray(seeds[:n], np.int64),
            "yaw": np.asarray(yaws[:n], np.float32), "x_m": np.asarray(xy[:n], np.float32)[:, 0],
            "y_m": np.asarray(xy[:n], np.float32)[:, 1]}
    shards = []
    for i, s0 in enumerate(range(0, len(pats), shard_size)):
        name = f"shard_{i:05d}.npz"
        with atomic_path(directory / name) as tmp:
            np.savez(tmp, **{k: v[s0 : s0 + shard_size] for k, v in cols.items()})
        shards.append({"file": name, "n": int(min(shard_size, len(pats) - s0)), "sha256": file_sha256(directory / name)})
    manifest = {"mode": mode, "resolution_m": resolution, "patch_cells": patch_cells, "n": int(len(pats)),
                "seed": seed, "source": "synthetic rule (m4jax.traversability.train.synthetic_rule), not MJX",
                "config": {"rule": "max 1-2 cell height jump in the swept footprint <= 0.06 m", "terrains": terrains,
                           "dataset": {"terrain_cells": side, "generator": gen_opts}},
                "shards": shards}
    write_text(directory / "manifest.json", json.dumps(manifest, indent=1))
    return directory


# ------------------------------------------------------------------------------------------ compact label sets


_COMPACT_COLS = ("label", "terrain_seed", "yaw", "advance_m", "x_m", "y_m")


def write_compact(directory: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Save a label set without its patches (a few MB instead of ~1 GB) to carry it to a GPU machine.

    Needs the labeller's ``x_m``/``y_m`` fields. :func:`read_compact` regenerates the patches from the
    terrain seeds exactly as the labeller cut them and checks them against the sha256 stored here.

    ``path`` (written atomically, exactly at that name) is a compressed ``.npz``: ``meta``, uint8 bytes of a JSON
    object ``{"manifest", "data_hash", "patches_sha256"}`` (sha256 of the ``(N, P, P)`` float32 patches in row
    order), and the ``(N,)`` columns ``label``, ``terrain_seed``, ``yaw``, ``advance_m``, ``x_m``, ``y_m`` of the
    valid rows in manifest order.
    """
    data = load_labels(directory)
    extra = {}
    man = data.manifest
    for sh in man["shards"]:
        with np.load(Path(directory) / sh["file"], allow_pickle=False) as z:
            keep = np.asarray(z["valid"]).astype(bool) if "valid" in z.files else slice(None)
            for k in ("x_m", "y_m"):
                extra.setdefault(k, []).append(np.asarray(z[k])[keep])
    cols = {"label": data.label, "terrain_seed": data.terrain_seed, "yaw": data.yaw, "advance_m": data.advance_m,
            **{k: np.concatenate(v) for k, v in extra.items()}}
    meta = {"manifest": man, "data_hash": data.data_hash,
            "patches_sha256": hashlib.sha256(np.ascontiguousarray(data.patches).tobytes()).hexdigest()}
    path = Path(path)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **cols)
    return path


def _rebuild_terrain(args):
    """Patches ``(n, P, P)`` float32 of one terrain seed's rows ``[(x, y, yaw), ...]``, cut as the labeller does."""
    seed, rows, lab, ds = args
    from m4jax.terrain.generate import generate

    res = float(lab["model"]["resolution_m"])
    n = int(lab["model"]["hfield_cells"])
    xs = (np.arange(n) - 0.5 * (n - 1)) * res  # m4jax.sim.model.hfield_xy
    hmap = generate(int(seed), (ds["terrain_cells"],) * 2, res, **ds.get("generator", {}))
    out = [crop_np(hmap, res, np.float64(x), np.float64(y), np.float64(w), xs) for x, y, w in rows]
    return patch_from_crop(np.stack(out), int(lab["patch_cells"])).astype(np.float32)


def read_compact(path: str | os.PathLike, workers: int = 0) -> LabelSet:
    """Inverse of :func:`write_compact` (a :class:`LabelSet` with ``(N, P, P)`` patches): regenerate the patches (in ``workers`` processes, 0 = one per CPU) and
    verify them; ``ValueError`` if they differ from the originals."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(z["meta"].tobytes().decode())
        cols = {k: np.asarray(z[k]) for k in _COMPACT_COLS}
    man = meta["manifest"]
    lab, ds = man["config"]["label"], man["config"]["dataset"]
    seeds, inv = np.unique(cols["terrain_seed"], return_inverse=True)
    jobs = []
    for i, s in enumerate(seeds):
        idx = np.flatnonzero(inv == i)
        jobs.append((s, list(zip(cols["x_m"][idx], cols["y_m"][idx], cols["yaw"][idx])), lab, ds))
    order = np.concatenate([np.flatnonzero(inv == i) for i in range(len(seeds))])
    ctx = multiprocessing.get_context("spawn")  # not fork: the parent holds JAX's threads
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count(), mp_context=ctx) as ex:
        parts = list(ex.map(_rebuild_terrain, jobs, chunksize=8))
    patches = np.empty((len(order),) + parts[0].shape[1:], np.float32)
    patches[order] = np.concatenate(parts)
    got = hashlib.sha256(patches.tobytes()).hexdigest()
    if got != meta["patches_sha256"]:
        raise ValueError(f"{path}: rebuilt patches differ from the originals (sha256 {got[:12]} vs "
                         f"{meta['patches_sha256'][:12]}); the terrain generator or crop code changed")
    return LabelSet(patches=patches, label=cols["label"], terrain_seed=cols["terrain_seed"], yaw=cols["yaw"],
                    advance_m=cols["advance_m"], manifest=man, data_hash=meta["data_hash"])

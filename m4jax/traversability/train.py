"""Train a traversability net on MJX label shards: optax, held-out terrain seeds, safetensors checkpoints, exact resume.

Data: a label dataset directory as in CONTRACTS.md (``manifest.json`` + ``shard_XXXXX.npz``). Validation is
on whole terrains (``terrain_seed``) the net never saw. The loss is the binary cross-entropy of the patch
probability ``exp(-patch_hazard)`` (:func:`m4jax.traversability.net.patch_hazard`).

Determinism: the batch of step ``s`` (indices and mirror flags) is a function of ``(seed, s)`` alone, the
state saved at a checkpoint is everything the next step reads (params, optimizer state, step), so a run
killed at any moment and restarted with ``resume=True`` ends with bit-identical weights.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.traversability import net as netlib


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """``m4jax train``: fit a traversability net to MJX labels and export it."""

    data: Path
    """Label dataset directory (manifest.json + shard_*.npz)."""
    mode: str = "drive"
    """Ground mode the labels are for (must match the manifest)."""
    out: Path | None = None
    """Run directory (checkpoints, metrics.jsonl, config.json). Default: out/train_<mode>."""
    export: Path | None = None
    """Weights file to write at the end. Default: ``<out>/traversability_<mode>.safetensors``."""
    replace_shipped: bool = False
    """Allow ``export`` to overwrite a weights file shipped in ``models/`` (which plan, run and view load)."""
    arch: Literal["shallow", "deep"] = "shallow"
    """Net architecture: Wellhausen & Hutter "shallow" or the dilated "deep" variant."""
    channels: int = 0
    """First-layer channels per dilation (0: 4 for shallow, 8 for deep)."""
    hidden: int = 16
    """Deep net: channels of the hidden dilated layers."""
    epochs: int = 4
    """Passes over the training labels (the shipped shallow nets: 4; on 2 CPU cores ~13 min for drive)."""
    batch_size: int = 256
    lr: float = 1e-2
    """Peak learning rate (AdamW, linear warm-up then cosine decay); 3e-3 suits the deep net."""
    weight_decay: float = 1e-4
    val_fraction: float = 0.2
    """Fraction of terrain seeds held out for validation."""
    seed: int = 0
    """Seeds the init, the seed split, the batch order and the mirror flips."""
    mirror: bool = True
    """Augment with left-right mirrored patches (the robot is symmetric about its heading)."""
    ckpt_every: int = 200
    """Save a checkpoint every this many steps (and at the end)."""
    evals_per_epoch: int = 1
    """Validation passes per epoch (metrics lines)."""
    resume: bool = False
    """Continue the run in ``out`` from its latest checkpoint."""
    progress: bool = True
    """Show a progress bar on stderr."""
    max_steps: int = 0
    """Stop after this many steps in total (0: all epochs)."""
    classical_baseline: bool = True
    """Also score the classical baseline on the held-out set (stored in the weights' metrics)."""

    def run_dir(self) -> Path:
        return Path(self.out) if self.out is not None else Path("out") / f"train_{self.mode}"

    def export_path(self) -> Path:
        """Where the trained weights go: ``export``, else ``traversability_<mode>.safetensors`` in the run dir."""
        if self.export is not None:
            return Path(self.export)
        return self.run_dir() / f"traversability_{self.mode}.safetensors"

    def check_export(self) -> None:
        """Raise ``ValueError`` if the export would replace a shipped weights file without ``replace_shipped``."""
        from m4jax._paths import data_dir

        path = self.export_path().resolve()
        try:
            shipped = data_dir("models").resolve()
        except FileNotFoundError:
            return
        if path.parent == shipped and path.exists() and not self.replace_shipped:
            raise ValueError(f"{path} is a shipped model (plan, run and view load it); pass --replace-shipped "
                             "to overwrite it, or choose another --export")

    def identity(self) -> dict:
        """The fields that change the trained weights (must match when resuming)."""
        d = dataclasses.asdict(self)
        for k in ("resume", "progress", "out", "export", "replace_shipped", "max_steps", "classical_baseline"):
            d.pop(k)
        d["data"] = str(Path(self.data).resolve())
        return d


# ------------------------------------------------------------------------------------------ data


@dataclasses.dataclass(frozen=True)
class LabelSet:
    """A label dataset in memory."""

    patches: np.ndarray
    """``(N, P, P)`` float32 heights relative to the centre, heading along +x."""
    label: np.ndarray
    """``(N,)`` uint8, 1 = traversable."""
    terrain_seed: np.ndarray
    yaw: np.ndarray
    advance_m: np.ndarray
    manifest: dict
    data_hash: str
    """sha256 over the shards' sha256 in manifest order: names this exact data."""

    @property
    def resolution_m(self) -> float:
        return float(self.manifest["resolution_m"])


def load_labels(directory: str | os.PathLike, mode: str | None = None, verify: bool = True) -> LabelSet:
    """Read and check a label dataset directory (CONTRACTS.md); clear errors on anything malformed."""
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
            got = netlib.file_sha256(path)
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
    """Indices ``(train, val)``: a seeded random ``val_fraction`` of the distinct terrain seeds is held out."""
    seeds = np.unique(terrain_seed)
    if len(seeds) < 2:
        raise ValueError(f"need patches from >= 2 terrain seeds to hold terrain out, got {len(seeds)}")
    n_val = min(len(seeds) - 1, max(1, int(round(val_fraction * len(seeds)))))
    held = np.random.default_rng([seed, 7]).permutation(seeds)[:n_val]
    is_val = np.isin(terrain_seed, held)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


# ------------------------------------------------------------------------------------------ metrics


def roc_auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U with average ranks for ties); NaN if one class is absent."""
    from scipy.stats import rankdata

    score, label = np.asarray(score, dtype=np.float64), np.asarray(label).astype(bool)
    n_pos, n_neg = int(label.sum()), int((~label).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[label].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def calibration(prob: np.ndarray, label: np.ndarray, bins: int = 10) -> dict:
    """Expected calibration error over equal-width bins, Brier score, and the reliability table."""
    prob, label = np.asarray(prob, dtype=np.float64), np.asarray(label, dtype=np.float64)
    idx = np.clip((prob * bins).astype(int), 0, bins - 1)
    table, ece = [], 0.0
    for b in range(bins):
        sel = idx == b
        if sel.any():
            conf, acc = prob[sel].mean(), label[sel].mean()
            ece += sel.mean() * abs(conf - acc)
            table.append([b / bins, int(sel.sum()), round(float(conf), 4), round(float(acc), 4)])
    return {"ece": float(ece), "brier": float(np.mean((prob - label) ** 2)), "reliability": table}


def metrics(prob: np.ndarray, label: np.ndarray) -> dict:
    """ROC-AUC, accuracy at 0.5, BCE, ECE, Brier for patch probabilities against 0/1 labels."""
    p = np.clip(np.asarray(prob, dtype=np.float64), 1e-7, 1 - 1e-7)
    y = np.asarray(label, dtype=np.float64)
    cal = calibration(p, y)
    return {
        "auc": roc_auc(p, y), "acc": float(np.mean((p >= 0.5) == (y > 0.5))),
        "bce": float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p))),
        "ece": cal["ece"], "brier": cal["brier"], "n": int(len(y)), "pos_rate": float(y.mean()) if len(y) else 0.0,
    }


def footprint_mask(config: netlib.NetConfig) -> np.ndarray:
    """``(P, P)`` bool: the initial readout region (robot footprint swept along +x)."""
    return netlib._readout_init(config) > 0


def classical_patch_scores(patches: np.ndarray, resolution: float, region: np.ndarray,
                           batch: int = 2048) -> dict[str, np.ndarray]:
    """Classical baseline per patch: the min and the mean of the classical map over ``region``."""
    from m4jax.traversability.classical import classical_traversability

    fn = jax.jit(jax.vmap(lambda p: classical_traversability(p, resolution)))
    r = jnp.asarray(region)
    mins, means = [], []
    for i in range(0, len(patches), batch):
        m = fn(jnp.asarray(patches[i : i + batch]))
        mins.append(np.asarray(jnp.min(jnp.where(r, m, 1.0), axis=(1, 2))))
        means.append(np.asarray(jnp.sum(m * r, axis=(1, 2)) / r.sum()))
    return {"min": np.concatenate(mins), "mean": np.concatenate(means)}


# ------------------------------------------------------------------------------------------ training


def _loss(params, config, x, y):
    """Mean BCE of ``p = exp(-H)``; ``log(1 - p) = log(-expm1(-H))`` computed stably."""
    hz = netlib.patch_hazard(params, config, netlib.hazard(params, config, x))[:, 0]
    hz = jnp.maximum(hz, 1e-6)
    return -jnp.mean(y * (-hz) + (1.0 - y) * jnp.log(-jnp.expm1(-hz)))


@functools.lru_cache(maxsize=8)
def _optimizer(lr: float, weight_decay: float, total_steps: int):
    import optax

    warm = max(1, min(200, total_steps // 20))
    sched = optax.warmup_cosine_decay_schedule(0.0, lr, warm, max(total_steps, warm + 1), lr * 0.02)
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adamw(sched, weight_decay=weight_decay))


@functools.lru_cache(maxsize=8)
def _train_step(ncfg: netlib.NetConfig, lr: float, weight_decay: float, total_steps: int):
    """The jitted update, cached so runs with the same settings in one process compile once."""
    import optax

    tx = _optimizer(lr, weight_decay, total_steps)

    @jax.jit
    def step(params, opt_state, x, y):
        loss, grads = jax.value_and_grad(_loss)(params, ncfg, x, y)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss

    return step


def _batch_indices(cfg: TrainConfig, n_train: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Batch of ``step``: sample indices and mirror flags, a pure function of (seed, step)."""
    spe = n_train // cfg.batch_size
    epoch, pos = divmod(step, spe)
    perm = np.random.default_rng([cfg.seed, 1, epoch]).permutation(n_train)
    idx = perm[pos * cfg.batch_size : (pos + 1) * cfg.batch_size]
    flip = np.random.default_rng([cfg.seed, 2, step]).random(cfg.batch_size) < 0.5
    return idx, flip & cfg.mirror


def net_config_for(cfg: TrainConfig, data: LabelSet) -> netlib.NetConfig:
    channels = cfg.channels or (4 if cfg.arch == "shallow" else 8)
    return netlib.NetConfig(arch=cfg.arch, modes=(cfg.mode,), resolution_m=data.resolution_m,
                            channels=channels, hidden=cfg.hidden, patch_cells=int(data.manifest["patch_cells"]))


def train(cfg: TrainConfig, data: LabelSet | None = None, log=None) -> dict:
    """Run (or resume) training; export the weights; return ``{"metrics", "export", "steps", ...}``.

    ``log`` (optional) is called with each metrics record (a dict) as it is written.
    """
    from tqdm import tqdm

    from m4jax.traversability import checkpoint

    cfg.check_export()
    data = data if data is not None else load_labels(cfg.data, cfg.mode)
    if data.manifest.get("mode") not in (None, cfg.mode):
        raise ValueError(f"labels are for mode {data.manifest.get('mode')!r}, training {cfg.mode!r}")
    run_dir = cfg.run_dir()
    run_dir.mkdir(parents=True, exist_ok=True)
    ident = {**cfg.identity(), "data_hash": data.data_hash}
    cpath, mpath = run_dir / "config.json", run_dir / "metrics.jsonl"
    ckpt_dir = run_dir / "checkpoints"
    saved_steps = checkpoint.steps(ckpt_dir)
    latest = saved_steps[-1] if saved_steps else None
    if latest is not None and not cfg.resume:
        raise ValueError(f"{run_dir} already holds checkpoints (step {latest}); pass --resume to continue "
                         "or choose another --out")
    if cfg.resume and cpath.is_file():
        saved = json.loads(cpath.read_text())
        diff = sorted(k for k in set(saved) | set(ident) if saved.get(k) != ident.get(k))
        if diff:
            raise ValueError(f"cannot resume {run_dir}: settings differ from the original run in {diff}")
    cpath.write_text(json.dumps(ident, indent=1, sort_keys=True))

    tr_idx, va_idx = split_by_seed(data.terrain_seed, cfg.val_fraction, cfg.seed)
    if len(tr_idx) < cfg.batch_size:
        raise ValueError(f"only {len(tr_idx)} training patches, fewer than batch_size={cfg.batch_size}")
    ncfg = net_config_for(cfg, data)
    x_tr, y_tr = data.patches[tr_idx], data.label[tr_idx].astype(np.float32)
    x_va, y_va = data.patches[va_idx], data.label[va_idx]
    spe = len(tr_idx) // cfg.batch_size
    total = cfg.epochs * spe
    stop = min(total, cfg.max_steps) if cfg.max_steps > 0 else total
    tx = _optimizer(cfg.lr, cfg.weight_decay, total)

    params = {k: jnp.asarray(v) for k, v in netlib.init_params(ncfg, cfg.seed).items()}
    opt_state = tx.init(params)
    step, loss_sum, loss_n = 0, 0.0, 0.0
    if latest is not None:
        target = {"params": params, "opt_state": opt_state, "step": np.zeros((), np.int64),
                  "losses": np.zeros((2,), np.float64)}
        restored, _ = checkpoint.restore(ckpt_dir, target)
        params = jax.tree.map(jnp.asarray, restored["params"])
        opt_state = jax.tree.map(jnp.asarray, restored["opt_state"])
        step = int(restored["step"])
        loss_sum, loss_n = (float(v) for v in restored["losses"])
        if mpath.is_file():  # drop records written after the checkpoint (they will be written again)
            keep = [ln for ln in mpath.read_text().splitlines() if ln.strip() and json.loads(ln)["step"] <= step]
            mpath.write_text("".join(k + "\n" for k in keep))
    elif mpath.is_file():
        mpath.unlink()

    train_step = _train_step(ncfg, cfg.lr, cfg.weight_decay, total)

    def evaluate(params, step, train_loss):
        net = netlib.TraversabilityNet(ncfg, {k: np.asarray(v) for k, v in params.items()})
        prob = netlib.predict_patches(net, x_va)[:, 0]
        rec = {"step": step, "epoch": round(step / spe, 3), "train_loss": train_loss}
        rec.update({f"val_{k}": v for k, v in metrics(prob, y_va).items()})
        with open(mpath, "a") as f:
            f.write(json.dumps(rec) + "\n")
        if log is not None:
            log(rec)
        return rec

    def save(step):
        state = {"params": params, "opt_state": opt_state, "step": np.asarray(step, np.int64),
                 "losses": np.asarray([loss_sum, loss_n], np.float64)}  # the running train loss, for exact logs
        checkpoint.save(ckpt_dir, step, state)

    eval_every = max(1, spe // max(1, cfg.evals_per_epoch))
    bar = tqdm(total=stop, initial=step, disable=not cfg.progress, file=sys.stderr, desc=f"train {cfg.mode}")
    rec, t0 = None, time.time()
    while step < stop:
        idx, flip = _batch_indices(cfg, len(tr_idx), step)
        x = x_tr[idx]
        x = np.where(flip[:, None, None], x[:, ::-1, :], x)  # mirror y (axis 0 = y left)
        params, opt_state, loss = train_step(params, opt_state, jnp.asarray(x), jnp.asarray(y_tr[idx]))
        step += 1
        loss_sum, loss_n = loss_sum + float(loss), loss_n + 1
        bar.update(1)
        if step % eval_every == 0 or step == stop:
            rec = evaluate(params, step, loss_sum / loss_n)
            loss_sum, loss_n = 0.0, 0.0
            bar.set_postfix(loss=f"{rec['train_loss']:.3f}", auc=f"{rec['val_auc']:.3f}")
        if step % cfg.ckpt_every == 0 or step == stop:
            save(step)
    bar.close()
    if rec is None:  # resumed at the end: re-read the last record
        lines = [ln for ln in mpath.read_text().splitlines() if ln.strip()]
        rec = json.loads(lines[-1])

    final = netlib.TraversabilityNet(ncfg, {k: np.asarray(v) for k, v in params.items()})
    region = footprint_mask(ncfg)
    classical = {}
    if cfg.classical_baseline:
        cs = classical_patch_scores(x_va, ncfg.resolution_m, region)
        classical = {f"classical_{k}_auc": roc_auc(v, y_va) for k, v in cs.items()}
    manifest = data.manifest
    meta = {
        "mode": cfg.mode, "resolution_m": ncfg.resolution_m, "data_hash": data.data_hash,
        "metrics": {**{k: v for k, v in rec.items()}, **classical},
        "trained_on": {
            "data": str(Path(cfg.data)), "n": int(len(data.label)), "n_train": int(len(tr_idx)),
            "n_val": int(len(va_idx)), "train_seeds": int(len(np.unique(data.terrain_seed[tr_idx]))),
            "val_seeds": int(len(np.unique(data.terrain_seed[va_idx]))),
            "label_config": manifest.get("config", {}), "source": manifest.get("source", "m4jax label"),
        },
        "train_config": {**cfg.identity(), "steps": step},
        "train_wall_s": round(time.time() - t0, 1),
    }
    export = netlib.save_weights(cfg.export_path(), final, meta)
    return {"metrics": meta["metrics"], "export": str(export), "steps": step, "model": final}


# ------------------------------------------------------------------------------------------ synthetic task


def synthetic_rule(patches: np.ndarray, resolution: float, region: np.ndarray, max_step_m: float = 0.06) -> np.ndarray:
    """A known labelling rule for tests: traversable iff no height jump over 1-2 cells inside ``region``
    exceeds ``max_step_m``. Brute-force NumPy, independent of the net."""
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
    """Write a label dataset in the CONTRACTS.md format whose labels follow :func:`synthetic_rule`.

    Patches are cut, at random centres and headings, out of :func:`m4jax.terrain.generate.generate` maps
    (``terrains`` seeds), rotated so the heading is +x and centre-subtracted, like the MJX labeller does.
    """
    from scipy.ndimage import map_coordinates

    from m4jax.terrain.generate import generate

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    side = 160
    ncfg = netlib.NetConfig(patch_cells=patch_cells, resolution_m=resolution)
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
        tmp = directory / (name + ".tmp.npz")
        np.savez(tmp, **{k: v[s0 : s0 + shard_size] for k, v in cols.items()})
        os.replace(tmp, directory / name)
        shards.append({"file": name, "n": int(min(shard_size, len(pats) - s0)), "sha256": netlib.file_sha256(directory / name)})
    manifest = {"mode": mode, "resolution_m": resolution, "patch_cells": patch_cells, "n": int(len(pats)),
                "seed": seed, "source": "synthetic rule (m4jax.traversability.train.synthetic_rule), not MJX",
                "config": {"rule": "max 1-2 cell height jump in the swept footprint <= 0.06 m", "terrains": terrains,
                           "dataset": {"terrain_cells": side, "generator": gen_opts}},
                "shards": shards}
    (directory / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return directory


# ------------------------------------------------------------------------------------------ compact label sets


_COMPACT_COLS = ("label", "terrain_seed", "yaw", "advance_m", "x_m", "y_m")


def write_compact(directory: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Save a label set without its patches (a few MB instead of ~1 GB) to carry it to a GPU machine.

    Needs the labeller's ``x_m``/``y_m`` fields. :func:`read_compact` regenerates the patches from the
    terrain seeds exactly as the labeller cut them and checks them against the sha256 stored here.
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
    np.savez_compressed(path, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **cols)
    return path


def _crop_module():
    """The labeller's crop code (m4jax/sim/crops.py) without importing m4jax.sim (which needs mujoco)."""
    import importlib.util

    path = Path(netlib.__file__).resolve().parents[1] / "sim" / "crops.py"
    spec = importlib.util.spec_from_file_location("_m4jax_sim_crops", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rebuild_terrain(args):
    seed, rows, lab, ds = args
    from m4jax.terrain.generate import generate

    crops = _crop_module()
    res = float(lab["model"]["resolution_m"])
    n = int(lab["model"]["hfield_cells"])
    xs = (np.arange(n) - 0.5 * (n - 1)) * res  # m4jax.sim.model.hfield_xy
    hmap = generate(int(seed), (ds["terrain_cells"],) * 2, res, **ds.get("generator", {}))
    out = [crops.crop_np(hmap, res, np.float64(x), np.float64(y), np.float64(w), xs) for x, y, w in rows]
    return crops.patch_from_crop(np.stack(out), int(lab["patch_cells"])).astype(np.float32)


def read_compact(path: str | os.PathLike, workers: int = 0) -> LabelSet:
    """Inverse of :func:`write_compact`: regenerate the patches (in ``workers`` processes) and verify them."""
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

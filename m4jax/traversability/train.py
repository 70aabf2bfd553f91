"""Train a traversability net on label shards: optax, held-out terrain seeds, safetensors checkpoints, exact resume.

Data: a label dataset directory (:mod:`m4jax.traversability.data`: ``manifest.json`` + ``shard_XXXXX.npz``).
Validation is on whole terrains (``terrain_seed``) the net never saw. The loss is the binary cross-entropy of
the patch probability ``exp(-patch_hazard)`` (:func:`m4jax.traversability.forward.patch_hazard`).

Determinism: the batch of step ``s`` (indices and mirror flags) is a function of ``(seed, s)`` alone, the
state saved at a checkpoint is everything the next step reads (params, optimizer state, step), so a run
killed at any moment and restarted with ``resume=True`` ends with bit-identical weights.

Run directory: ``config.json`` (the settings that change the weights, :meth:`TrainConfig.identity`, plus the
data hash), ``metrics.jsonl`` (one JSON record per evaluation) and ``checkpoints/``
(:mod:`m4jax.traversability.checkpoint`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.traversability.config import NetConfig, footprint_mask, init_params
from m4jax.traversability.data import LabelSet, load_labels, split_by_seed
from m4jax.traversability.forward import hazard, patch_hazard
from m4jax.traversability.metrics import classical_patch_scores, metrics, roc_auc
from m4jax.traversability.predict import predict_patches
from m4jax.traversability.weights import TraversabilityNet, save_weights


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
        """The run directory: ``out``, else ``out/train_<mode>``."""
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


# ------------------------------------------------------------------------------------------ training


def _loss(params, config, x, y):
    """Mean BCE of ``p = exp(-H)`` for patches ``x`` ``(B, P, P)`` and labels ``y`` ``(B,)``;
    ``log(1 - p) = log(-expm1(-H))`` computed stably."""
    hz = patch_hazard(params, config, hazard(params, config, x))[:, 0]
    hz = jnp.maximum(hz, 1e-6)
    return -jnp.mean(y * (-hz) + (1.0 - y) * jnp.log(-jnp.expm1(-hz)))


@functools.lru_cache(maxsize=8)
def _optimizer(lr: float, weight_decay: float, total_steps: int):
    """AdamW with gradient clipping at norm 1; linear warm-up (``min(200, total/20)`` steps) to ``lr``, then
    cosine decay to ``lr / 50`` at ``total_steps``."""
    import optax

    warm = max(1, min(200, total_steps // 20))
    sched = optax.warmup_cosine_decay_schedule(0.0, lr, warm, max(total_steps, warm + 1), lr * 0.02)
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adamw(sched, weight_decay=weight_decay))


@functools.lru_cache(maxsize=8)
def _train_step(ncfg: NetConfig, lr: float, weight_decay: float, total_steps: int):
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


def net_config_for(cfg: TrainConfig, data: LabelSet) -> NetConfig:
    """The :class:`NetConfig` that ``cfg`` trains on ``data`` (its resolution and patch size)."""
    channels = cfg.channels or (4 if cfg.arch == "shallow" else 8)
    return NetConfig(arch=cfg.arch, modes=(cfg.mode,), resolution_m=data.resolution_m,
                     channels=channels, hidden=cfg.hidden, patch_cells=int(data.manifest["patch_cells"]))


def train(cfg: TrainConfig, data: LabelSet | None = None, log=None) -> dict:
    """Run (or resume) training; export the weights; return ``{"metrics", "export", "steps", "model"}``.

    ``log`` (optional) is called with each metrics record (a dict) as it is written. One run per run folder:
    a second concurrent run on the same ``out`` raises :class:`m4jax._lock.FolderLocked` (so ``metrics.jsonl``
    never gets two writers).
    """
    from m4jax._lock import folder_lock

    cfg.check_export()
    with folder_lock(cfg.run_dir(), "m4jax train"):
        return _train(cfg, data, log)


def _train(cfg: TrainConfig, data: LabelSet | None, log) -> dict:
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

    params = {k: jnp.asarray(v) for k, v in init_params(ncfg, cfg.seed).items()}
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
        net = TraversabilityNet(ncfg, {k: np.asarray(v) for k, v in params.items()})
        prob = predict_patches(net, x_va)[:, 0]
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

    final = TraversabilityNet(ncfg, {k: np.asarray(v) for k, v in params.items()})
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
        **({"ground_physics_sha256": manifest["ground_physics_sha256"]} if "ground_physics_sha256" in manifest else {}),
        "train_wall_s": round(time.time() - t0, 1),
    }
    export = save_weights(cfg.export_path(), final, meta)
    return {"metrics": meta["metrics"], "export": str(export), "steps": step, "model": final}



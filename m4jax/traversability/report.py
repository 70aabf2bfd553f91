"""Net vs classical vs MJX ground truth on held-out terrain: a table and a figure.

``python -m m4jax.traversability.report --data data/labels_drive`` (or :func:`report` from Python) scores the
held-out terrain seeds of a label set (the same seed split the net was trained with, read from its metadata)
with

* the net's patch readout (what it was trained to predict: ``exp(-patch_hazard)``),
* the net's per-cell map reduced by the fixed robot footprint (min over the swept rectangle: the planner's view),
* the classical map (:func:`m4jax.traversability.classical_traversability`) reduced the same way (min), and by
  the mean over the same rectangle (the classical score's best readout on these labels),

against the MJX labels, and draws ROC curves plus one held-out terrain with both maps and the labelled
start poses on it.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path, write_text
from m4jax._table import markdown_table
from m4jax.traversability.config import footprint_mask
from m4jax.traversability.data import LabelSet, load_labels, split_by_seed
from m4jax.traversability.forward import hazard
from m4jax.traversability.metrics import classical_patch_scores, metrics
from m4jax.traversability.predict import predict, predict_patches
from m4jax.traversability.weights import TraversabilityNet, default_model, load_weights


@dataclasses.dataclass(frozen=True)
class ReportConfig:
    """Compare the traversability net with the classical baseline on held-out MJX labels."""

    data: Path
    """Label dataset directory."""
    weights: Path | None = None
    """Weights file (default: the shipped models/traversability_<mode>.safetensors)."""
    mode: str = "drive"
    out: Path = Path("out/report")
    """Folder for report_<mode>.md / .png / .json."""
    max_patches: int = 60000
    """Score at most this many held-out patches (a seeded subset)."""


def _best_acc(score: np.ndarray, label: np.ndarray) -> tuple[float, float]:
    """Best accuracy over thresholds and that threshold."""
    order = np.argsort(score)
    s, y = score[order], label[order].astype(bool)
    # Threshold between sorted scores: predict positive for score >= t.
    neg_below = np.concatenate([[0], np.cumsum(~y)])
    pos_above = np.concatenate([[0], np.cumsum(y[::-1])])[::-1]
    acc = (neg_below + pos_above) / len(y)
    i = int(np.argmax(acc))
    return float(acc[i]), float(s[i] if i < len(s) else 1.0)


def _roc(score, label, n=200):
    t = np.quantile(score, np.linspace(0, 1, n))
    y = label.astype(bool)
    tpr = np.array([(score[y] >= v).mean() for v in t])
    fpr = np.array([(score[~y] >= v).mean() for v in t])
    return fpr, tpr


def _extra_columns(directory: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Optional per-row fields (``x_m``, ``y_m``) in manifest order, valid rows only (as load_labels)."""
    man = json.loads((directory / "manifest.json").read_text())
    out = {k: [] for k in names}
    for sh in man["shards"]:
        with np.load(directory / sh["file"], allow_pickle=False) as z:
            if not all(k in z.files for k in names):
                return {}
            keep = np.asarray(z["valid"]).astype(bool) if "valid" in z.files else slice(None)
            for k in names:
                out[k].append(np.asarray(z[k])[keep])
    return {k: np.concatenate(v) for k, v in out.items()}


def report(cfg: ReportConfig, model: TraversabilityNet | None = None,
           data: LabelSet | None = None) -> dict:
    """Score held-out ``(N, P, P)`` patches; write ``report_<mode>.{md,json,png}`` into ``cfg.out``; return the
    numbers (``table``, ``figure`` path, ``results``)."""
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from m4jax.traversability.classical import classical_traversability

    if model is None:
        model = load_weights(cfg.weights) if cfg.weights else default_model(cfg.mode)
        if model is None:
            raise FileNotFoundError(f"no weights for mode {cfg.mode!r}: pass --weights or train one (m4jax train)")
    data = data if data is not None else load_labels(cfg.data, cfg.mode)
    tcfg = model.metadata.get("train_config", {})
    _, va = split_by_seed(data.terrain_seed, tcfg.get("val_fraction", 0.2), tcfg.get("seed", 0))
    if model.metadata.get("data_hash") not in (None, data.data_hash):
        print("note: these labels are not the ones the net was trained on (data hash differs)", file=sys.stderr)
    if len(va) > cfg.max_patches:
        va = np.sort(np.random.default_rng(0).choice(va, cfg.max_patches, replace=False))
    x, y = data.patches[va], data.label[va]
    ncfg = model.config
    region = footprint_mask(ncfg)

    scores = {"net (patch readout)": predict_patches(model, x)[:, 0]}
    params = {k: jnp.asarray(v) for k, v in model.params.items()}
    cell = []
    for i in range(0, len(x), 4096):
        hz = hazard(params, ncfg, jnp.asarray(x[i : i + 4096]))[:, :, :, 0, 0]
        cell.append(np.asarray(jnp.min(jnp.where(jnp.asarray(region), jnp.exp(-hz), 1.0), axis=(1, 2))))
    scores["net map, footprint min"] = np.concatenate(cell)
    cls = classical_patch_scores(x, ncfg.resolution_m, region)
    scores["classical, footprint min"] = cls["min"]
    scores["classical, footprint mean"] = cls["mean"]

    rows, results = [], {}
    for name, s in scores.items():
        m = metrics(s, y)
        best, thr = _best_acc(s, y)
        results[name] = {**m, "best_acc": best, "best_threshold": thr}
        rows.append([name, f"{m['auc']:.4f}", f"{m['acc']:.3f}", f"{best:.3f} @ {thr:.2f}", f"{m['ece']:.3f}"])
    trained_on = model.metadata.get("trained_on", {})
    table = markdown_table(["method", "ROC-AUC", "acc @ 0.5", "best acc @ thr", "ECE"], rows)
    header = (f"Held-out terrain: {len(np.unique(data.terrain_seed[va]))} terrain seeds never seen in training, "
              f"{len(y)} MJX-labelled start poses ({y.mean():.1%} traversable), mode {cfg.mode!r}. "
              f"Net: {ncfg.arch}, trained on {trained_on.get('n_train', '?')} labels "
              f"({trained_on.get('source', '?')}).")
    text = f"{header}\n\n{table}\n"

    # ---- figure: ROC curves + one held-out terrain with the two maps and the labelled starts.
    fig, axes = plt.subplots(1, 4, figsize=(20, 5))
    for name, s in scores.items():
        fpr, tpr = _roc(s, y)
        axes[0].plot(fpr, tpr, label=f"{name} ({results[name]['auc']:.3f})")
    axes[0].plot([0, 1], [0, 1], "k:", lw=0.5)
    axes[0].set(xlabel="false positive rate", ylabel="true positive rate", title="ROC on held-out terrain")
    axes[0].legend(fontsize=8, loc="lower right")
    extra = _extra_columns(Path(cfg.data), ("x_m", "y_m"))
    gen = data.manifest.get("config", {}).get("dataset", {})
    if extra and "terrain_cells" in gen:
        from m4jax.terrain.generate import generate

        seed = int(data.terrain_seed[va][0])
        nside = int(gen["terrain_cells"])
        hmap = generate(seed, (nside, nside), ncfg.resolution_m, **gen.get("generator", {}))
        net_map = np.asarray(predict(model, hmap, ncfg.resolution_m))
        cls_map = np.asarray(classical_traversability(hmap, ncfg.resolution_m))
        sel = np.flatnonzero(data.terrain_seed == seed)
        ext = (0, nside * ncfg.resolution_m, 0, nside * ncfg.resolution_m)
        for ax, img, title, cmap in ((axes[1], hmap, f"held-out terrain {seed} (m)", "terrain"),
                                     (axes[2], cls_map, "classical", "RdYlGn"),
                                     (axes[3], net_map, "net (orientation-free)", "RdYlGn")):
            im = ax.imshow(img, origin="lower", extent=ext, cmap=cmap, **({} if cmap == "terrain" else {"vmin": 0, "vmax": 1}))
            fig.colorbar(im, ax=ax, fraction=0.046)
            ax.set(title=title, xlabel="x (m)", ylabel="y (m)")
        for ax in axes[1:]:
            lab = data.label[sel].astype(bool)
            u, v = np.cos(data.yaw[sel]), np.sin(data.yaw[sel])
            ax.quiver(extra["x_m"][sel][lab], extra["y_m"][sel][lab], u[lab], v[lab], color="blue", scale=30, width=0.004)
            ax.quiver(extra["x_m"][sel][~lab], extra["y_m"][sel][~lab], u[~lab], v[~lab], color="black", scale=30, width=0.004)
        axes[1].set_title(f"held-out terrain {seed}: MJX starts (blue ok, black fail)")
    else:
        for ax in axes[1:]:
            ax.axis("off")
    fig.tight_layout()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    png = out / f"report_{cfg.mode}.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    write_text(out / f"report_{cfg.mode}.md", text + f"\n![report]({png.name})\n")
    write_text(out / f"report_{cfg.mode}.json", json.dumps(results, indent=1))
    return {"table": text, "figure": str(png), "results": results}


def main(argv: list[str] | None = None) -> int:
    """``python -m m4jax.traversability.report [options]``; returns the exit code (2 on bad input)."""
    import tyro

    cfg = tyro.cli(ReportConfig, args=list(sys.argv[1:] if argv is None else argv),
                   prog="python -m m4jax.traversability.report")
    try:
        res = report(cfg)
    except (ValueError, FileNotFoundError) as err:
        print(f"report: {err}", file=sys.stderr)
        return 2
    print(res["table"])
    print(f"figure: {res['figure']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Scores against 0/1 labels: ROC-AUC, calibration (ECE, Brier), the training metrics, and the classical baseline.

Scores and probabilities are ``(N,)`` arrays, labels ``(N,)`` 0/1 (1 = traversable).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def roc_auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` ``(N,)`` against ``label`` ``(N,)`` bool (Mann-Whitney U with
    average ranks for ties); NaN if one class is absent."""
    from scipy.stats import rankdata

    score, label = np.asarray(score, dtype=np.float64), np.asarray(label).astype(bool)
    n_pos, n_neg = int(label.sum()), int((~label).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[label].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def calibration(prob: np.ndarray, label: np.ndarray, bins: int = 10) -> dict:
    """Expected calibration error over equal-width bins, Brier score, and the reliability table, for ``prob``
    ``(N,)`` in [0, 1] against ``label`` ``(N,)`` 0/1."""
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
    """ROC-AUC, accuracy at 0.5, BCE, ECE, Brier for patch probabilities ``prob`` ``(N,)`` against 0/1 labels ``(N,)``."""
    p = np.clip(np.asarray(prob, dtype=np.float64), 1e-7, 1 - 1e-7)
    y = np.asarray(label, dtype=np.float64)
    cal = calibration(p, y)
    return {
        "auc": roc_auc(p, y), "acc": float(np.mean((p >= 0.5) == (y > 0.5))),
        "bce": float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p))),
        "ece": cal["ece"], "brier": cal["brier"], "n": int(len(y)), "pos_rate": float(y.mean()) if len(y) else 0.0,
    }



def classical_patch_scores(patches: np.ndarray, resolution: float, region: np.ndarray,
                           batch: int = 2048) -> dict[str, np.ndarray]:
    """Classical baseline per patch: the min and the mean of the classical map over ``region``.

    ``patches``: ``(N, P, P)`` heights in metres; ``region``: ``(P, P)`` bool. Returns ``{"min", "mean"}``, each ``(N,)``.
    """
    from m4jax.traversability.classical import classical_traversability

    fn = jax.jit(jax.vmap(lambda p: classical_traversability(p, resolution)))
    r = jnp.asarray(region)
    mins, means = [], []
    for i in range(0, len(patches), batch):
        m = fn(jnp.asarray(patches[i : i + batch]))
        mins.append(np.asarray(jnp.min(jnp.where(r, m, 1.0), axis=(1, 2))))
        means.append(np.asarray(jnp.sum(m * r, axis=(1, 2)) / r.sum()))
    return {"min": np.concatenate(mins), "mean": np.concatenate(means)}



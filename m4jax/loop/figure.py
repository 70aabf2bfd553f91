"""Matplotlib figure of a closed-loop run from its log (:mod:`m4jax.loop.log`).

Left: the true terrain, the executed trajectory coloured by mode (drive, morph, fly), the loop's first and last
plan, start and goal. Right: measured energy over time per actuator group (stacked, cumulative) beside the
true-map plan's prediction (its cumulative energy over its own time).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path
from m4jax.planning.figure import MODE_COLOURS

RUN_COLOURS = {**MODE_COLOURS, "morph": "#f4a261"}
GROUP_COLOURS = {"wheels": "#7b2cbf", "hips": "#f4a261", "rotors": "#2a9d8f", "avionics": "#9ca3af"}


def _plans(d) -> list[tuple[np.ndarray, np.ndarray]]:
    if "plans_waypoints" not in d:
        return []
    idx, wps, modes = d["plans_index"], d["plans_waypoints"], d["plans_modes"]
    return [(wps[idx == i], modes[idx == i]) for i in range(int(idx.max()) + 1)]


def _draw_path(ax, wps, modes, **kw) -> None:
    """A polyline split where its mode changes, each piece in its mode's colour."""
    if not len(wps):
        return
    cut = np.flatnonzero(modes[1:] != modes[:-1]) + 1
    for a, b in zip(np.r_[0, cut], np.r_[cut, len(wps)]):
        piece = wps[max(a - 1, 0):b]  # overlap one point so the pieces join
        ax.plot(piece[:, 0], piece[:, 1], color=RUN_COLOURS.get(str(modes[a]), "k"), **kw)


def draw_run(png: str | os.PathLike, log: str | os.PathLike) -> Path:
    """Draw the run log at ``log`` (a ``.npz`` the loop wrote) to ``png``, atomically; returns ``png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    with np.load(log, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    summary = json.loads(str(d["summary_json"])) if "summary_json" in d else {}
    h, res, origin = d["height"], float(d["resolution"]), d["origin"]
    extent = (origin[0], origin[0] + h.shape[1] * res, origin[1], origin[1] + h.shape[0] * res)
    fig, (ax, ax_e) = plt.subplots(1, 2, figsize=(14, 5.5), constrained_layout=True,
                                   gridspec_kw={"width_ratios": [1.25, 1]})
    im = ax.imshow(h, origin="lower", extent=extent, cmap="gist_earth", alpha=0.85)
    fig.colorbar(im, ax=ax, label="terrain height m", shrink=0.8)
    plans = _plans(d)
    for k, style, lbl in ((0, "--", "first plan"), (len(plans) - 1, ":", "last plan")):
        if k < 0 or (k == 0 and lbl == "last plan"):
            continue
        wps = plans[k][0]
        ax.plot(wps[:, 0], wps[:, 1], style, color="white", lw=1.6, alpha=0.9, label=lbl)
    pos, modes = d["poses"][:, :3], np.asarray(d["modes"])
    _draw_path(ax, pos, modes, lw=2.4)
    ax.plot(*d["start"], "^", color="lime", ms=10, mec="k", label="start")
    ax.plot(*d["goal"], "*", color="red", ms=14, mec="k", label="goal")
    if len(pos):
        ax.plot(*pos[-1, :2], "o", color="yellow", ms=7, mec="k", label="end")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color=RUN_COLOURS[m], lw=2.4, label=f"executed: {m}") for m in ("drive", "morph", "fly")
                if m in set(modes)]
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.8)
    title = summary.get("scenario", Path(log).stem)
    outcome = summary.get("cause", "success" if summary.get("success") else summary.get("status", ""))
    ax.set_title(f"{title}: {summary.get('robot', '')} ({summary.get('map', '')} map) - {outcome}", fontsize=10)
    ax.set_xlabel("x m")
    ax.set_ylabel("y m")

    t = d["times"]
    if "energy_group_J" in d and len(t):
        groups = [str(g) for g in d["energy_groups"]]
        ax_e.stackplot(t, d["energy_group_J"].T, labels=[f"measured: {g}" for g in groups],
                       colors=[GROUP_COLOURS.get(g, "k") for g in groups], alpha=0.8)
    elif len(t):
        ax_e.plot(t, d["energy_actuator_J"], color="k", label="measured (total)")
    if "predicted_t" in d:
        ax_e.plot(d["predicted_t"], d["predicted_J"], "--", color="k", lw=1.8, label="predicted (true-map plan)")
    if len(t):
        ax_e.plot(t, d["energy_model_J"], ":", color="#1d4ed8", lw=1.5, label="energy model on the executed path")
    ax_e.set_xlabel("time s")
    ax_e.set_ylabel("cumulative energy J")
    ax_e.set_title(f"measured {summary.get('energy_actuator_J', float('nan')):.0f} J vs predicted "
                   f"{summary.get('predicted_J', float('nan')):.0f} J", fontsize=10)
    ax_e.legend(loc="upper left", fontsize=7)
    ax_e.grid(alpha=0.3)
    try:
        with atomic_path(png, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return Path(png)

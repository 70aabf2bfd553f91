"""Matplotlib figure of a plan: terrain, per-mode costmap, and the M4 and drone paths coloured by mode.

The costmap panel shows, per cell, the cost of one metre east in the cheapest allowed mode on a log colour scale
(driving and flying differ ~1000-fold); a white outline separates cells by which mode is cheapest; grey cells allow
no move east. The drone's path is dashed with a white halo and drawn 3 points up and right of its true place, so
it shows where it runs under the M4's."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from m4jax._atomic import atomic_path

MODE_COLOURS = {"drive": "#7b2cbf", "crouch": "#f08c14", "fly": "#2a9d8f", "segway": "#e76f51", "drone": "#1d4ed8"}


def draw_plan(path, height, grid, m4, drone=None, title: str = "") -> Path:
    """Draw terrain ``height`` ``(H, W)`` on ``grid`` and the costmap, with the paths of ``m4`` (and ``drone``), as a
    PNG written atomically at ``path`` (PNG whatever its extension); returns ``path``.

    Raises ``IsADirectoryError`` / ``ValueError`` if ``path`` exists and is not a regular file.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patheffects as pe
    import matplotlib.pyplot as plt
    from matplotlib import transforms
    from matplotlib.colors import LogNorm

    extent = (grid.origin[0], grid.origin[0] + grid.size[0], grid.origin[1], grid.origin[1] + grid.size[1])
    fig, axes = plt.subplots(1, 2, figsize=(13, 5), constrained_layout=True)
    im = axes[0].imshow(height, origin="lower", extent=extent, cmap="terrain")
    fig.colorbar(im, ax=axes[0], label="height m")
    axes[0].set_title(f"{title} terrain")
    # Costmap: per-metre cost of the cheapest allowed mode at each cell (J/m), on a log scale: driving costs a few
    # J/m and flying ~2 kJ/m, so on a linear scale every drivable cell looks alike.
    move = np.asarray(m4.graph.move)
    east = np.where(np.isfinite(move[:, 0]), move[:, 0], np.inf)
    per_m = east.min(axis=0) / grid.resolution
    per_m = np.where(np.isfinite(per_m) & (per_m > 0), per_m, np.nan)  # off-map edge column, nothing allowed
    cheapest = np.argmin(east, axis=0)
    finite = per_m[np.isfinite(per_m)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (1.0, 10.0)
    cmap = matplotlib.colormaps["magma"].with_extremes(bad="#9ca3af")
    im = axes[1].imshow(per_m, origin="lower", extent=extent, cmap=cmap,
                        norm=LogNorm(vmin=lo, vmax=max(hi, lo * 1.01)))
    fig.colorbar(im, ax=axes[1], label="J per metre east, cheapest allowed mode (log scale)")
    if len(m4.mode_names) > 1 and (cheapest > 0).any() and (cheapest == 0).any():
        axes[1].contour(*grid.cell_centers(), cheapest, levels=[0.5], colors="white", linewidths=0.6)
    axes[1].set_title("multimodal costmap (cheapest mode, log scale)")
    costmap_note = (f"x m\nwhite outline: where the cheapest mode changes ({m4.mode_names[0]} in the dark areas); "
                    "grey: no move east allowed")
    # The drone's path often runs under the M4's: draw it dashed, offset by a few points, with a white halo.
    shift = {ax: transforms.offset_copy(ax.transData, fig=fig, x=3, y=3, units="points") for ax in axes}
    for ax in axes:
        for seg in m4.segments:
            ax.plot(seg.waypoints[:, 0], seg.waypoints[:, 1], "-o", ms=2.5, lw=2.2,
                    color=MODE_COLOURS.get(seg.mode, "k"), label=f"M4 {seg.mode}")
        if drone is not None and drone.reachable:
            ax.plot(drone.waypoints[:, 0], drone.waypoints[:, 1], "--", lw=1.6, color=MODE_COLOURS["drone"],
                    transform=shift[ax], label="drone (drawn 3 pt up-right)",
                    path_effects=[pe.Stroke(linewidth=3.2, foreground="white"), pe.Normal()])
        if m4.reachable:
            ax.plot(*m4.waypoints[0, :2], "g^", ms=9)
            ax.plot(*m4.waypoints[-1, :2], "r*", ms=12)
        handles, labels = ax.get_legend_handles_labels()
        uniq = dict(zip(labels, handles))
        ax.legend(uniq.values(), uniq.keys(), loc="upper left", fontsize=8)
        ax.set_xlabel(costmap_note if ax is axes[1] else "x m", fontsize=8 if ax is axes[1] else None)
        ax.set_ylabel("y m")
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return Path(path)

"""Matplotlib figure of a plan: terrain, per-mode costmap, and the M4 and drone paths coloured by mode."""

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
    import matplotlib.pyplot as plt

    extent = (grid.origin[0], grid.origin[0] + grid.size[0], grid.origin[1], grid.origin[1] + grid.size[1])
    fig, axes = plt.subplots(1, 2, figsize=(13, 5), constrained_layout=True)
    im = axes[0].imshow(height, origin="lower", extent=extent, cmap="terrain")
    fig.colorbar(im, ax=axes[0], label="height m")
    axes[0].set_title(f"{title} terrain")
    # Costmap: per-metre cost of the cheapest allowed mode at each cell (J/m).
    move = np.asarray(m4.graph.move)
    east = np.where(np.isfinite(move[:, 0]), move[:, 0], np.inf)
    per_m = east.min(axis=0) / grid.resolution
    per_m = np.where(np.isfinite(per_m), per_m, np.nan)  # off-map edge column
    cheapest = np.argmin(east, axis=0)
    im = axes[1].imshow(per_m, origin="lower", extent=extent, cmap="magma", vmin=0)
    fig.colorbar(im, ax=axes[1], label="J per metre east (cheapest allowed mode)")
    axes[1].contour(*grid.cell_centers(), cheapest, levels=[0.5], colors="white", linewidths=0.5)
    axes[1].set_title("multimodal costmap")
    for ax in axes:
        if drone is not None and drone.reachable:
            ax.plot(drone.waypoints[:, 0], drone.waypoints[:, 1], "--", color=MODE_COLOURS["drone"], label="drone")
        for seg in m4.segments:
            ax.plot(seg.waypoints[:, 0], seg.waypoints[:, 1], "-o", ms=2.5, lw=2,
                    color=MODE_COLOURS.get(seg.mode, "k"), label=f"M4 {seg.mode}")
        if m4.reachable:
            ax.plot(*m4.waypoints[0, :2], "g^", ms=9)
            ax.plot(*m4.waypoints[-1, :2], "r*", ms=12)
        handles, labels = ax.get_legend_handles_labels()
        uniq = dict(zip(labels, handles))
        ax.legend(uniq.values(), uniq.keys(), loc="upper left", fontsize=8)
        ax.set_xlabel("x m")
        ax.set_ylabel("y m")
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return Path(path)

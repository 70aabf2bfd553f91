"""The M4 with more of its modes: drive, crouch and fly, with a switch row for every pair it can morph between.

:func:`m4_modes` is the calibrated model (:func:`~m4jax.planning.calibrated.calibrated_modes`: drive, fly and
their morphs, ``models/energy_m4.json``) plus the crouch posture (legs splayed 45 deg: lower, wider track). The
ground modes are gated by the nets trained on slope-rich labels (terrains tilted 0-40 deg, where the postures
differ: the rover tips on side slopes the crouch holds), layers :data:`DRIVE_LAYER` and :data:`CROUCH_LAYER`
(``models/traversability_<layer>.safetensors``; the classical score where a file is missing). The crouch row and the drive <-> crouch switches are measured rollout
powers: ``python -m m4jax.loop.mode_energy`` drives ``models/m4.xml`` in C MuJoCo in each posture and meters it
with the physical power model; the result ships as ``models/energy_modes.json``. Crouch <-> fly take the
calibrated drive <-> fly rows (the same follower tasks: morph, take-off or landing; the hips travel half as far,
so the hip work is an upper bound).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

from m4jax.planning.modes import EnergyModel, Mode, Switch

DRIVE_LAYER = "drive_slopes"
"""Traversability layer of the drive row."""
CROUCH_LAYER = "crouch_slopes"
"""Traversability layer of the crouch row."""
MODES_FILE = Path(__file__).resolve().parent.parent.parent / "models" / "energy_modes.json"
"""The shipped measurement of the crouch row (``python -m m4jax.loop.mode_energy``)."""


@functools.lru_cache(maxsize=4)
def _load(path: str) -> dict:
    doc = json.loads(Path(path).read_text())
    if doc.get("format") != "m4jax-modes-1" or "crouch" not in doc.get("modes", {}):
        raise ValueError(f"{path}: not an m4jax mode measurement (format m4jax-modes-1 with a 'crouch' row)")
    return doc


def m4_modes(base: EnergyModel, path: str | Path | None = None, **overrides) -> EnergyModel:
    """Drive, crouch and fly with the six switches between them (``energy_model("m4_modes")`` passes the
    calibrated model as ``base``).

    Args:
        base: a drive-and-fly model whose drive and fly rows and morphs are kept
            (:func:`~m4jax.planning.calibrated.calibrated_modes`).
        path: the mode measurement (default: the shipped ``models/energy_modes.json``).
        overrides: :class:`EnergyModel` fields (``clearance_m``, ``robot_radius_m``, ...).
    """
    doc = _load(str(Path(path or MODES_FILE).resolve()))
    c = doc["modes"]["crouch"]
    drive = base.modes[base.index("drive")]
    drive = dataclasses.replace(drive, traversability=DRIVE_LAYER)
    crouch = Mode("crouch", c["J_per_m"] * drive.speed_mps, drive.speed_mps, traversability=CROUCH_LAYER, ground=True,
                  climb_J_per_m=c["climb_J_per_m"])
    sw = {(s.src, s.dst): s for s in base.switches}
    switches = list(base.switches)
    for key, row in doc["switches"].items():
        src, dst = key.split("->")
        switches.append(Switch(src, dst, row["time_s"], row["energy_J"] / row["time_s"]))
    for src, dst in (("drive", "fly"), ("fly", "drive")):
        s = sw[(src, dst)]
        a, b = ("crouch" if src == "drive" else src), ("crouch" if dst == "drive" else dst)
        switches.append(Switch(a, b, s.time_s, s.power_W))
    modes = (drive, crouch, base.modes[base.index("fly")])
    return EnergyModel(modes=modes, switches=tuple(switches), **{**_geometry(base), **overrides})


def _geometry(e: EnergyModel) -> dict:
    return {"robot_radius_m": e.robot_radius_m, "clearance_m": e.clearance_m,
            "traversability_threshold": e.traversability_threshold, "ground_goal": e.ground_goal}

"""The calibrated energy model: the planner's modes and switches fitted to MuJoCo rollouts of ``models/m4.xml``.

``models/energy_m4.json`` is written by ``m4jax calibrate`` (:mod:`m4jax.loop.calibrate`: the rollouts, the fit,
its residuals and the MJCF's sha256). :func:`calibrated_modes` reads its ``planner`` section into an
:class:`~m4jax.planning.modes.EnergyModel` with the same structure as :func:`~m4jax.planning.modes.thesis_modes`
(drive and fly, two morphs); it is the default of ``m4jax plan``, ``m4jax run``, ``m4jax view`` and the notebook.
:func:`energy_model` picks ``"calibrated"`` or ``"thesis"`` by name.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from m4jax.planning.m4_modes import m4_modes
from m4jax.planning.modes import EnergyModel, Mode, Switch, thesis_modes

ENERGY_FILE = Path(__file__).resolve().parent.parent.parent / "models" / "energy_m4.json"
"""The shipped calibration (``m4jax calibrate --replace-shipped`` rewrites it)."""
ENERGY_MODELS = ("calibrated", "thesis", "m4_modes")


@functools.lru_cache(maxsize=8)
def _load(path: str) -> dict:
    doc = json.loads(Path(path).read_text())
    if doc.get("format") != "m4jax-energy-1" or "planner" not in doc:
        raise ValueError(f"{path}: not an m4jax energy calibration (format m4jax-energy-1 with a 'planner' section)")
    return doc


def calibration(path: str | Path | None = None) -> dict:
    """The calibration file's content (default: the shipped ``models/energy_m4.json``)."""
    return _load(str(Path(path or ENERGY_FILE).resolve()))


def calibrated_modes(path: str | Path | None = None, **overrides) -> EnergyModel:
    """The M4's energy model fitted by ``m4jax calibrate`` (drive, fly, and the two morphs).

    Drive: the fitted flat-ground power at the cruise speed and the energy per metre climbed; fly: the fitted
    forward-flight power, the energy per metre climbed and the take-off / landing lines; morphs: the measured
    energy over the follower's morph time. ``overrides`` go to :class:`EnergyModel` (e.g. ``clearance_m``).
    Turning and downhill driving are measured in the file but not charged (the graph has no heading).
    """
    pl = calibration(path)["planner"]
    d, f = pl["drive"], pl["fly"]
    modes = (
        Mode("drive", d["power_W"], d["speed_mps"], traversability="drive", ground=True,
             climb_J_per_m=d["climb_J_per_m"]),
        Mode("fly", f["power_W"], f["speed_mps"], traversability=None, ground=False, climb_J_per_m=f["climb_J_per_m"],
             takeoff_J=f["takeoff_J"], takeoff_J_per_m=f["takeoff_J_per_m"], land_J=f["land_J"],
             land_J_per_m=f["land_J_per_m"]),
    )
    switches = tuple(Switch(*key.split("->"), sw["time_s"], sw["energy_J"] / sw["time_s"])
                     for key, sw in pl["switches"].items())
    return EnergyModel(modes=modes, switches=switches, **overrides)


def energy_model(name: str = "calibrated", **overrides) -> EnergyModel:
    """``"calibrated"`` (:func:`calibrated_modes`, the default), ``"thesis"`` (:func:`thesis_modes`) or
    ``"m4_modes"`` (:func:`m4jax.planning.m4_modes.m4_modes`: drive, crouch and fly)."""
    if name == "calibrated":
        return calibrated_modes(**overrides)
    if name == "thesis":
        return thesis_modes(**overrides)
    if name == "m4_modes":  # drive, crouch and fly: m4jax.planning.m4_modes
        return m4_modes(calibrated_modes(), **overrides)
    raise ValueError(f"unknown energy model {name!r}; use one of {ENERGY_MODELS}")

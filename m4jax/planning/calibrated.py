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


SPIN_COMMAND_RAD_S = 1.0
"""The ground follower's least turn-on-the-spot command (``GroundGains.min_turn_rad_s`` of the loop's control law),
at which it finishes every turn: the on-the-spot turn rate is the calibration's measured yaw rate at this command."""
SPIN_RATE_RAD_S = 0.55
"""Yaw rate measured at ``SPIN_COMMAND_RAD_S`` when the file has no such rollout (the shipped file's: 0.549)."""


def turn_costs(doc: dict) -> tuple[float, float]:
    """``(turn_J_per_rad, turn_s_per_rad)`` of the drive mode's turns in place from a calibration ``doc``.

    ``planner.drive.turn_J_per_rad`` / ``turn_s_per_rad`` where the file has them; else from the fitted on-the-spot
    power ``params.turn_spot_W`` (``P(w) = s0 + s1 |w|``) at the follower's on-the-spot yaw rate ``w`` (the measured
    yaw rate of the file's spin rollout at ``SPIN_COMMAND_RAD_S``, else ``SPIN_RATE_RAD_S``): ``P(w) / w`` J and
    ``1 / w`` s per radian.
    """
    d = doc["planner"]["drive"]
    if "turn_J_per_rad" in d and "turn_s_per_rad" in d:
        return float(d["turn_J_per_rad"]), float(d["turn_s_per_rad"])
    spot = doc.get("params", {}).get("turn_spot_W")
    if spot is None:
        raise ValueError("the calibration has neither planner.drive.turn_J_per_rad nor params.turn_spot_W; rerun "
                         "m4jax calibrate, or pass headings=False")
    rate = SPIN_RATE_RAD_S
    for run in doc.get("rollouts", {}).values():
        r, res = run.get("rollout", {}), run.get("result", {})
        if (r.get("kind") == "drive" and r.get("v") == 0.0 and r.get("w") == SPIN_COMMAND_RAD_S
                and r.get("slope_deg", 0.0) == 0.0 and abs(res.get("yaw_rate_rad_s", 0.0)) > 0.05):
            rate = abs(float(res["yaw_rate_rad_s"]))
    return (spot["s0"] + spot["s1"] * rate) / rate, 1.0 / rate


def calibrated_modes(path: str | Path | None = None, headings: bool = True, **overrides) -> EnergyModel:
    """The M4's energy model fitted by ``m4jax calibrate`` (drive, fly, and the two morphs).

    Drive: the fitted flat-ground power at the cruise speed and the energy per metre climbed, and with
    ``headings`` 8 headings with turns in place priced by :func:`turn_costs` (growing with the grade the robot
    turns on: ``planner.drive.turn_J_per_rad_per_grade``); fly: the fitted forward-flight
    power, the energy per metre climbed and the take-off / landing lines; morphs: the measured energy over the
    follower's morph time. ``overrides`` go to :class:`EnergyModel` (e.g. ``clearance_m``). Downhill driving is
    measured in the file but not charged.
    """
    doc = calibration(path)
    pl = doc["planner"]
    d, f = pl["drive"], pl["fly"]
    turn = dict(zip(("turn_J_per_rad", "turn_s_per_rad"), turn_costs(doc))) if headings else {}
    if headings:  # the corners on tilted planes, where the file has them
        turn |= {k: float(d[k]) for k in ("turn_J_per_rad_per_grade", "turn_s_per_rad_per_grade",
                                          "turn_J_per_rad_rough", "turn_s_per_rad_rough") if k in d}
    modes = (
        Mode("drive", d["power_W"], d["speed_mps"], traversability="drive", ground=True,
             climb_J_per_m=d["climb_J_per_m"], headings=headings, **turn),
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

"""Locomotion modes and mode switches as data: adding a mode means adding a row, not editing the planner.

Units: watts, metres per second, seconds, joules, metres. Defaults are the thesis's assumptions (ch. 4):
1 m/s in every mode, driving 1 W, flying 60 W, morphing 30 W for 5 s.
"""

from __future__ import annotations

import dataclasses
import math

G = 9.81  # m/s^2
MAX_LENGTH_M = 1000.0
"""Upper bound accepted for a robot radius or a flight clearance, metres."""


def _check(name: str, value, *, low: float, high: float = float("inf"), strict: bool = False, why: str = "") -> None:
    """Raise ``ValueError`` naming ``name`` and the accepted range unless ``value`` is a finite number in it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    ok = math.isfinite(v) and (v > low if strict else v >= low) and v <= high
    if not ok:
        lo = f"> {low:g}" if strict else f">= {low:g}"
        hi = f" and <= {high:g}" if math.isfinite(high) else ""
        raise ValueError(f"{name} must be finite, {lo}{hi}; got {value!r}" + (f" ({why})" if why else ""))


@dataclasses.dataclass(frozen=True)
class Mode:
    """One locomotion mode."""

    name: str
    """Identifier used in plans and tables, e.g. ``"drive"``."""
    power_W: float
    """Mean electrical power while moving in this mode."""
    speed_mps: float
    """Cruise speed; energy per metre is ``power_W / speed_mps``."""
    traversability: str | None
    """Name of the traversability layer that gates this mode (cells scoring below the threshold are
    forbidden), or ``None`` for a mode that ignores the ground (flight)."""
    ground: bool
    """Whether the mode needs ground contact: ground modes move on the terrain surface, the others at
    flight altitude (max terrain over the footprint + clearance)."""
    climb_J_per_m: float = 0.0
    """Extra energy per metre of height gained (``m g / efficiency``); descending recovers nothing."""
    descent_J_per_m: float = 0.0
    """Extra energy per metre of height lost (e.g. a flight that must slow down to descend); 0 by default."""
    takeoff_J: float = 0.0
    """Aerial modes: fixed energy of one vertical take-off (settling at altitude), on top of ``takeoff_J_per_m``."""
    takeoff_J_per_m: float | None = None
    """Aerial modes: energy per metre of the vertical take-off climb; ``None``: ``power_W / speed_mps +
    climb_J_per_m`` (cruise power for the climb's time at cruise speed, plus the climb work)."""
    land_J: float = 0.0
    """Aerial modes: fixed energy of one landing (touchdown, thrust ramp-out), on top of ``land_J_per_m``."""
    land_J_per_m: float | None = None
    """Aerial modes: energy per metre of the vertical landing descent; ``None``: ``power_W / speed_mps``."""
    headings: bool = False
    """Ground modes: plan over (heading, cell) states, 8 headings ``DIRS``; moves go along the heading and a change of
    heading is a turn in place of +-45 deg priced by ``turn_J_per_rad`` (:mod:`m4jax.planning.lattice`)."""
    turn_J_per_rad: float = 0.0
    """With ``headings``: energy of turning in place, per radian (a 45 deg turn costs ``pi / 4`` of it); > 0."""
    turn_s_per_rad: float = 0.0
    """With ``headings``: time of turning in place, per radian."""
    turn_J_per_rad_per_grade: float = 0.0
    """With ``headings``: extra energy of turning in place per radian and per unit of grade (``tan`` of the slope
    of the plane the robot stands on, :func:`m4jax.planning.lattice.turn_terrain`): a turn at grade ``g`` on relief
    ``r`` (0..1) costs ``turn_J_per_rad + turn_J_per_rad_per_grade g + turn_J_per_rad_rough r`` per radian."""
    turn_s_per_rad_per_grade: float = 0.0
    """With ``headings``: the same growth of the turn's time."""
    turn_J_per_rad_rough: float = 0.0
    """With ``headings``: extra energy of turning in place per radian on rough ground (relief under the wheels of
    :data:`m4jax.planning.lattice.ROUGH_FULL_M` or more; in proportion below it)."""
    turn_s_per_rad_rough: float = 0.0
    """With ``headings``: the same extra time."""
    reverse: bool = False
    """With ``headings``: the mode may also move backward (against its heading), at ``reverse_factor`` x the
    forward energy of the same move."""
    reverse_factor: float = 1.0
    """With ``reverse``: energy of a backward move over the forward one (>= 1)."""

    @property
    def turn_J(self) -> float:
        """Energy of one 45 deg turn in place, J."""
        return float(self.turn_J_per_rad * math.pi / 4)

    @property
    def turn_s(self) -> float:
        """Time of one 45 deg turn in place, s."""
        return float(self.turn_s_per_rad * math.pi / 4)

    def turn_prices(self, grade, rough):
        """``(J per rad, s per rad)`` of turning in place at ``grade`` on relief ``rough`` (0..1; numbers or
        arrays, :func:`m4jax.planning.lattice.turn_terrain`)."""
        return (self.turn_J_per_rad + self.turn_J_per_rad_per_grade * grade + self.turn_J_per_rad_rough * rough,
                self.turn_s_per_rad + self.turn_s_per_rad_per_grade * grade + self.turn_s_per_rad_rough * rough)

    def takeoff_energy_J(self, rise_m: float) -> float:
        """Energy of a vertical take-off rising ``rise_m`` (>= 0)."""
        per_m = self.power_W / self.speed_mps + self.climb_J_per_m if self.takeoff_J_per_m is None else self.takeoff_J_per_m
        return float(self.takeoff_J + per_m * rise_m)

    def land_energy_J(self, drop_m: float) -> float:
        """Energy of a vertical landing dropping ``drop_m`` (>= 0)."""
        per_m = self.power_W / self.speed_mps if self.land_J_per_m is None else self.land_J_per_m
        return float(self.land_J + per_m * drop_m)


@dataclasses.dataclass(frozen=True)
class Switch:
    """A morph from one mode to another, done in place at a cell."""

    src: str
    dst: str
    time_s: float
    power_W: float

    @property
    def energy_J(self) -> float:
        """Energy of the morph, ``time_s * power_W`` (J)."""
        return self.time_s * self.power_W


@dataclasses.dataclass(frozen=True)
class EnergyModel:
    """Everything the costmap needs to turn terrain into per-mode energy costs."""

    modes: tuple[Mode, ...]
    switches: tuple[Switch, ...]
    robot_radius_m: float = 0.35
    """Ground modes keep this far from forbidden cells (inflation); the flight footprint has this radius."""
    clearance_m: float = 0.5
    """Flight altitude above the highest terrain under the footprint."""
    traversability_threshold: float = 0.5
    """Cells whose traversability score is below this are forbidden to the gated mode."""
    ground_goal: bool = True
    """Require a ground mode at the goal (the robot lands)."""

    def __post_init__(self) -> None:
        names = [m.name for m in self.modes]
        if len(set(names)) != len(names) or not names:
            raise ValueError(f"EnergyModel needs at least one mode and unique mode names, got {names}")
        for m in self.modes:
            _check(f"mode {m.name!r}: power_W", m.power_W, low=0.0, strict=True,
                   why="every move must cost energy (a free move makes zero-cost cycles)")
            _check(f"mode {m.name!r}: speed_mps", m.speed_mps, low=0.0, strict=True)
            _check(f"mode {m.name!r}: climb_J_per_m", m.climb_J_per_m, low=0.0)
            for f in ("descent_J_per_m", "takeoff_J", "takeoff_J_per_m", "land_J", "land_J_per_m"):
                if getattr(m, f) is not None:
                    _check(f"mode {m.name!r}: {f}", getattr(m, f), low=0.0)
            if m.headings:
                if not m.ground:
                    raise ValueError(f"mode {m.name!r}: headings=True needs a ground mode (flight is heading-free)")
                _check(f"mode {m.name!r}: turn_J_per_rad", m.turn_J_per_rad, low=0.0, strict=True,
                       why="with headings every turn must cost energy (a free turn makes zero-cost cycles)")
                _check(f"mode {m.name!r}: turn_s_per_rad", m.turn_s_per_rad, low=0.0)
                _check(f"mode {m.name!r}: turn_J_per_rad_per_grade", m.turn_J_per_rad_per_grade, low=0.0)
                _check(f"mode {m.name!r}: turn_s_per_rad_per_grade", m.turn_s_per_rad_per_grade, low=0.0)
                _check(f"mode {m.name!r}: turn_J_per_rad_rough", m.turn_J_per_rad_rough, low=0.0)
                _check(f"mode {m.name!r}: turn_s_per_rad_rough", m.turn_s_per_rad_rough, low=0.0)
            elif m.reverse:
                raise ValueError(f"mode {m.name!r}: reverse=True needs headings=True (backward is against a heading)")
            if m.reverse:
                _check(f"mode {m.name!r}: reverse_factor", m.reverse_factor, low=1.0, high=1e6)
        for s in self.switches:
            if s.src not in names or s.dst not in names or s.src == s.dst:
                raise ValueError(f"switch {s.src!r}->{s.dst!r} must join two different known modes {names}")
            _check(f"switch {s.src!r}->{s.dst!r}: time_s", s.time_s, low=0.0, strict=True,
                   why="a morph takes time (a free morph makes zero-cost cycles)")
            _check(f"switch {s.src!r}->{s.dst!r}: power_W", s.power_W, low=0.0, strict=True)
        _check("robot_radius_m", self.robot_radius_m, low=0.0, high=MAX_LENGTH_M)
        _check("clearance_m", self.clearance_m, low=0.0, high=MAX_LENGTH_M)
        _check("traversability_threshold", self.traversability_threshold, low=0.0, high=1.0)
        if self.ground_goal and not any(m.ground for m in self.modes):
            raise ValueError("ground_goal=True needs at least one ground mode")

    @property
    def names(self) -> tuple[str, ...]:
        """Mode names in order: index ``m`` of the planner's ``(M, ...)`` arrays is ``names[m]``."""
        return tuple(m.name for m in self.modes)

    def index(self, name: str) -> int:
        """Index of mode ``name`` along the ``M`` axis (``KeyError`` naming the modes otherwise)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown mode {name!r}; modes are {self.names}") from None

    def replace(self, **changes) -> EnergyModel:
        """A copy with the given fields changed (:func:`dataclasses.replace`, validated again)."""
        return dataclasses.replace(self, **changes)

    def restrict(self, names: tuple[str, ...], ground_goal: bool | None = None) -> EnergyModel:
        """The same model with only ``names`` (e.g. the drone baseline: ``("fly",)``)."""
        unknown = set(names) - set(self.names)
        if unknown:
            raise ValueError(f"unknown mode(s) {sorted(unknown)}; this model has {self.names}")
        keep = set(names)
        return dataclasses.replace(
            self,
            modes=tuple(m for m in self.modes if m.name in keep),
            switches=tuple(s for s in self.switches if s.src in keep and s.dst in keep),
            ground_goal=self.ground_goal if ground_goal is None else ground_goal,
        )


def thesis_modes(
    drive_W: float = 1.0,
    fly_W: float = 60.0,
    speed_mps: float = 1.0,
    morph_W: float = 30.0,
    morph_s: float = 5.0,
    mass_kg: float = 6.0,
    climb_efficiency: float = 0.5,
    **overrides,
) -> EnergyModel:
    """The thesis's two-mode M4: drive and fly, 1 m/s, 1 W vs 60 W, morph 30 W for 5 s each way.

    The thesis ignores height; this adds the work of climbing, ``m g dz / climb_efficiency`` (6 kg, 50 %), in
    both modes, since a plan that climbs a hill or rises to fly over a wall really pays for it.
    ``climb_efficiency`` lies in ``[0, 1]`` (0: climbing is free). Every number is checked: a ``ValueError``
    names the parameter and the range accepted.
    """
    _check("mass_kg", mass_kg, low=0.0)
    _check("climb_efficiency", climb_efficiency, low=0.0, high=1.0, why="0 makes climbing free")
    climb = mass_kg * G / climb_efficiency if climb_efficiency > 0 else 0.0
    return EnergyModel(
        modes=(
            Mode("drive", drive_W, speed_mps, traversability="drive", ground=True, climb_J_per_m=climb),
            Mode("fly", fly_W, speed_mps, traversability=None, ground=False, climb_J_per_m=climb),
        ),
        switches=(Switch("drive", "fly", morph_s, morph_W), Switch("fly", "drive", morph_s, morph_W)),
        **overrides,
    )

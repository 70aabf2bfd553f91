"""The label recipe (after Chavez-Garcia et al. 2018, "Learning ground traversability from simulations").

A robot is dropped at a pose with its heading along +x of the crop, the mode's forward command is held for
``settle_s + window_s``, and the rollout is summarised by:

* ``advance_m``  = x(T) - x(settle_s): advance along the commanded heading over the label window;
* ``tail_m``     = x(T) - x(T - stuck_s): advance over the last ``stuck_s`` (a robot that made progress and
  then hit something is *stuck*);
* ``min_up``     = min over the window of the chassis z axis' world z component (1 upright, 0 on its side);
* ``energy_J``   = integral over the window of sum_j |tau_j * qdot_j| over the hip and wheel joints (mechanical
  actuator power, no regeneration).

label = advance_m > advance_frac * v * window_s  and  min_up > cos(tip_deg)  and
        tail_m > stuck_frac * v * stuck_s.

Chavez-Garcia et al. 2018 (0.15 m/s, 20 s runs, a label every 0.75 s window, threshold 0.10 m) labels many windows per long
run; here each label has its own short rollout from a fresh drop, which vmaps over independent terrain crops
and keeps every label's patch centred on its own start.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from m4jax.sim.model import ModelConfig
from m4jax.sim.modes import GroundMode, get_mode


@dataclasses.dataclass(frozen=True)
class LabelConfig:
    """Everything that decides a label. Hashable (static under jit); stored in the dataset manifest."""

    mode: str = "drive"
    """Ground mode (see :data:`m4jax.sim.modes.MODES`)."""
    settle_s: float = 0.5
    """Time after the drop before the label window starts (the command is already held)."""
    window_s: float = 1.0
    """Label window."""
    advance_frac: float = 0.5
    """Traversable needs an advance above this fraction of ``speed * window_s``."""
    stuck_s: float = 0.3
    """Tail over which progress must continue."""
    stuck_frac: float = 0.25
    """Stuck if the tail advance is below this fraction of ``speed * stuck_s``."""
    tip_deg: float = 60.0
    """Tipped if the chassis tilts more than this at any time in the window."""
    patch_cells: int = 32
    """Patch side P in the dataset (same spacing as the height field)."""
    model: ModelConfig = ModelConfig()

    def __post_init__(self) -> None:
        get_mode(self.mode)
        if self.settle_s < 0 or self.window_s <= 0 or not (0 < self.stuck_s <= self.window_s):
            raise ValueError(f"LabelConfig: need settle_s >= 0, window_s > 0, 0 < stuck_s <= window_s; got {self}")
        n = self.model.hfield_cells
        if self.patch_cells > n or (n - self.patch_cells) % 2:
            raise ValueError(f"patch_cells={self.patch_cells} must be <= hfield_cells={n} with the same parity")

    @property
    def ground_mode(self) -> GroundMode:
        """The :class:`GroundMode` named by ``mode``."""
        return get_mode(self.mode)

    @property
    def dt(self) -> float:
        """Physics timestep (s)."""
        return self.model.timestep_s

    @property
    def n_settle(self) -> int:
        """Steps of the settle phase before the label window."""
        return int(round(self.settle_s / self.dt))

    @property
    def n_steps(self) -> int:
        """Env steps per rollout (= per label)."""
        return self.n_settle + int(round(self.window_s / self.dt))

    @property
    def n_stuck(self) -> int:
        """Step index at which the stuck tail starts."""
        return self.n_steps - int(round(self.stuck_s / self.dt))

    @property
    def advance_threshold_m(self) -> float:
        """Least advance over the window (m) for a positive label."""
        return self.advance_frac * self.ground_mode.speed_mps * self.window_s

    @property
    def tail_threshold_m(self) -> float:
        """Least advance over the stuck tail (m) for a positive label."""
        return self.stuck_frac * self.ground_mode.speed_mps * self.stuck_s

    def to_dict(self) -> dict:
        """The config as nested plain dicts (JSON-ready)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> LabelConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        d["model"] = ModelConfig(**d["model"])
        return cls(**d)


@dataclasses.dataclass(frozen=True)
class LabelResult:
    """Per-rollout summary arrays (numpy, leading axis = rollout): ``(N,)`` unless noted."""

    label: np.ndarray
    """``(N,)`` bool: the label (traversable in this mode)."""
    advance_m: np.ndarray
    """``(N,)`` chassis advance along the heading over the label window (m)."""
    tail_m: np.ndarray
    """``(N,)`` advance over the stuck tail (m)."""
    min_up: np.ndarray
    """``(N,)`` least z component of the chassis up axis (cos of the largest tilt)."""
    energy_J: np.ndarray
    """``(N,)`` mechanical energy over the window (J)."""
    final_pos: np.ndarray
    """``(N, 3)`` chassis position at the end, height-field frame (x = heading)."""


MAX_ENERGY_J_PER_S = 100.0
"""Validity bound on mean mechanical power: 4 wheels at the 2 N m torque limit and the commanded spin draw
~35 W; a rollout above 100 W has blown up numerically."""


def validity(cfg: LabelConfig, advance, tail, energy, xp=np):
    """Whether a rollout is physically plausible (finite, no faster than 1.5x the command, bounded energy).

    MJX with 4 solver iterations occasionally blows up on hard contacts (about 1 % of generated-terrain
    rollouts: walls and deep holes); those rollouts say nothing about the terrain and are flagged invalid.
    """
    v = cfg.ground_mode.speed_mps
    ok = xp.isfinite(advance) & xp.isfinite(tail) & xp.isfinite(energy)
    ok = ok & (xp.abs(advance) <= 1.5 * v * cfg.window_s) & (xp.abs(tail) <= 1.5 * v * cfg.stuck_s)
    return ok & (energy <= MAX_ENERGY_J_PER_S * cfg.window_s)


def apply_recipe(cfg: LabelConfig, advance, tail, min_up, xp=np):
    """The boolean label from the rollout summary: ``advance``, ``tail`` (m) and ``min_up``, equal shapes such as
    ``(N,)``, give a bool array of that shape (numpy or jax, by ``xp``)."""
    ok = (advance > cfg.advance_threshold_m) & (min_up > np.cos(np.deg2rad(cfg.tip_deg)))
    ok = ok & (tail > cfg.tail_threshold_m)
    return ok & xp.isfinite(advance)

"""Architecture of a traversability net: :class:`NetConfig`, its parameter names and shapes, initial values.

Two architectures, both fully convolutional, so one set of weights scores a 32-cell training patch and a
2000-cell map alike:

* ``"shallow"`` -- Wellhausen & Hutter 2021 (the net shipped in elevation_mapping_cupy): three parallel 3x3
  convolutions with dilations 1, 2, 3 and 4 channels each, no bias; ``|.|``; a 1x1 convolution with
  positive weights gives a hazard ``h >= 0``; score ``exp(-h)`` in (0, 1]. 120 parameters per mode,
  7x7-cell receptive field.
* ``"deep"`` -- the same dilated first layer (wider), then two more dilated 3x3 layers and a 1x1 head with a
  softplus hazard; a 19x19-cell receptive field (0.95 m at 5 cm) and a few thousand parameters.

Parameters are a flat ``{name: float32 array}`` dict (:func:`param_shapes`); :func:`init_params` draws the
initial values with JAX alone. The Flax NNX modules (:mod:`m4jax.traversability.modules`) hold the same names
and draw the same values from an ``nnx.Rngs(seed)``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class NetConfig:
    """Architecture and input convention of a traversability net. Hashable (a static jit argument)."""

    arch: Literal["shallow", "deep"] = "shallow"
    """``"shallow"`` (Wellhausen & Hutter) or ``"deep"`` (dilated, three layers)."""
    modes: tuple[str, ...] = ("drive",)
    """Ground modes, one output channel each."""
    resolution_m: float = 0.05
    """Cell size the net was trained at; other maps are resampled to it in :func:`m4jax.traversability.predict.predict`."""
    height_scale: float = 10.0
    """Heights (metres) are multiplied by this before the first layer (so 0.1 m reads as 1)."""
    channels: int = 4
    """First-layer channels per dilation."""
    dilations: tuple[int, ...] = (1, 2, 3)
    """Dilations of the parallel first-layer 3x3 convolutions."""
    hidden: int = 16
    """Deep net: channels of the hidden layers."""
    hidden_dilations: tuple[int, ...] = (2, 4)
    """Deep net: dilations of the hidden 3x3 layers."""
    patch_cells: int = 32
    """Side of the training patches (size of the readout mask)."""
    readout_temperature: float = 0.1
    """Soft-max temperature of the patch readout, in hazard units."""
    footprint_m: tuple[float, float, float] = (0.35, 0.8, 0.22)
    """Initial readout region: (rear length behind the centre, front length ahead incl. the sweep, half
    width) in metres -- the M4 body (wheels at x +-0.26 m, y +-0.11 m, radius 0.09 m) swept ~0.6 m along +x
    over the label's settle + window at 0.4 m/s, clipped to the patch. The readout mask is learned from there."""

    def __post_init__(self) -> None:
        if self.arch not in ("shallow", "deep"):
            raise ValueError(f"NetConfig.arch must be 'shallow' or 'deep', got {self.arch!r}")
        if not self.modes or len(set(self.modes)) != len(self.modes):
            raise ValueError(f"NetConfig.modes must be non-empty and unique, got {self.modes!r}")
        if not (self.resolution_m > 0 and self.height_scale > 0 and self.channels >= 1 and self.patch_cells >= 3):
            raise ValueError(f"NetConfig has a non-positive size: {self}")
        if not self.dilations or min(self.dilations) < 1 or (self.hidden_dilations and min(self.hidden_dilations) < 1):
            raise ValueError(f"NetConfig dilations must be >= 1, got {self.dilations}, {self.hidden_dilations}")
        object.__setattr__(self, "modes", tuple(str(m) for m in self.modes))
        object.__setattr__(self, "dilations", tuple(int(d) for d in self.dilations))
        object.__setattr__(self, "hidden_dilations", tuple(int(d) for d in self.hidden_dilations))
        object.__setattr__(self, "footprint_m", tuple(float(f) for f in self.footprint_m))

    @property
    def receptive_radius(self) -> int:
        """Cells from the centre to the edge of one output cell's receptive field."""
        return max(self.dilations) + (sum(self.hidden_dilations) if self.arch == "deep" else 0)

    def to_json(self) -> str:
        """The config as a JSON object with sorted keys (tuples as lists): the ``config`` metadata of a weights file."""
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> NetConfig:
        """Inverse of :meth:`to_json`; ``ValueError`` on unknown fields or invalid values."""
        raw = json.loads(text)
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(raw) - fields
        if unknown:
            raise ValueError(f"unknown NetConfig fields {sorted(unknown)}")
        for key in ("modes", "dilations", "hidden_dilations", "footprint_m"):
            if key in raw:
                raw[key] = tuple(raw[key])
        return cls(**raw)


def readout_init(cfg: NetConfig) -> np.ndarray:
    """``(P, P)`` float32 mask logits over the patch: +3 inside the initial footprint-plus-sweep rectangle, -3 outside."""
    p = cfg.patch_cells
    offs = (np.arange(p) - (p - 1) / 2) * cfg.resolution_m  # cell-centre offsets from the patch centre
    rear, front, half = cfg.footprint_m
    inside = ((offs[None, :] >= -rear) & (offs[None, :] <= front)) & (np.abs(offs[:, None]) <= half)
    return np.where(inside, 3.0, -3.0).astype(np.float32)


def footprint_mask(config: NetConfig) -> np.ndarray:
    """``(P, P)`` bool: the initial readout region (robot footprint swept along +x)."""
    return readout_init(config) > 0


def param_shapes(config: NetConfig) -> dict[str, tuple[int, ...]]:
    """``{name: shape}`` of the net's float32 parameters (what a weights file must hold), without building it,
    e.g. ``conv_d1: (3, 3, 1, C)``, ``readout: (P, P, M)``."""
    c, m, p, nd = config.channels, len(config.modes), config.patch_cells, len(config.dilations)
    shapes = {f"conv_d{d}": (3, 3, 1, c) for d in config.dilations}
    shapes["readout"] = (p, p, m)
    if config.arch == "shallow":
        shapes["head_raw"] = (c * nd, m)
        return shapes
    cin = c * nd
    shapes["bias0"] = (cin,)
    for i, _ in enumerate(config.hidden_dilations):
        shapes[f"hidden{i}"], shapes[f"hidden{i}_bias"] = (3, 3, cin, config.hidden), (config.hidden,)
        cin = config.hidden
    shapes["head"], shapes["head_bias"] = (cin, m), (m,)
    return shapes


def initial_params(config: NetConfig, next_key: Callable[[], jax.Array]) -> dict[str, jax.Array]:
    """Initial parameters ``{name: array}`` (shapes as :func:`param_shapes`), drawing keys from ``next_key()``.

    Keys are drawn in a fixed order: the first-layer kernels by dilation, then (deep net) the hidden kernels,
    then the head. First-layer kernels are ``N(0, 0.5^2)``; the shallow head starts at ``softplus(-2.25) ~ 0.1``
    per weight (a mild hazard); the deep net's hidden kernels are He-normal, its head ``N(0, 1/cin)`` with bias
    -2; every readout channel starts at :func:`readout_init`.
    """
    c, m, hdn = config.channels, len(config.modes), config.hidden
    params = {f"conv_d{d}": jax.random.normal(next_key(), (3, 3, 1, c)) * 0.5 for d in config.dilations}
    readout = jnp.asarray(np.repeat(readout_init(config)[..., None], m, axis=-1))
    if config.arch == "shallow":
        params["head_raw"] = jnp.full((c * len(config.dilations), m), -2.25)
        params["readout"] = readout
        return params
    cin = c * len(config.dilations)
    params["bias0"] = jnp.zeros((cin,))
    for i, _ in enumerate(config.hidden_dilations):
        std = math.sqrt(2.0 / (9 * cin))
        params[f"hidden{i}"] = jax.random.normal(next_key(), (3, 3, cin, hdn)) * std
        params[f"hidden{i}_bias"] = jnp.zeros((hdn,))
        cin = hdn
    params["head"] = jax.random.normal(next_key(), (cin, m)) * math.sqrt(1.0 / cin)
    params["head_bias"] = jnp.full((m,), -2.0)
    params["readout"] = readout
    return params


def seed_keys(seed: int) -> Callable[[], jax.Array]:
    """A key stream for :func:`initial_params`: the ``n``-th call returns ``fold_in(key(seed), n)`` (n = 0, 1, ...),
    the same keys as a Flax ``nnx.Rngs(seed)`` stream."""
    key, count = jax.random.key(seed), [0]

    def next_key() -> jax.Array:
        k = jax.random.fold_in(key, jnp.uint32(count[0]))
        count[0] += 1
        return k

    return next_key


def init_params(config: NetConfig, seed: int = 0) -> dict[str, jax.Array]:
    """Freshly initialised parameters ``{name: float32 array}`` for ``config`` (JAX only, no Flax)."""
    return initial_params(config, seed_keys(seed))

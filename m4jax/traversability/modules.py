"""Flax NNX modules of the traversability nets, for fine-tuning and inspection (needs the ``nnx`` extra).

Nothing else in the package imports this module: training, inference and weights files work on the flat
parameter dict (:func:`m4jax.traversability.config.param_shapes`) with JAX alone. A module holds the same
parameter names and shapes as attributes and, for ``nnx.Rngs(seed)``, the same initial values as
:func:`m4jax.traversability.config.init_params` (both draw through
:func:`~m4jax.traversability.config.initial_params`). :func:`m4jax.traversability.weights.as_model` (and so
``predict``, ``save_weights``) accepts a module wherever it takes weights.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from m4jax.traversability.config import NetConfig, initial_params
from m4jax.traversability.forward import hazard


class _Net(nnx.Module):
    """A net's parameters as ``nnx.Param`` attributes; the forward pass is the pure :func:`hazard`."""

    def __init__(self, config: NetConfig, *, rngs: nnx.Rngs):
        self.config = config
        for name, value in initial_params(config, rngs.params).items():
            setattr(self, name, nnx.Param(value))

    def flat_params(self) -> dict[str, jax.Array]:
        """The parameters as a flat ``{name: array}`` dict (:func:`params_of`)."""
        return params_of(self)

    def __call__(self, x: jax.Array) -> jax.Array:
        """Heights ``(B, H, W)`` metres -> hazard ``(B, H, W, modes)`` for travel along +x."""
        return hazard(params_of(self), self.config, x)[:, :, :, 0]


class ShallowNet(_Net):
    """Wellhausen & Hutter 2021: parallel dilated 3x3 convs (no bias), ``|.|``, positive 1x1, ``exp(-.)``."""


class DeepNet(_Net):
    """Dilated variant: zero-sum dilated 3x3 bank, ReLU, dilated 3x3 layers, 1x1 head, softplus hazard."""


def build(config: NetConfig, seed: int = 0) -> ShallowNet | DeepNet:
    """A freshly initialised NNX module for ``config`` (its parameters equal ``init_params(config, seed)``, shapes
    as :func:`~m4jax.traversability.config.param_shapes`, e.g. ``readout (P, P, M)``)."""
    cls = ShallowNet if config.arch == "shallow" else DeepNet
    return cls(config, rngs=nnx.Rngs(seed))


def params_of(module: nnx.Module) -> dict[str, jax.Array]:
    """The module's parameters as a flat ``{name: array}`` dict (shapes as ``param_shapes``, e.g. ``(3, 3, 1, C)``)."""
    return dict(nnx.to_pure_dict(nnx.state(module, nnx.Param)))


def with_params(module: nnx.Module, params: dict) -> nnx.Module:
    """``module`` with its parameters replaced by ``params`` (same names and shapes, e.g. ``(3, 3, 1, C)``), in place; returns it."""
    nnx.update(module, nnx.State({k: nnx.Param(jnp.asarray(v)) for k, v in params.items()}))
    return module


def from_net(net) -> ShallowNet | DeepNet:
    """An NNX module holding the weights of ``net`` (a :class:`~m4jax.traversability.weights.TraversabilityNet`;
    parameter shapes as ``param_shapes``, e.g. ``readout (P, P, M)``)."""
    return with_params(build(net.config), net.params)

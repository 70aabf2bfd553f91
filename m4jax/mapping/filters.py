"""Post-processing for planning: hole filling (min filter), smoothing, export of elevation + validity.

:func:`for_planning` exports finite heights and the ``known`` mask. Its heights at unknown cells are the mapper's
min-filter inpainting (as elevation_mapping_cupy's): an unknown cell takes the lowest height among its known
8-neighbours, repeated until every cell is filled, capped by the ray upper bound where there is one. What the
planner assumes about unknown cells is not decided here but by the policy of :mod:`m4jax.planning.unknown`,
applied to ``(height, known)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from m4jax.grid import GridSpec
from m4jax.mapping.state import MapState

_BIG = 1e30


def _neighbours(x: jax.Array, fill: float) -> list[jax.Array]:
    p = jnp.pad(x, 1, constant_values=fill)
    h, w = x.shape
    return [p[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def _min_fill_step(height: jax.Array, known: jax.Array) -> tuple[jax.Array, jax.Array]:
    masked = jnp.where(known, height, _BIG)
    nmin = jnp.min(jnp.stack(_neighbours(masked, _BIG)), axis=0)
    grow = ~known & (nmin < _BIG / 2)
    return jnp.where(grow, nmin, height), known | grow


@jax.jit
def fill_holes(height: jax.Array, known: jax.Array, max_iterations: int | jax.Array = 1 << 30) -> tuple[jax.Array, jax.Array]:
    """Min-filter inpainting of ``height (H, W)`` float32 with ``known (H, W)`` bool: grow known cells into unknown ones, one ring per iteration, each new cell taking
    the minimum of its known 8-neighbours. Stops when nothing changes or after ``max_iterations`` rings.
    Returns ``(height (H, W), filled_mask (H, W) bool)``; cells never reached keep their input value."""

    def cond(c):
        _, k, i, changed = c
        return changed & (i < max_iterations)

    def body(c):
        h, k, i, _ = c
        h2, k2 = _min_fill_step(h, k)
        return h2, k2, i + 1, jnp.any(k2 != k)

    h, k, _, _ = jax.lax.while_loop(cond, body, (height, known, jnp.int32(0), jnp.bool_(True)))
    return h, k


@jax.jit
def smooth(height: jax.Array, known: jax.Array) -> jax.Array:
    """``(H, W)`` float32: 3x3 mean of ``height (H, W)`` over ``known (H, W)`` cells (unknown cells unchanged)."""
    s = jnp.where(known, height, 0.0)
    n = known.astype(jnp.float32)
    tot = s + sum(_neighbours(s, 0.0))
    cnt = n + sum(_neighbours(n, 0.0))
    return jnp.where(known, tot / jnp.maximum(cnt, 1.0), height)


def for_planning(state: MapState, smoothing: bool = True):
    """Export the map to the traversability / costmap stage.

    ``smoothing`` (default on, as elevation_mapping_cupy's post-update filter) takes the 3x3 mean over known cells first, which
    keeps per-cell sensor noise from reading as roughness in the traversability stage.

    Returns ``(height, known, grid)``: ``(H, W)`` float32 world heights, finite everywhere (see the module
    docstring for how unknown cells are set), the ``(H, W)`` bool mask of observed cells, and the window's
    :class:`GridSpec`.
    """
    known = state.is_valid >= 0.5
    height = state.elevation + state.center_z
    if smoothing:
        height = smooth(height, known)
    filled, reached = fill_holes(height, known)
    ub = state.upper_bound + state.center_z
    capped = jnp.where(~known & (state.is_upper_bound > 0), jnp.minimum(filled, ub), filled)
    out = jnp.where(reached, capped, jnp.where(state.is_upper_bound > 0, ub, state.center_z))
    out = np.asarray(out, np.float32)
    return out, np.asarray(known), state.grid()


def grid_of(state: MapState) -> GridSpec:
    """The window of ``state`` as a :class:`GridSpec` (:meth:`MapState.grid`)."""
    return state.grid()

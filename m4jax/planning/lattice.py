"""Heading lattice: the planner's layers, one per heading-free mode and eight per mode with headings.

A mode with ``Mode.headings`` plans over (heading k, cell) states, heading k pointing along ``DIRS[k]`` (world
angle ``k * pi / 4``: row = +y, column = +x). Each (mode, heading) pair is a *layer* of the graph the solvers
already solve, ``move (L, 8, H, W)`` and ``switch (L, L, H, W)``:

* layer (g, k) has finite moves only along ``DIRS[k]`` (forward), and with ``Mode.reverse`` along
  ``DIRS[(k + 4) % 8]`` (backward, ``reverse_factor`` x the forward energy of that move);
* a turn of +-45 deg in place is a switch (g, k) -> (g, k +- 1 mod 8) at every allowed cell, costing
  ``Mode.turn_J`` (``turn_J_per_rad * pi / 4``);
* a morph between a heading mode and a heading-free one joins every heading layer to the other mode's layer
  (take off from any heading, land into any heading); between two heading modes it keeps the heading.

:class:`Lattice` is the static (hashable) description of which (layer, direction) move slices and which
(a, b) switch pairs can be finite; the solvers skip the rest (:func:`m4jax.planning.solve_value`'s
``lattice``). It is derived from the mode rows alone, never from the map.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from m4jax.planning.modes import EnergyModel

HEADINGS = 8
"""Headings of a mode with ``headings``: the directions of ``costmap.DIRS``, 45 deg apart."""


@dataclasses.dataclass(frozen=True)
class Lattice:
    """Which parts of an ``(L, 8, H, W)`` move / ``(L, L, H, W)`` switch graph can be finite: a static (frozen,
    hashable) jit argument. Anything it leaves out must be inf in the arrays (the solvers never read it)."""

    layer_mode: tuple[int, ...]
    """Mode index of each layer."""
    layer_heading: tuple[int, ...]
    """Heading of each layer (index into ``DIRS``), -1 for a heading-free layer."""
    move_dirs: tuple[tuple[int, ...], ...]
    """Per layer, the directions (indices into ``DIRS``) whose moves can be finite."""
    switch_pairs: tuple[tuple[int, int], ...]
    """The ``(a, b)``, ``a != b``, whose switch ``a -> b`` can be finite (turns and morphs)."""

    @property
    def n_layers(self) -> int:
        """Number of layers L."""
        return len(self.layer_mode)

    def layers_of(self, mode: int) -> tuple[int, ...]:
        """The layers of mode ``mode``."""
        return tuple(i for i, g in enumerate(self.layer_mode) if g == mode)

    def into(self, a: int) -> tuple[int, ...]:
        """The layers ``b`` with a possibly finite switch ``a -> b``."""
        return tuple(b for x, b in self.switch_pairs if x == a)

    def sweep_order(self) -> tuple[tuple[int, int], ...]:
        """``switch_pairs`` in the order a Gauss-Seidel pass over them relaxes best (pairs may repeat): per heading
        mode the turns toward lower headings (k <- k+1) for k = 7..0 and on to 5, so that any chain of up to four
        turns settles in one pass, the same toward higher headings, then the other switches (morphs)."""
        pairs = set(self.switch_pairs)
        out = []
        for g in sorted(set(self.layer_mode)):
            layer = {k: a for a in self.layers_of(g) if (k := self.layer_heading[a]) >= 0}
            if len(layer) != HEADINGS:
                continue
            for step in (1, -1):
                seq = list(range(HEADINGS - 1, -1, -1)) + [HEADINGS - 1, HEADINGS - 2, HEADINGS - 3]
                for k in (seq if step == 1 else [HEADINGS - 1 - j for j in seq]):
                    pair = (layer[k], layer[(k + step) % HEADINGS])
                    if pair in pairs:
                        out.append(pair)
        turns = set(out)
        morph = [p for p in self.switch_pairs if p not in turns]
        # land/arrive first (heading layers -> a heading-free one), then leave it (into the heading layers)
        morph.sort(key=lambda p: (self.layer_heading[p[1]] >= 0, p))
        return tuple(out + morph)

    def is_dense(self) -> bool:
        """Whether every move and every switch may be finite (nothing to skip)."""
        n = self.n_layers
        return all(len(d) == 8 for d in self.move_dirs) and len(self.switch_pairs) == n * (n - 1)


def dense(n_layers: int) -> Lattice:
    """The lattice of an arbitrary graph: every move and switch may be finite, no headings."""
    n = n_layers
    return Lattice(tuple(range(n)), (-1,) * n, (tuple(range(8)),) * n,
                   tuple((a, b) for a in range(n) for b in range(n) if a != b))


def lattice(energy: EnergyModel) -> Lattice:
    """The layers of ``energy``'s modes (mode order; a heading mode's 8 layers by heading) and their possible edges."""
    pairs = {(s.src, s.dst) for s in energy.switches}
    mode, heading = [], []
    for g, m in enumerate(energy.modes):
        for k in range(HEADINGS) if m.headings else (-1,):
            mode.append(g)
            heading.append(k)
    dirs, sw = [], []
    for a, (g, k) in enumerate(zip(mode, heading)):
        m = energy.modes[g]
        if k < 0:
            dirs.append(tuple(range(8)))
        else:
            dirs.append((k, (k + 4) % 8) if m.reverse else (k,))
        for b, (g2, k2) in enumerate(zip(mode, heading)):
            if a == b:
                continue
            if g == g2:
                if k >= 0 and (k2 - k) % HEADINGS in (1, HEADINGS - 1):
                    sw.append((a, b))
            elif (m.name, energy.modes[g2].name) in pairs and (k < 0 or k2 < 0 or k == k2):
                sw.append((a, b))
    return Lattice(tuple(mode), tuple(heading), tuple(dirs), tuple(sw))


def heading_rad(k: int) -> float:
    """World yaw of heading ``k`` (x forward, counter-clockwise), rad; NaN for -1 (heading-free)."""
    return float("nan") if k < 0 else k * math.pi / 4


def nearest_heading(yaw_rad: float) -> int:
    """The heading index nearest to the world yaw ``yaw_rad``."""
    return int(round(float(yaw_rad) / (math.pi / 4))) % HEADINGS


TURN_RADIUS_M = 0.3
"""Radius of the ground a turn in place stands on: the circle the M4's wheels sweep (contacts at +-0.26 m, +-0.11 m
from the centre: 0.28 m)."""
ROUGH_FULL_M = 0.002
"""Relief (largest departure from the fitted plane under the turning robot) at which a turn in place pays the whole
of its rough-ground price: the corner rollouts find that relief of a few millimetres already makes the MJCF's sphere
wheels scrub on several contact points at once (:mod:`m4jax.loop.corners`)."""


def turn_terrain(z, resolution: float):
    """``(grade, rough)``, ``(H, W)`` each: the ground under a robot turning in place at each cell of the height
    map ``z``. Over the disc of ``TURN_RADIUS_M`` (at least one cell; cells beyond the map repeat the edge; on maps
    finer than ``TURN_RADIUS_M / 3`` every ``ceil(e / 3)``-th cell of it along each axis, ``e`` its radius in cells,
    so that at most 29 cells enter) a
    plane is fitted by least squares: ``grade`` is ``|grad|`` of that plane (``tan`` of its slope) and ``rough``
    the largest ``|z - plane|`` over those cells over ``ROUGH_FULL_M``, at most 1 (the share of the rough-ground
    price a turn there pays). ``jax.numpy`` (the graph and the path price the same turns); a height that is not
    finite counts as 0 m."""
    from m4jax._filters import disc_offsets

    e = max(1, int(np.floor(TURN_RADIUS_M / resolution + 1e-9)))
    stride = -(-e // 3)
    offs = disc_offsets(e)
    offs = offs[(offs[:, 0] % stride == 0) & (offs[:, 1] % stride == 0)]
    z = jnp.asarray(z, jnp.float32)
    z = jnp.where(jnp.isfinite(z), z, 0.0)
    h, w = z.shape
    zp = jnp.pad(z, e, mode="edge")
    patch = [zp[e + dr : e + dr + h, e + dc : e + dc + w] for dr, dc in offs]
    mean = sum(patch) / len(offs)
    sxx = float((offs[:, 1] ** 2).sum()) * resolution**2
    syy = float((offs[:, 0] ** 2).sum()) * resolution**2
    gx = sum(p * (dc * resolution) for p, (_, dc) in zip(patch, offs)) / sxx
    gy = sum(p * (dr * resolution) for p, (dr, _) in zip(patch, offs)) / syy
    rough = jnp.zeros_like(z)
    for p, (dr, dc) in zip(patch, offs):
        rough = jnp.maximum(rough, jnp.abs(p - mean - gx * (dc * resolution) - gy * (dr * resolution)))
    return jnp.sqrt(gx * gx + gy * gy), jnp.minimum(rough / ROUGH_FULL_M, 1.0)


def expand(move_m, switch_m, allowed_m, lat: Lattice, turn_J, reverse_factor):
    """Per-mode graph -> layer graph (inside jit).

    Args:
        move_m: ``(M, 8, H, W)`` per-mode move energy; switch_m: ``(M, M, H, W)`` per-mode switch energy.
        allowed_m: ``(M, H, W)`` bool.
        lat: :func:`lattice` of the energy model.
        turn_J: ``(M,)`` or ``(M, H, W)`` energy of one 45 deg turn per mode (and cell); reverse_factor: ``(M,)``.
    Returns:
        ``(move (L, 8, H, W), switch (L, L, H, W))``; inf wherever ``lat`` says "never finite".
    """
    if lat == dense(move_m.shape[0]) or (lat.n_layers == move_m.shape[0] and all(k < 0 for k in lat.layer_heading)):
        return move_m, switch_m
    hw = move_m.shape[2:]
    inf = jnp.full(hw, jnp.inf, jnp.float32)
    moves = []
    for a, (g, k) in enumerate(zip(lat.layer_mode, lat.layer_heading)):
        if k < 0:
            moves.append(move_m[g])
            continue
        row = [inf] * 8
        row[k] = move_m[g, k]
        if len(lat.move_dirs[a]) > 1:
            back = (k + 4) % 8
            row[back] = move_m[g, back] * reverse_factor[g]
        moves.append(jnp.stack(row))
    pairs = set(lat.switch_pairs)
    rows = []
    for a, g in enumerate(lat.layer_mode):
        row = []
        for b, g2 in enumerate(lat.layer_mode):
            if a == b:
                row.append(jnp.zeros(hw, jnp.float32))
            elif (a, b) not in pairs:
                row.append(inf)
            elif g == g2:
                row.append(jnp.where(allowed_m[g], turn_J[g], jnp.inf).astype(jnp.float32))
            else:
                row.append(switch_m[g, g2])
        rows.append(jnp.stack(row))
    return jnp.stack(moves), jnp.stack(rows)

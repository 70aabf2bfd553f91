"""The ``"tiles"`` schedule's batch relaxation (XLA path) on a graph with a static
:class:`~m4jax.planning.lattice.Lattice`: each of the four window sweeps runs over only the layers that have a move
in it, the morph pass and the local fixed-point test read only the lattice's switch pairs and each layer's own
moves. The same fixed point as :func:`.tiles._local_round` / :func:`.tiles._best_step`; what the lattice rules out
must be inf. The GPU kernel keeps the dense arrays.
"""

from __future__ import annotations

import jax.numpy as jnp

from m4jax.planning.costmap import DIRS
from m4jax.planning.solve.relax import INF
from m4jax.planning.solve.window_sweep import _COL_DIRS, _IDX, _ROW_DIRS, _sweep

SWEEPS = ((_ROW_DIRS[1], True), (_ROW_DIRS[-1], False), (_COL_DIRS[1], True), (_COL_DIRS[-1], False))
"""The window sweeps in order: their three moves and whether a line reads the one after it."""


def active(lattice, i: int) -> tuple[int, ...]:
    """The layers with a move in sweep ``i`` of :data:`SWEEPS`."""
    dirs = SWEEPS[i][0]
    return tuple(a for a in range(lattice.n_layers) if any(_IDX[d] in lattice.move_dirs[a] for d in dirs))


def _unique_pairs(lattice) -> tuple[tuple[int, int], ...]:
    return tuple(dict.fromkeys(lattice.sweep_order()))


def prepare(mv, switch, pad, lattice, windows, transposed) -> dict:
    """Per sweep its three weight windows ``(nT, S, n_active, S)`` (column sweeps transposed), and the windows
    ``(nT, S, 1, S)`` of each switch pair, in row and in column layout.

    ``mv``: the padded ``(L, 8, Hp, Wp)`` moves; ``pad``: the map's padding to whole tiles; ``windows``,
    ``transposed``: :func:`.tiles._prepare`'s window builders."""
    w = []
    for i, (dirs, _) in enumerate(SWEEPS):
        layers = list(active(lattice, i))
        if not layers:
            w.append(())
            continue
        win = tuple(windows(mv[jnp.array(layers), _IDX[d]]) for d in dirs)
        w.append(win if i < 2 else tuple(transposed(a) for a in win))
    sw = tuple(windows(jnp.pad(switch[a, b][None], ((0, 0),) + pad, constant_values=INF))
               for a, b in _unique_pairs(lattice))
    return {"w": tuple(w), "sw": sw, "swc": tuple(transposed(a) for a in sw)}


def _morph(x, sw, lattice):
    """The lattice's switch pairs, each once, in its sweep order (Gauss-Seidel; the four sweeps of a round pass
    turns on); x: (P, S, L, S), sw: one (P, S, 1, S) per unique pair."""
    pairs = _unique_pairs(lattice)
    at = {p: i for i, p in enumerate(pairs)}
    blocks = [x[:, :, a] for a in range(x.shape[2])]
    for a, b in pairs:
        blocks[a] = jnp.minimum(blocks[a], sw[at[(a, b)]][:, :, 0] + blocks[b])
    return jnp.stack(blocks, axis=2)


def local_round(x, lat_b: dict, lattice, unroll: bool = False):
    """Rows down, rows up, (transpose) columns right, columns left, (transpose back), each over its active layers
    and followed by the switch pairs; x: (P, S, L, S), ``lat_b``: :func:`prepare`'s arrays for the batch."""
    for i, (_, reverse) in enumerate(SWEEPS):
        if i == 2:
            x = jnp.swapaxes(x, 1, 3)
        layers = active(lattice, i)
        if layers:
            sub = _sweep(x[:, :, jnp.array(layers)], lat_b["w"][i], reverse, unroll)
            rows = [x[:, :, a] for a in range(x.shape[2])]
            for j, a in enumerate(layers):
                rows[a] = sub[:, :, j]
            x = jnp.stack(rows, axis=2)
        x = _morph(x, lat_b["sw"] if i < 2 else lat_b["swc"], lattice)
    return jnp.swapaxes(x, 1, 3)


def best_step(x, w8, lat_b: dict, lattice):
    """:func:`.tiles._best_step` reading per layer only its own moves and the lattice's switch pairs."""
    s = x.shape[1]

    def inner(a, layer, dr=0, dc=0):
        return a[:, 1 + dr : s - 1 + dr, layer, 1 + dc : s - 1 + dc]

    at = {p: i for i, p in enumerate(_unique_pairs(lattice))}
    xi = x[:, 1 : s - 1, :, 1 : s - 1]
    rows = []
    for a in range(x.shape[2]):
        best = jnp.full(xi[:, :, a].shape, INF, x.dtype)
        for d in lattice.move_dirs[a]:
            dr, dc = DIRS[d]
            best = jnp.minimum(best, inner(w8[d], a) + inner(x, a, dr, dc))
        for b in lattice.into(a):
            best = jnp.minimum(best, lat_b["sw"][at[(a, b)]][:, 1 : s - 1, 0, 1 : s - 1] + xi[:, :, b])
        rows.append(best)
    return jnp.stack(rows, axis=2), xi

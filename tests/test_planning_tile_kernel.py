"""The GPU kernel of the ``"tiles"`` schedule (m4jax.planning._tile_kernel), run in Pallas' interpreter on the CPU:
the same values as the XLA path, bit for bit, and Dijkstra's."""

import jax.numpy as jnp
import numpy as np
import pytest
from _graphs import mixed_terrain

from m4jax.grid import GridSpec
from m4jax.planning import (
    EnergyModel,
    Mode,
    Switch,
    build_graph,
    goal_values,
    thesis_modes,
    tiled,
)
from m4jax.planning.reference import dijkstra_value
from m4jax.planning.tiled import solve_tiles
from m4jax.traversability import classical_traversability

# The GPU default (relax_select with lean and lean_test) first, then the other variants of tiled._KERNEL_OPTS ({} =
# relax_windows, no prefetch). The interpreter runs programs one after another: relax_select's concurrent reads
# and atomics are only exercised on the GPU (bit-identical to the XLA path there, see tiled.KERNEL_DEFAULT).
_NOT_LEAN = {**{k: v for k, v in tiled.KERNEL_DEFAULT.items() if k not in ("lean", "lean_test")}, "packed": True}
VARIANTS = [
    tiled.KERNEL_DEFAULT,
    {},
    {"fused": True, "prefetch": True, "steps": 2},
    {"fused": True, "shuffle": True, "depth": 3, "bulk": True},
    {"fused": True, "select": True},
    _NOT_LEAN,
    {**tiled.KERNEL_DEFAULT, "tcol": True, "tau_iters": 12, "round_loop": True, "depth": 4, "warm": True,
     "relaxed": False, "gpu_count": True},  # Pallas' own atomics; the threshold kernel counts the batches
    {**tiled.KERNEL_DEFAULT, "regs": True, "tcol": True},  # the window in registers, column weights transposed
    {**tiled.KERNEL_DEFAULT, "compact": False},  # every tile's program tests its own key against the threshold
    {**tiled.KERNEL_DEFAULT, "lean_test": False, "packed": True},  # a line step's weights in one load a mode
]


# The last variant runs in the tests of variant2 below, on three modes and on one.
@pytest.fixture(params=VARIANTS[:-1], ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) or "windows")
def variant(request, monkeypatch):
    monkeypatch.setattr(tiled, "_KERNEL_OPTS", dict(request.param))
    return request.param


@pytest.fixture(params=[VARIANTS[0], VARIANTS[-1]], ids=["default", "masked_test"])
def variant2(request, monkeypatch):
    monkeypatch.setattr(tiled, "_KERNEL_OPTS", dict(request.param))
    return request.param


def _graph(seed, shape, energy=None, extra=False):
    h, drive = mixed_terrain(seed, shape)  # driving open on part of the map, walls to fly over
    trav = {"drive": np.minimum(drive, classical_traversability(h, 0.1))}
    if extra:
        trav["segway"] = trav["drive"].copy()
        trav["segway"][:, : shape[1] // 3] = 0.0  # segway barred from the left third: its own reachable set
    g = build_graph(h, GridSpec(0.1, shape), energy or thesis_modes(robot_radius_m=0.1), trav)
    assert np.isfinite(np.asarray(g.move[0])).mean() > 0.1  # the drive sweeps see finite weights
    return g


def _compare(move, switch, goal, goal_modes, **kw):
    m, _, h, w = move.shape
    mask = np.zeros(m, bool)
    mask[list(goal_modes)] = True
    gv = goal_values((m, h, w), jnp.array(goal), jnp.array(mask))
    a, _ = solve_tiles(move, switch, gv, kernel=False, **kw)
    b, n = solve_tiles(move, switch, gv, kernel=True, max_iters=300, **kw)  # a broken kernel fails fast
    assert int(n) < 300
    a, b = np.asarray(a), np.asarray(b)
    assert np.array_equal(a, b), "kernel and XLA path differ"
    ref = dijkstra_value(move, switch, goal, list(goal_modes))
    fin = np.isfinite(ref)
    assert (np.isfinite(b) == fin).all()
    np.testing.assert_allclose(b[fin], ref[fin], rtol=1e-5)
    return b


def test_kernel_two_modes_ragged_tiles(variant):
    """8 x 8 tiles over 24 x 30 (ragged last column of tiles), batches of 3: halos, padding, pending logic."""
    g = _graph(0, (24, 30))
    _compare(g.move, g.switch, (3, 20), [0, 1], tile=8, batch=3)


def test_kernel_lean_odd_tiles_two_local_rounds(monkeypatch):
    """``lean`` runs ``depth`` line steps per loop trip and ``lean_test`` six rows: 7 steps at depth 3 leave one
    for after each loop. Two rounds of sweeps per batch before the local test (the GPU default before 20 x 20
    tiles and one round)."""
    monkeypatch.setattr(tiled, "_KERNEL_OPTS", {**tiled.KERNEL_DEFAULT, "depth": 3})
    g = _graph(2, (21, 21))
    _compare(g.move, g.switch, (10, 3), [0, 1], tile=7, batch=3, local_rounds=2)


def test_kernel_three_modes(variant2):
    """A third mode: the kernel's morph loop runs over two mode offsets."""
    base = thesis_modes(robot_radius_m=0.1)
    segway = Mode("segway", power_W=4.0, speed_mps=2.0, traversability="segway", ground=True)
    energy = EnergyModel(
        modes=base.modes + (segway,),
        switches=base.switches + (Switch("drive", "segway", 1.0, 10.0), Switch("segway", "drive", 1.0, 10.0)),
        robot_radius_m=0.1,
    )
    g = _graph(3, (20, 18), energy=energy, extra=True)
    assert g.move.shape[0] == 3
    v = _compare(g.move, g.switch, (4, 12), [0, 2], tile=8, batch=2)
    assert (np.isfinite(v).sum(axis=(1, 2)) > 50).all()  # every mode's field is more than the goal


def test_kernel_one_mode_diagonal_corridors(variant2):
    """One mode (no switch weights) and paths that cross every tile boundary through a corner."""
    from _graphs import diagonal_corridors

    n = 16
    move, switch = diagonal_corridors(n)
    v = _compare(jnp.asarray(move), jnp.asarray(switch), (0, n - 1), [0], tile=4, batch=2)
    assert np.isfinite(v[0, n - 1, 0])


def test_batch_threshold_selects_the_least_keys():
    """relax_select's threshold kernel (interpreter) against numpy's sort: it admits exactly the ``batch`` least
    finite keys (distinct keys), all of them when fewer are finite, none when all are inf."""
    from m4jax.planning._tile_kernel import batch_threshold

    rng = np.random.default_rng(7)
    keys = rng.random(300).astype(np.float32) * 500
    keys[rng.random(300) < 0.4] = np.inf
    assert np.isinf(keys[:299]).sum() > 50 and np.unique(keys).size == 300 - np.isinf(keys).sum() + 1
    for batch in (1, 7, 64, 1000):
        tau = float(batch_threshold(jnp.asarray(keys), batch, n=299, interpret=True)[0])
        k = min(batch, np.isfinite(keys[:299]).sum())
        assert (keys[:299] <= tau).sum() == k, (batch, tau)
        # a coarser bisection (tau_iters) may admit more keys, never fewer
        coarse = float(batch_threshold(jnp.asarray(keys), batch, n=299, interpret=True, iters=6)[0])
        assert coarse >= tau and (keys[:299] <= coarse).sum() >= k, (batch, coarse)
    assert float(batch_threshold(jnp.full((50,), jnp.inf), 8, interpret=True)[0]) == -1.0


def test_select_tiles_lists_the_chosen_tiles_first():
    """relax_select's ``compact`` head (interpreter) against numpy: it chooses exactly the keys at or under
    batch_threshold's threshold, lists them first in order and then every other lane (a permutation), carries the
    other keys over (inf where chosen, and for the dummy) and adds one to the batch count iff it chose any."""
    from m4jax.planning._tile_kernel import batch_threshold, select_tiles

    rng = np.random.default_rng(8)
    for n in (299, 256, 17):
        keys = rng.random(n + 1).astype(np.float32) * 500
        keys[rng.random(n + 1) < 0.4] = np.inf
        for batch in (1, 7, 64, 1000):
            (sel,), new, it = select_tiles(jnp.asarray(keys), batch, n=n, it=jnp.array([5], jnp.int32),
                                           interpret=True, iters=10)
            tau = float(batch_threshold(jnp.asarray(keys), batch, n=n, interpret=True, iters=10)[0])
            sel, new = np.asarray(sel), np.asarray(new)
            chosen = np.flatnonzero(keys[:n] <= tau)
            assert sel[0] == chosen.size > 0 and np.array_equal(sel[1 : 1 + sel[0]], chosen)
            assert np.array_equal(np.sort(sel[1:]), np.arange(sel.size - 1))
            assert np.array_equal(new[:n], np.where(keys[:n] <= tau, np.inf, keys[:n])) and np.isinf(new[n])
            assert int(it[0]) == 6
    (sel,), new, it = select_tiles(jnp.full((18,), jnp.inf), 4, n=17, interpret=True)
    assert int(sel[0]) == 0 and np.isinf(np.asarray(new)).all() and int(it[0]) == 0


def test_packed_weights_follow_the_sweeps():
    """``packed``'s weights (numpy check): per sweep and cell the sweep's three move weights in line-step order, the
    m - 1 switch weights, inf padding to a power of two; column sweeps with lines and positions swapped."""
    from m4jax.planning._tile_kernel import _IDX, _SWEEPS, packed_weights

    rng = np.random.default_rng(3)
    for m, kp in ((1, 4), (2, 4), (3, 8)):
        w8 = rng.random((8, 5, 6, m, 6)).astype(np.float32)
        sw = rng.random((m - 1, 5, 6, m, 6)).astype(np.float32)
        pk = np.asarray(packed_weights(jnp.asarray(w8), jnp.asarray(sw)))
        assert pk.shape == (4, 5, 6, m, 6, kp)
        for j, (rows, _, dirs) in enumerate(_SWEEPS):
            want = [w8[_IDX[d]] for d in dirs] + [sw[d - 1] for d in range(1, m)]
            for k, w in enumerate(want):
                assert np.array_equal(pk[j, ..., k], w if rows else np.swapaxes(w, 1, 3)), (m, j, k)
            assert np.isinf(pk[j, ..., len(want):]).all()

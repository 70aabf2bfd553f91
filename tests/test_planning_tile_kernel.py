"""The GPU kernel of the ``"tiles"`` schedule (m4jax.planning.solve.tile_kernel), run in Pallas' interpreter on the
CPU: the same values as the XLA path, bit for bit, and Dijkstra's. The interpreter runs programs one after another:
relax_select's concurrent reads and atomics are only exercised on a GPU."""

import jax.numpy as jnp
import numpy as np
from _graphs import mixed_terrain

from m4jax.grid import GridSpec
from m4jax.planning import EnergyModel, Mode, Switch, build_graph, goal_values, thesis_modes
from m4jax.planning.reference import dijkstra_value
from m4jax.planning.solve import KERNEL_DEFAULT, KernelOptions, solve_tiles
from m4jax.traversability import classical_traversability


def _graph(seed, shape, energy=None, extra=False):
    h, drive = mixed_terrain(seed, shape)  # driving open on part of the map, walls to fly over
    trav = {"drive": np.minimum(drive, classical_traversability(h, 0.1))}
    if extra:
        trav["segway"] = trav["drive"].copy()
        trav["segway"][:, : shape[1] // 3] = 0.0  # segway barred from the left third: its own reachable set
    g = build_graph(h, GridSpec(0.1, shape), energy or thesis_modes(robot_radius_m=0.1), trav)
    assert np.isfinite(np.asarray(g.move[0])).mean() > 0.1  # the drive sweeps see finite weights
    return g


def _compare(move, switch, goal, goal_modes, options=KERNEL_DEFAULT, **kw):
    m, _, h, w = move.shape
    mask = np.zeros(m, bool)
    mask[list(goal_modes)] = True
    gv = goal_values((m, h, w), jnp.array(goal), jnp.array(mask))
    a, _ = solve_tiles(move, switch, gv, kernel=False, **kw)
    b, n = solve_tiles(move, switch, gv, kernel=True, max_iters=300, options=options, **kw)  # a broken kernel fails fast
    assert int(n) < 300
    a, b = np.asarray(a), np.asarray(b)
    assert np.array_equal(a, b), "kernel and XLA path differ"
    ref = dijkstra_value(move, switch, goal, list(goal_modes))
    fin = np.isfinite(ref)
    assert (np.isfinite(b) == fin).all()
    np.testing.assert_allclose(b[fin], ref[fin], rtol=1e-5)
    return b


def test_kernel_three_modes_ragged_tiles():
    """A third mode (the morph loop runs over two mode offsets) and 8 x 8 tiles over 20 x 18 (ragged last row and
    column of tiles: halos, padding, pending logic), batches of 3, the default options."""
    base = thesis_modes(robot_radius_m=0.1)
    segway = Mode("segway", power_W=4.0, speed_mps=2.0, traversability="segway", ground=True)
    energy = EnergyModel(
        modes=base.modes + (segway,),
        switches=base.switches + (Switch("drive", "segway", 1.0, 10.0), Switch("segway", "drive", 1.0, 10.0)),
        robot_radius_m=0.1,
    )
    g = _graph(3, (20, 18), energy=energy, extra=True)
    assert g.move.shape[0] == 3
    v = _compare(g.move, g.switch, (4, 12), [0, 2], tile=8, batch=3)
    assert (np.isfinite(v).sum(axis=(1, 2)) > 50).all()  # every mode's field is more than the goal


def test_kernel_one_mode_diagonal_corridors_depth_3_two_local_rounds():
    """One mode (no switch weights), paths that cross every tile boundary through a corner, ``depth`` 3 (the 4 line
    steps of a 4-cell tile's sweep leave one for after the loop trip) and two rounds of sweeps per batch before the
    local test."""
    from _graphs import diagonal_corridors

    n = 16
    move, switch = diagonal_corridors(n)
    v = _compare(jnp.asarray(move), jnp.asarray(switch), (0, n - 1), [0], options=KernelOptions(depth=3), tile=4,
                 batch=2, local_rounds=2)
    assert np.isfinite(v[0, n - 1, 0])


def test_select_tiles_admits_the_least_keys():
    """relax_select's threshold kernel (interpreter) against numpy's sort: with a fine bisection it admits exactly
    the ``batch`` least finite keys (distinct keys), all of them when fewer are finite, none when all are inf; a
    coarser one (``tau_iters``) may admit more, never fewer, and always a set of least keys."""
    from m4jax.planning.solve.tile_kernel import select_tiles

    rng = np.random.default_rng(7)
    keys = rng.random(300).astype(np.float32) * 500
    keys[rng.random(300) < 0.4] = np.inf
    keys[299] = np.inf  # the dummy
    assert np.isinf(keys[:299]).sum() > 50 and np.unique(keys).size == 300 - np.isinf(keys).sum() + 1
    for batch in (1, 7, 64, 1000):
        k = min(batch, np.isfinite(keys[:299]).sum())
        for iters, exact in ((30, True), (6, False)):
            (sel,), _, _ = select_tiles(jnp.asarray(keys), batch, n=299, interpret=True, iters=iters)
            sel = np.asarray(sel)
            chosen = sel[1 : 1 + sel[0]]
            assert (sel[0] == k) if exact else (sel[0] >= k), (batch, iters, sel[0])
            rest = np.setdiff1d(np.arange(299), chosen)
            assert keys[chosen].max() <= keys[rest].min(), (batch, iters)  # the least keys, none skipped
    (sel,), _, _ = select_tiles(jnp.full((51,), jnp.inf), 8, n=50, interpret=True)
    assert int(sel[0]) == 0


def test_select_tiles_lists_the_chosen_tiles_first():
    """The threshold kernel (interpreter) against numpy: it lists the chosen keys first in order and then every
    other lane (a permutation), carries the other keys over (inf where chosen, and for the dummy) and adds one to
    the batch count iff it chose any."""
    from m4jax.planning.solve.tile_kernel import select_tiles

    rng = np.random.default_rng(8)
    for n in (299, 256, 17):
        keys = rng.random(n + 1).astype(np.float32) * 500
        keys[rng.random(n + 1) < 0.4] = np.inf
        for batch in (1, 7, 64, 1000):
            (sel,), new, it = select_tiles(jnp.asarray(keys), batch, n=n, it=jnp.array([5], jnp.int32),
                                           interpret=True, iters=10)
            sel, new = np.asarray(sel), np.asarray(new)
            chosen = np.sort(sel[1 : 1 + sel[0]])
            tau = keys[chosen].max()
            assert sel[0] == chosen.size > 0 and np.array_equal(chosen, np.flatnonzero(keys[:n] <= tau))
            assert np.array_equal(sel[1 : 1 + sel[0]], chosen)  # in order
            assert np.array_equal(np.sort(sel[1:]), np.arange(sel.size - 1))
            assert np.array_equal(new[:n], np.where(keys[:n] <= tau, np.inf, keys[:n])) and np.isinf(new[n])
            assert int(it[0]) == 6
    (sel,), new, it = select_tiles(jnp.full((18,), jnp.inf), 4, n=17, interpret=True)
    assert int(sel[0]) == 0 and np.isinf(np.asarray(new)).all() and int(it[0]) == 0


def test_relax_select_refuses_too_many_tiles(monkeypatch):
    """Its threshold kernel holds every key in one program: past MAX_SELECT_TILES it raises, before compiling."""
    import pytest

    from m4jax.planning.solve import tile_kernel

    monkeypatch.setattr(tile_kernel, "MAX_SELECT_TILES", 3)
    t, m, nt = 4, 1, 4
    s = t + 2
    args = (jnp.zeros((nt + 1, t, m, t)), jnp.zeros(nt + 1), jnp.zeros((9, nt), jnp.int32),
            jnp.zeros((8, nt, s, m, s)), jnp.zeros((0, nt, s, m, s)), jnp.zeros((nt, 12, m, s)),
            jnp.zeros((1,), jnp.int32))
    with pytest.raises(ValueError, match="at most 3 tiles"):
        tile_kernel.relax_select(*args, batch=2, interpret=True, depth=4, tau_iters=10)


def test_kernel_options_are_static_and_checked():
    """Frozen and hashable (a jit static argument); bad values raise."""
    import pytest

    assert hash(KERNEL_DEFAULT) == hash(KernelOptions()) and KERNEL_DEFAULT == KernelOptions()
    with pytest.raises(AttributeError):
        KERNEL_DEFAULT.depth = 3
    for bad in ({"depth": 0}, {"steps": 0}, {"inner": 1.5}, {"tau_iters": -1}):
        with pytest.raises(ValueError):
            KernelOptions(**bad)

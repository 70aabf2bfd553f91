"""Bad input never breaks the jitted update (no exception, no NaN in any layer); the Python boundary says why."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from m4jax.mapping import MapParams, init_state, move_to, update, update_padded
from m4jax.mapping.state import LAYERS

P = MapParams(shape=(40, 40), noise_factor=0.002, drift_min_points=20)
N = 4096  # one static bucket: a single compile for every example


def _primed():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.7, 0.7, (3000, 2))
    pts = np.c_[xy, 0.05 * np.sin(3 * xy[:, 0])] - [0.0, 0.0, 0.6]
    return update(init_state(P), pts, np.r_[1.0, 0, 0, 0, 0, 0, 0.6], P, stamp=0.1)


PRIMED = _primed()

special = st.sampled_from([np.nan, np.inf, -np.inf, 1e30, -1e30, 3e38, -3e38, 0.0, 1e-30])
coord = st.one_of(st.floats(-5.0, 5.0, allow_nan=False, width=32), special)


@st.composite
def clouds(draw):
    kind = draw(st.sampled_from(["empty", "all_nan", "mixed", "huge", "random"]))
    n = draw(st.integers(0, 64))
    pts = np.zeros((N, 3), np.float32)
    mask = np.zeros(N, bool)
    if kind == "empty":
        n = 0
    vals = np.array([[draw(coord) for _ in range(3)] for _ in range(n)], np.float32).reshape(n, 3)
    if kind == "all_nan":
        vals[:] = np.nan
    elif kind == "huge":
        with np.errstate(over="ignore", invalid="ignore"):
            vals = vals * np.float32(1e6)
    elif kind == "random":
        vals = np.random.default_rng(n).uniform(-3, 3, (n, 3)).astype(np.float32)
    pts[:n] = vals
    mask[:n] = True
    if draw(st.booleans()):  # many points into one cell
        pts[n : n + 2000] = [0.01, 0.01, -0.55]
        mask[n : n + 2000] = True
    return pts, mask


@st.composite
def poses(draw):
    q = np.array([draw(st.one_of(st.floats(-3, 3, width=32), special)) for _ in range(4)], np.float32)
    t = np.array([draw(st.one_of(st.floats(-100, 100, width=32), special)) for _ in range(3)], np.float32)
    return np.r_[q, t]


def _assert_total(state):
    for name in LAYERS:
        arr = np.asarray(getattr(state, name))
        assert np.isfinite(arr).all(), f"{name} has non-finite values"
    assert np.isfinite(np.asarray(state.center_z)) and np.isfinite(np.asarray(state.stamp))
    v = np.asarray(state.is_valid)
    assert ((v >= 0) & (v <= 1)).all()
    assert (np.asarray(state.variance) > 0).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(clouds(), poses(), st.one_of(st.floats(-1e3, 1e3, width=32), special))
def test_update_is_total_inside_jit(cloud, pose7, stamp):
    pts, mask = cloud
    for start in (init_state(P), PRIMED):
        new, info = update_padded(start, jnp.asarray(pts), jnp.asarray(mask), jnp.asarray(pose7), jnp.float32(stamp), p=P)
        _assert_total(new)
        assert 0 <= int(info.n_fused) <= int(mask.sum())


@settings(max_examples=15, deadline=None)
@given(st.tuples(st.one_of(st.floats(-1e4, 1e4, width=32), special), st.one_of(st.floats(-1e4, 1e4, width=32), special),
                 st.one_of(st.floats(-10, 10, width=32), special)))
def test_move_to_is_total_inside_jit(pos):
    from m4jax.mapping.state import _move_to_jit

    _assert_total(_move_to_jit(PRIMED, jnp.asarray(pos, jnp.float32), P.initial_variance))


def test_sensor_outside_the_map_and_non_unit_quaternion():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-2, 2, (1000, 3))
    far = update(PRIMED, pts, np.r_[1.0, 0, 0, 0, 500.0, -300.0, 2.0], P, stamp=0.2)  # nothing lands in the window
    _assert_total(far)
    np.testing.assert_array_equal(np.asarray(far.is_valid) >= 0.5, np.asarray(PRIMED.is_valid) >= 0.5)
    # a quaternion of norm 2 means the same rotation as its unit version (normalised inside)
    a = update(PRIMED, pts, np.r_[2.0, 0, 0, 0, 0.0, 0.0, 0.6], P, stamp=0.2)
    b = update(PRIMED, pts, np.r_[1.0, 0, 0, 0, 0.0, 0.0, 0.6], P, stamp=0.2)
    for name in LAYERS:
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))


def test_clear_errors_at_the_python_boundary():
    state = init_state(P)
    ok_pose = np.r_[1.0, 0, 0, 0, 0, 0, 0]
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        update(state, np.zeros((10, 2)), ok_pose, P)
    with pytest.raises(ValueError, match="not finite"):
        update(state, np.zeros((10, 3)), np.r_[1.0, 0, 0, np.nan, 0, 0, 0], P)
    with pytest.raises(ValueError, match="unit quaternion"):
        update(state, np.zeros((10, 3)), np.zeros(7), P)
    skew = np.eye(4)
    skew[0, 1] = 0.3  # not a rotation
    with pytest.raises(ValueError, match="not orthonormal"):
        update(state, np.zeros((10, 3)), skew, P)
    with pytest.raises(ValueError, match="shape"):
        update(state, np.zeros((10, 3)), np.eye(3), P)
    with pytest.raises(ValueError, match="params say"):
        update(state, np.zeros((10, 3)), ok_pose, MapParams(shape=(20, 20)))
    with pytest.raises(ValueError, match="not finite"):
        move_to(state, (np.inf, 0.0, 0.0), P)
    with pytest.raises(ValueError, match="resolution must be a finite number of metres in"):
        MapParams(resolution=-1.0)
    # empty and all-NaN clouds are fine, not errors: the map is unchanged apart from time
    empty = update(PRIMED, np.zeros((0, 3)), ok_pose, P, stamp=0.3)
    nan = update(PRIMED, np.full((50, 3), np.nan), ok_pose, P, stamp=0.3)
    for s in (empty, nan):
        _assert_total(s)
        np.testing.assert_array_equal(np.asarray(s.elevation), np.asarray(PRIMED.elevation))

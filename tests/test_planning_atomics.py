"""The relaxed atomic min of non-negative keys (m4jax.planning.solve._atomics), in Pallas' interpreter: the same
result as numpy's ``minimum.at`` over many programs hitting the same slots."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental import pallas as pl

from m4jax.planning.solve import _atomics


def _scatter_min(vals, idx, n, relaxed):
    def kernel(vals_ref, idx_ref, init_ref, out_ref):
        p = pl.program_id(0)
        for j in range(idx.shape[1]):  # several atomics per program, as relax_select's nine keys
            _atomics.atomic_min_keys(out_ref, idx_ref[p * idx.shape[1] + j], vals_ref[p * idx.shape[1] + j],
                                     relaxed)

    return pl.pallas_call(kernel, out_shape=jax.ShapeDtypeStruct((n,), jnp.float32), grid=(idx.shape[0],),
                          input_output_aliases={2: 0}, interpret=True)(
        vals.reshape(-1), idx.reshape(-1), jnp.full((n,), jnp.inf, jnp.float32))


@pytest.mark.parametrize("relaxed", [True, False])
def test_atomic_min_keys_matches_numpy(relaxed):
    rng = np.random.default_rng(0)
    n, programs, per = 13, 40, 3
    idx = rng.integers(0, n, (programs, per)).astype(np.int32)
    vals = rng.exponential(5.0, (programs, per)).astype(np.float32)
    vals[rng.random(vals.shape) < 0.2] = np.inf  # "nothing improved" keys
    vals[0, 0] = 0.0  # a goal's key
    want = np.full(n, np.inf, np.float32)
    np.minimum.at(want, idx.reshape(-1), vals.reshape(-1))
    got = np.asarray(jax.jit(partial(_scatter_min, n=n, relaxed=relaxed))(jnp.asarray(vals), jnp.asarray(idx)))
    np.testing.assert_array_equal(got, want)


def test_relaxed_primitive_available():
    """On the JAX this project pins, the relaxed primitive is built (no silent fallback to the slower atomic)."""
    assert _atomics.HAVE_RELAXED


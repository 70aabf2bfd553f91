"""MJX against C MuJoCo on the same rollouts, and the sharded path on 2 forced host devices.

One tiny MJX batch (4 rollouts of the full 150-step recipe) is compiled once for the module. Measured on the
2-core CI box: final chassis positions agree to ~2 mm; the tolerance is 1 cm.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from m4jax.sim import LabelConfig, Labeler, reference_labels, scenes

CFG = LabelConfig()


def _crops():
    return np.stack([scenes.flat(), scenes.wall(height_m=0.5), scenes.slope(deg=8.0), scenes.bumps(seed=1)])


@pytest.fixture(scope="module")
def child():
    """The 2-device run, started first so it compiles in parallel with the in-process one (2 CI cores)."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    proc = subprocess.Popen([sys.executable, "-c", _CHILD], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    yield proc
    if proc.poll() is None:
        proc.kill()


@pytest.fixture(scope="module")
def mjx_result(child):
    return Labeler(CFG, per_device_batch=2).from_crops(_crops())


@pytest.mark.slow
def test_mjx_matches_c_mujoco(mjx_result):
    ref = reference_labels(CFG, _crops())
    np.testing.assert_array_equal(mjx_result.label, ref.label)
    np.testing.assert_array_equal(mjx_result.label, [1, 0, 1, 1])  # the tiny MJX sanity check
    np.testing.assert_allclose(mjx_result.final_pos, ref.final_pos, atol=0.01)
    np.testing.assert_allclose(mjx_result.advance_m, ref.advance_m, atol=0.01)
    np.testing.assert_allclose(mjx_result.energy_J, ref.energy_J, rtol=0.05, atol=0.05)
    np.testing.assert_allclose(mjx_result.min_up, ref.min_up, atol=0.02)


_CHILD = r"""
import json, numpy as np, jax
from m4jax.sim import LabelConfig, Labeler, scenes
assert jax.device_count() == 2, jax.devices()
crops = np.stack([scenes.flat(), scenes.wall(height_m=0.5), scenes.slope(deg=8.0), scenes.bumps(seed=1)])
lab = Labeler(LabelConfig(), per_device_batch=2)
assert lab.chunk == 4
r = lab.from_crops(crops)
print("RESULT" + json.dumps({k: np.asarray(getattr(r, k)).tolist() for k in ("label", "advance_m", "energy_J", "final_pos")}))
"""


@pytest.mark.slow
def test_sharded_two_devices_equal_one(child, mjx_result):
    """Labels identical; floats agree to ~1e-7 (the SPMD program fuses slightly differently: measured 3e-8 m)."""
    stdout, stderr = child.communicate(timeout=600)
    assert child.returncode == 0, stderr[-3000:]
    line = [ln for ln in stdout.splitlines() if ln.startswith("RESULT")][0]
    got = json.loads(line[len("RESULT"):])
    np.testing.assert_array_equal(got["label"], mjx_result.label)
    for k in ("advance_m", "energy_J", "final_pos"):
        np.testing.assert_allclose(np.asarray(got[k], np.float32), getattr(mjx_result, k), rtol=1e-5, atol=1e-6, err_msg=k)

"""Label dataset: atomic shards + manifest, kill and resume gives the identical dataset, patch rebuild.

Uses the C MuJoCo backend (same recipe, same writer) so the CPU test stays fast; the MJX backend shares
every line of the writer but the rollout call.
"""

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from m4jax.sim import DatasetConfig, LabelConfig, fill_patches, read_dataset, write_dataset

LCFG = LabelConfig()
DCFG = DatasetConfig(shard_size=24, labels_per_terrain=12, terrain_cells=80)
N, SEED = 60, 7  # 3 shards: 24, 24, 12


def _write(out, **kw):
    return write_dataset(out, N, LCFG, DCFG, SEED, backend="mujoco", **kw)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    _write(out)
    return out


def _same(a, b):
    ma, xa = read_dataset(a)
    mb, xb = read_dataset(b)
    assert ma == mb
    assert xa.keys() == xb.keys()
    for k in xa:
        np.testing.assert_array_equal(xa[k], xb[k], err_msg=k)
    for s in ma["shards"]:  # byte-identical shard files
        assert (a / s["file"]).read_bytes() == (b / s["file"]).read_bytes()


def test_contract_fields(reference):
    man, x = read_dataset(reference)
    assert man["n"] == N and man["complete"] and man["patch_cells"] == 32 and man["resolution_m"] == 0.05
    assert [s["n"] for s in man["shards"]] == [24, 24, 12]
    assert x["patches"].shape == (N, 32, 32) and x["patches"].dtype == np.float32
    assert x["label"].dtype == np.uint8 and x["terrain_seed"].dtype == np.int64
    for k in ("advance_m", "energy_J", "yaw"):
        assert x[k].dtype == np.float32 and x[k].shape == (N,)
    assert len(np.unique(x["terrain_seed"])) == N // 12
    assert 0 < x["label"].mean() < 1  # the generator's mix has both classes
    centre = x["patches"][:, 15:17, 15:17].mean(axis=(1, 2))
    np.testing.assert_allclose(centre, 0.0, atol=1e-5)


class _Stop(Exception):
    pass


def _stop_after(k):
    calls = {"n": 0}

    def progress(n, stats):
        calls["n"] += 1
        if calls["n"] == k:
            raise _Stop()

    return progress


def test_resume_after_stop_between_and_mid_shard(reference, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(_Stop):  # shard 0 written, stopped after shard 1 was computed but before it was saved
        _write(out, progress=_stop_after(2))
    assert json.loads((out / "manifest.json").read_text())["shards"][0]["file"] == "shard_00000.npz"
    assert not (out / "shard_00001.npz").exists()
    # debris of a torn write: a temp file and a shard the manifest does not list
    (out / "shard_00001.npz.tmp").write_bytes(b"partial")
    (out / "shard_00002.npz").write_bytes(b"garbage")
    with pytest.raises(FileExistsError):
        _write(out)
    _write(out, resume=True)
    _same(reference, out)


def test_resume_after_sigkill(reference, tmp_path):
    out = tmp_path / "killed"
    code = f"""
import os, signal
from m4jax.sim import DatasetConfig, LabelConfig, write_dataset
calls = []
def progress(n, stats):
    calls.append(n)
    if len(calls) == 2:
        os.kill(os.getpid(), signal.SIGKILL)
write_dataset({str(out)!r}, {N}, LabelConfig(), DatasetConfig(shard_size=24, labels_per_terrain=12, terrain_cells=80),
              {SEED}, backend="mujoco", progress=progress)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    man = json.loads((out / "manifest.json").read_text())
    assert len(man["shards"]) == 1 and not man["complete"]
    _write(out, resume=True)
    _same(reference, out)


def test_resume_refuses_other_settings(reference, tmp_path):
    out = tmp_path / "other"
    with pytest.raises(_Stop):
        _write(out, progress=_stop_after(1))
    with pytest.raises(ValueError, match="seed"):
        write_dataset(out, N, LCFG, DCFG, SEED + 1, backend="mujoco", resume=True)


def test_fill_patches_rebuilds_exactly(reference, tmp_path):
    out = tmp_path / "compact"
    _write(out, patches=False)
    _, x = read_dataset(out)
    assert "patches" not in x
    fill_patches(out)
    _, x = read_dataset(out)
    _, ref = read_dataset(reference)
    for k in ref:
        np.testing.assert_array_equal(x[k], ref[k], err_msg=k)


def test_bad_input():
    with pytest.raises(ValueError, match="multiple"):
        DatasetConfig(shard_size=25, labels_per_terrain=12)
    with pytest.raises(ValueError, match="backend"):
        write_dataset("/nonexistent/never", 10, backend="warp")

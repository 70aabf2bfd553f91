"""Training loop: loss goes down on a fixed synthetic task, exact resume after SIGKILL, data checks."""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from m4jax.traversability.config import NetConfig, footprint_mask, init_params
from m4jax.traversability.data import load_labels, split_by_seed, synthetic_rule, write_synthetic_dataset
from m4jax.traversability.predict import predict_patches
from m4jax.traversability.train import TrainConfig, net_config_for, train
from m4jax.traversability.weights import TraversabilityNet, load_weights


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("labels")
    return write_synthetic_dataset(d, 384, seed=2, patch_cells=16, terrains=6, shard_size=128)


def _cfg(dataset, tmp_path, name, **kw):
    base = dict(data=Path(dataset), out=tmp_path / name, export=tmp_path / f"{name}.safetensors", epochs=5,
                batch_size=32, lr=1e-2, progress=False, ckpt_every=1000)
    return TrainConfig(**{**base, **kw})


def _bce(prob, y):
    p = np.clip(prob, 1e-7, 1 - 1e-7)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def test_synthetic_dataset_follows_its_rule(dataset):
    data = load_labels(dataset, "drive")
    assert data.patches.shape == (384, 16, 16) and 0.2 < data.label.mean() < 0.9
    assert np.all(data.patches[:, 7:9, 7:9].min() > -1) and len(np.unique(data.terrain_seed)) == 6
    region = footprint_mask(NetConfig(patch_cells=16))
    np.testing.assert_array_equal(synthetic_rule(data.patches, 0.05, region), data.label)
    tr, va = split_by_seed(data.terrain_seed, 0.2, 0)
    assert not set(data.terrain_seed[tr]) & set(data.terrain_seed[va]) and len(tr) + len(va) == 384


def test_tiny_training_lowers_loss(dataset, tmp_path):
    cfg = _cfg(dataset, tmp_path, "tiny")
    data = load_labels(dataset)
    tr, va = split_by_seed(data.terrain_seed, cfg.val_fraction, cfg.seed)
    ncfg = net_config_for(cfg, data)
    init = TraversabilityNet(ncfg, {k: np.asarray(v) for k, v in init_params(ncfg, cfg.seed).items()})
    before = _bce(predict_patches(init, data.patches[tr])[:, 0], data.label[tr])
    records = []
    result = train(cfg, data, log=records.append)
    model = load_weights(result["export"])
    after = _bce(predict_patches(model, data.patches[tr])[:, 0], data.label[tr])
    assert after < 0.75 * before, (before, after)
    assert records[-1]["val_auc"] > 0.8 and records[-1]["step"] == result["steps"]
    lines = [json.loads(x) for x in (tmp_path / "tiny" / "metrics.jsonl").read_text().splitlines()]
    assert lines == records and {"val_auc", "val_acc", "val_ece", "val_brier", "train_loss"} <= set(lines[-1])
    meta = model.metadata
    assert meta["data_hash"] == data.data_hash and meta["mode"] == "drive" and meta["resolution_m"] == 0.05
    assert meta["trained_on"]["n_val"] == len(va) and "classical_min_auc" in meta["metrics"]
    # The run directory now holds checkpoints: a second start without --resume is refused.
    with pytest.raises(ValueError, match="--resume"):
        train(cfg, data)
    with pytest.raises(ValueError, match="settings differ.*lr"):
        train(dataclasses.replace(cfg, resume=True, lr=0.5), data)


def _latest(ckpt_dir: Path) -> int:
    from m4jax.traversability import checkpoint

    return max(checkpoint.steps(ckpt_dir), default=-1)


@pytest.mark.slow
def test_resume_after_sigkill_gives_identical_weights(dataset, tmp_path):
    # Uninterrupted reference; checkpoint cadence does not change the weights.
    ref_cfg = _cfg(dataset, tmp_path, "ref", classical_baseline=False)
    ref = train(ref_cfg)
    total = ref["steps"]
    run_cfg = _cfg(dataset, tmp_path, "run", ckpt_every=1, classical_baseline=False)
    argv = [sys.executable, "-m", "m4jax.traversability.train_cli", "--data", str(dataset), "--out", str(run_cfg.out),
            "--export", str(run_cfg.export), "--epochs", "5", "--batch-size", "32", "--lr", "0.01",
            "--ckpt-every", "1", "--no-progress", "--no-classical-baseline"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ckpt = run_cfg.out / "checkpoints"
    deadline = time.time() + 240
    while _latest(ckpt) < 3 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = _latest(ckpt)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    assert 3 <= killed_at < total and not run_cfg.export.exists()
    resumed = train(dataclasses.replace(run_cfg, resume=True))
    assert resumed["steps"] == total
    a, b = load_weights(ref["export"]).params, load_weights(resumed["export"]).params
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    ref_lines = (ref_cfg.out / "metrics.jsonl").read_text()
    assert (run_cfg.out / "metrics.jsonl").read_text() == ref_lines


def test_export_defaults_to_the_run_dir_and_never_replaces_shipped_weights(dataset, tmp_path):
    from m4jax.traversability.weights import weights_path

    cfg = TrainConfig(data=Path(dataset), out=tmp_path / "run")
    assert cfg.export_path() == tmp_path / "run" / "traversability_drive.safetensors"
    shipped = weights_path("drive")
    before = shipped.read_bytes()
    with pytest.raises(ValueError, match="--replace-shipped"):
        train(dataclasses.replace(cfg, export=shipped), load_labels(dataset))
    assert shipped.read_bytes() == before and not (tmp_path / "run").exists()
    dataclasses.replace(cfg, export=shipped, replace_shipped=True).check_export()  # allowed when asked


def test_checkpoint_roundtrip_skips_a_corrupt_newest_file(tmp_path):
    import warnings

    import optax

    from m4jax.traversability import checkpoint

    params = {"w": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.float32(0.5)}
    opt = optax.adamw(1e-2).init(params)
    state = {"params": params, "opt_state": opt, "step": np.asarray(7, np.int64)}
    for step in (1, 2, 3):
        checkpoint.save(tmp_path, step, state)
    assert checkpoint.steps(tmp_path) == [2, 3]  # keeps two
    got, step = checkpoint.restore(tmp_path, state)
    assert step == 3 and np.array_equal(got["params"]["w"], params["w"]) and int(got["step"]) == 7
    assert type(got["opt_state"]) is type(opt)
    newest = tmp_path / "step_00000003.safetensors"
    newest.write_bytes(newest.read_bytes()[:50])
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert checkpoint.restore(tmp_path, state)[1] == 2
    with pytest.raises(ValueError, match="structure"):
        checkpoint.restore(tmp_path, {"other": np.zeros(2)})
    assert checkpoint.restore(tmp_path / "none", state) is None
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_label_set_errors(dataset, tmp_path):
    with pytest.raises(ValueError, match="mode 'drive', not 'crawl'"):
        load_labels(dataset, "crawl")
    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    shard = bad / "shard_00001.npz"
    raw = bytearray(shard.read_bytes())
    raw[-40] ^= 0xFF
    shard.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="sha256"):
        load_labels(bad)
    with pytest.raises(FileNotFoundError, match="manifest"):
        load_labels(tmp_path)


def test_report_table_and_figure(dataset, tmp_path):
    """The report's classical row equals a brute-force per-patch classical score + pairwise AUC."""
    from m4jax.traversability.classical import classical_traversability
    from m4jax.traversability.report import ReportConfig, report

    data = load_labels(dataset)
    model = TraversabilityNet(net_config_for(_cfg(dataset, tmp_path, "r"), data),
                                {k: np.asarray(v) for k, v in init_params(NetConfig(patch_cells=16)).items()})
    res = report(ReportConfig(data=Path(dataset), out=tmp_path / "rep"), model=model, data=data)
    assert Path(res["figure"]).stat().st_size > 10_000 and "| classical, footprint min |" in res["table"]
    _, va = split_by_seed(data.terrain_seed, 0.2, 0)
    region = footprint_mask(model.config)
    s = np.array([np.asarray(classical_traversability(p, 0.05))[region].min() for p in data.patches[va]])
    y = data.label[va].astype(bool)
    pos, neg = s[y], s[~y]
    brute = (np.sum(pos[:, None] > neg[None, :]) + 0.5 * np.sum(pos[:, None] == neg[None, :])) / (len(pos) * len(neg))
    assert res["results"]["classical, footprint min"]["auc"] == pytest.approx(brute, abs=1e-9)

"""Traversability net: the math against a NumPy brute force, invariances, weights files, inference API."""

import json

import numpy as np
import pytest

from m4jax.traversability import weights
from m4jax.traversability.config import NetConfig, init_params, param_shapes
from m4jax.traversability.metrics import roc_auc
from m4jax.traversability.modules import build, from_net, params_of
from m4jax.traversability.predict import predict, predict_layers
from m4jax.traversability.weights import FORMAT, TraversabilityNet, as_model, default_model, load_weights, save_weights

SHALLOW = NetConfig(arch="shallow", patch_cells=16)
DEEP = NetConfig(arch="deep", channels=2, hidden=4, patch_cells=16)


@pytest.fixture(scope="module")
def models():
    return {c.arch: as_model(build(c, seed=3)) for c in (SHALLOW, DEEP)}


@pytest.fixture(scope="module")
def terrain():
    rng = np.random.default_rng(0)
    h = np.cumsum(rng.normal(size=(24, 30)), axis=1).astype(np.float32) * 0.02
    h[:, 15:] += 0.2  # a step along +x
    return h


def _shallow_reference(params, cfg, h):
    """Wellhausen & Hutter written out in NumPy: zero-sum dilated 3x3 taps, |.|, softplus 1x1, exp(-.)."""
    x = (h - h.mean()) * cfg.height_scale
    feats = []
    for d in cfg.dilations:
        k = np.asarray(params[f"conv_d{d}"], np.float64)[:, :, 0, :]
        k = k - k.mean(axis=(0, 1), keepdims=True)
        xp = np.pad(x, d, mode="edge")
        out = np.zeros(h.shape + (k.shape[-1],))
        for i in range(3):
            for j in range(3):
                out += xp[i * d : i * d + h.shape[0], j * d : j * d + h.shape[1], None] * k[i, j]
        feats.append(out)
    w = np.log1p(np.exp(np.asarray(params["head_raw"], np.float64)))
    return np.exp(-(np.abs(np.concatenate(feats, -1)) @ w))[..., 0]


def test_shallow_matches_numpy_reference(models, terrain):
    m = models["shallow"]
    assert sum(v.size for k, v in m.params.items() if k != "readout") == 120  # the W&H parameter count
    got = np.asarray(predict(m, terrain, 0.05, headings="forward"))
    ref = _shallow_reference(m.params, SHALLOW, terrain)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("arch", ["shallow", "deep"])
def test_output_range_and_offset_invariance(models, terrain, arch):
    m = models[arch]
    base = np.asarray(predict(m, terrain, 0.05))
    assert base.shape == terrain.shape and np.all((base >= 0) & (base <= 1))
    assert base.std() > 1e-3  # not constant: the step shows up
    for offset in (-3.7, 250.0):
        shifted = np.asarray(predict(m, terrain + np.float32(offset), 0.05))
        np.testing.assert_allclose(shifted, base, atol=2e-5 * max(1.0, abs(offset) / 10))


@pytest.mark.parametrize("arch", ["shallow", "deep"])
def test_axis_headings_equal_rotated_maps(models, terrain, arch):
    """Heading k (counter-clockwise, planner DIRS order) = the +x net run on the map rotated by -k*45 deg."""
    m = models[arch]
    allh = np.asarray(predict(m, terrain, 0.05, headings="all"))
    assert allh.shape == (8,) + terrain.shape
    rot = terrain
    for k in (0, 2, 4, 6):
        # rot[i, j] = terrain in a frame whose +x is heading k; map results back cell by cell.
        fwd = np.asarray(predict(m, rot, 0.05, headings="forward"))
        back = fwd
        for _ in range(k // 2):  # undo the quarter turns: out_world[r, c] = out'[W-1-c, r]
            back = back.T[:, ::-1]  # inverse of a -> a[:, ::-1].T
        np.testing.assert_allclose(allh[k], back, atol=1e-5)
        rot = rot[:, ::-1].T  # next heading: turn the frame a further 90 deg
    np.testing.assert_allclose(np.asarray(predict(m, terrain, 0.05)), allh[[0, 2, 4, 6]].min(0), atol=1e-6)


def test_invalid_cells_masked_without_nan(models, terrain):
    h = terrain.copy()
    h[5:9, 3:7] = np.nan
    valid = np.isfinite(h)
    with pytest.raises(ValueError, match="non-finite"):
        predict(models["shallow"], h, 0.05)
    out = np.asarray(predict(models["shallow"], h, 0.05, valid_mask=valid, invalid_value=0.0))
    assert np.all(np.isfinite(out)) and np.all(out[~valid] == 0.0)
    far = np.zeros_like(valid)
    far[15:, 20:] = True  # well beyond the 7x7 receptive field of the hole
    clean = np.asarray(predict(models["shallow"], terrain, 0.05))
    np.testing.assert_allclose(out[far], clean[far], atol=1e-5)


def test_other_resolution_is_resampled(models, terrain):
    m = models["shallow"]
    out = np.asarray(predict(m, terrain, 0.1))
    assert out.shape == terrain.shape and np.all((out >= 0) & (out <= 1))
    # A flat map scores the same at any resolution (same shapes as above: no new compile).
    flat = np.asarray(predict(m, np.full_like(terrain, 2.0), 0.1))
    np.testing.assert_allclose(flat, np.asarray(predict(m, np.zeros_like(terrain), 0.05)), atol=1e-6)


@pytest.mark.parametrize("arch", ["shallow", "deep"])
def test_save_load_roundtrip_exact(models, terrain, tmp_path, arch):
    m = models[arch]
    path = save_weights(tmp_path / "w.safetensors", m, {"metrics": {"val_auc": 0.5}, "data_hash": "abc"})
    back = load_weights(path)
    assert back.config == m.config and back.metadata["data_hash"] == "abc"
    assert back.metadata["mode"] == "drive" and back.metadata["resolution_m"] == 0.05
    for k, v in m.params.items():
        assert np.array_equal(back.params[k], np.asarray(v)), k
    assert np.array_equal(np.asarray(predict(back, terrain, 0.05)), np.asarray(predict(m, terrain, 0.05)))
    mod = from_net(back)  # and back into an NNX module
    assert np.array_equal(np.asarray(params_of(mod)["conv_d2"]), m.params["conv_d2"])


def test_bad_weights_files_give_clear_errors(models, tmp_path):
    from safetensors.numpy import save_file

    with pytest.raises(FileNotFoundError, match="do not exist"):
        load_weights(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00\x01 not a safetensors file at all" * 3)
    with pytest.raises(ValueError, match="not a readable safetensors"):
        load_weights(junk)
    good = save_weights(tmp_path / "good.safetensors", models["shallow"])
    trunc = tmp_path / "trunc.safetensors"
    trunc.write_bytes(good.read_bytes()[:-100])
    with pytest.raises(ValueError, match="not a readable safetensors"):
        load_weights(trunc)
    params = {k: np.asarray(v) for k, v in models["shallow"].params.items()}
    meta = {"format": FORMAT, "config": SHALLOW.to_json()}
    bad_shape = dict(params, conv_d2=np.zeros((3, 3, 1, 5), np.float32))
    save_file(bad_shape, str(tmp_path / "shape.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match="conv_d2"):
        load_weights(tmp_path / "shape.safetensors")
    save_file(params, str(tmp_path / "arch.safetensors"), metadata={**meta, "config": DEEP.to_json()})
    with pytest.raises(ValueError, match="do not match the 'deep' net"):
        load_weights(tmp_path / "arch.safetensors")
    save_file(params, str(tmp_path / "fmt.safetensors"), metadata={"config": SHALLOW.to_json()})
    with pytest.raises(ValueError, match="not an m4jax traversability weights file"):
        load_weights(tmp_path / "fmt.safetensors")
    nan = dict(params, head_raw=np.full_like(params["head_raw"], np.nan))
    save_file(nan, str(tmp_path / "nan.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match="non-finite"):
        load_weights(tmp_path / "nan.safetensors")


def test_default_model_none_without_file_and_loads_shipped(monkeypatch, tmp_path, models):
    default_model.cache_clear()
    monkeypatch.setattr(weights, "weights_path", lambda mode: tmp_path / f"traversability_{mode}.safetensors")
    assert default_model("drive") is None
    save_weights(tmp_path / "traversability_drive.safetensors", models["shallow"])
    default_model.cache_clear()
    got = default_model("drive")
    assert got is not None and got.config == SHALLOW
    default_model.cache_clear()


@pytest.mark.parametrize("mode,variant", [("drive", ""), ("crouch", ""), ("drive", "deep")])
def test_shipped_weights_if_present_are_valid(mode, variant):
    path = weights.weights_path(mode, variant)
    if path is None or not path.is_file():
        pytest.skip(f"no shipped {mode} {variant} weights in this checkout")
    m = load_weights(path)
    meta = m.metadata
    assert meta["mode"] == mode and "data_hash" in meta and "val_auc" in meta["metrics"]
    assert meta["metrics"]["val_auc"] > meta["metrics"]["classical_mean_auc"] > 0.5
    out = np.asarray(predict(m, np.zeros((20, 20), np.float32), m.config.resolution_m))
    assert np.all(out > 0.5)  # flat ground is traversable
    json.dumps(meta)


def test_roc_auc_matches_pairwise_brute_force():
    rng = np.random.default_rng(5)
    s = np.round(rng.uniform(size=300), 2)  # with ties
    y = rng.uniform(size=300) < 0.4
    pos, neg = s[y], s[~y]
    brute = (np.sum(pos[:, None] > neg[None, :]) + 0.5 * np.sum(pos[:, None] == neg[None, :])) / (len(pos) * len(neg))
    assert roc_auc(s, y) == pytest.approx(brute, abs=1e-12)
    assert np.isnan(roc_auc(s, np.ones(300, bool)))


def test_one_output_per_mode(terrain):
    cfg = NetConfig(modes=("drive", "crouch"), patch_cells=16)
    m = as_model(build(cfg, seed=1))
    head = np.asarray(m.params["head_raw"]).copy()
    head[:, 1] = np.linspace(-4.0, 1.0, len(head))  # a different head for the second mode
    m = TraversabilityNet(cfg, {**m.params, "head_raw": head})
    layers = predict_layers(m, terrain, 0.05)
    assert set(layers) == {"drive", "crouch"}
    # Each layer is the +x net with that mode's head column alone.
    for i, mode in enumerate(cfg.modes):
        single = TraversabilityNet(NetConfig(patch_cells=16, modes=(mode,)),
                                     {**m.params, "head_raw": m.params["head_raw"][:, i : i + 1],
                                      "readout": m.params["readout"][..., i : i + 1]})
        np.testing.assert_allclose(np.asarray(layers[mode]), np.asarray(predict(single, terrain, 0.05)), atol=1e-6)
    assert not np.allclose(np.asarray(layers["drive"]), np.asarray(layers["crouch"]))
    with pytest.raises(KeyError, match="fly"):
        predict(m, terrain, 0.05, mode="fly")


def test_param_shapes_match_the_modules():
    for cfg in (SHALLOW, DEEP, NetConfig(arch="deep", modes=("drive", "crouch"))):
        built = {k: tuple(np.shape(v)) for k, v in init_params(cfg).items()}
        assert built == param_shapes(cfg)
        for seed in (0, 3):  # the JAX-only init draws exactly what the NNX module draws from nnx.Rngs(seed)
            pure, nnx_params = init_params(cfg, seed), params_of(build(cfg, seed))
            assert set(pure) == set(nnx_params)
            for k, v in pure.items():
                assert v.dtype == nnx_params[k].dtype and np.array_equal(np.asarray(v), np.asarray(nnx_params[k])), k


def test_inference_needs_no_flax():
    """Scoring a map with shipped weights, and the training and report code, import JAX only (no Flax)."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['flax'] = None\n"
        "import numpy as np\n"
        "from m4jax.traversability import default_model, predict\n"
        "m = default_model('drive')\n"
        "s = np.asarray(predict(m, np.zeros((40, 40), np.float32), 0.05))\n"
        "assert s.shape == (40, 40) and np.all((s >= 0) & (s <= 1)), s\n"
        "import m4jax.traversability.report, m4jax.traversability.train\n"
        "from m4jax.traversability.config import NetConfig, init_params\n"
        "assert init_params(NetConfig(arch='deep'))['head'].shape == (16, 1)\n"
        "assert 'flax' not in [k for k, v in sys.modules.items() if v is not None]\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]

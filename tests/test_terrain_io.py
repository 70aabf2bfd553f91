"""Height-map loading and saving: formats, axis convention, round trips, a real DEM, and clear errors."""

import numpy as np
import pytest
from PIL import Image

from m4jax.grid import GridSpec
from m4jax.terrain.generate import generate
from m4jax.terrain.io import load_heightmap, save_heightmap


def test_npz_round_trip_is_exact(tmp_path):
    h = generate(0, (40, 70), 0.05)
    grid = GridSpec(0.05, h.shape, (-1.0, 2.5))
    out = save_heightmap(tmp_path / "map.npz", h, grid)
    h2, g2 = load_heightmap(out)
    np.testing.assert_array_equal(h2, h)
    assert g2 == grid and h2.dtype == np.float32
    assert list(tmp_path.iterdir()) == [out]  # the temporary file is gone


def test_npz_arguments_override_the_file(tmp_path):
    h = np.arange(12, dtype=np.float64).reshape(3, 4)
    np.savez(tmp_path / "m.npz", height=h, resolution=0.1, origin=[1.0, 2.0])
    h2, g = load_heightmap(tmp_path / "m.npz", resolution=0.2, scale=0.5, origin=(0.0, -1.0))
    np.testing.assert_allclose(h2, h * 0.5)
    assert g == GridSpec(0.2, (3, 4), (0.0, -1.0))


def test_npz_single_array_and_npy(tmp_path):
    h = np.random.default_rng(0).normal(size=(5, 6)).astype(np.float32)
    np.savez(tmp_path / "one.npz", h)  # stored as arr_0
    h2, g = load_heightmap(tmp_path / "one.npz", resolution=0.25)
    np.testing.assert_array_equal(h2, h)
    assert g.shape == (5, 6) and g.origin == (0.0, 0.0)
    np.save(tmp_path / "one.npy", h)
    np.testing.assert_array_equal(load_heightmap(tmp_path / "one.npy", resolution=0.25)[0], h)


def test_png_8bit_axis_flip_and_scale(tmp_path):
    # Image top row is bright: in the map that is the largest y, i.e. the last array row.
    px = np.zeros((4, 3), np.uint8)
    px[0, :] = 255
    px[1, 2] = 51
    Image.fromarray(px).save(tmp_path / "m.png")
    h, g = load_heightmap(tmp_path / "m.png", resolution=0.5, scale=2.0)
    assert g.shape == (4, 3) and h.dtype == np.float32
    np.testing.assert_allclose(h[3], [2.0, 2.0, 2.0])
    np.testing.assert_allclose(h[2, 2], 51 / 255 * 2.0, rtol=1e-6)
    np.testing.assert_allclose(h[:2], 0.0)
    # The bright row sits at the largest y in the world.
    x, y = g.cell_to_world(np.array([3, 0]))
    assert y == pytest.approx(g.origin[1] + g.size[1] - 0.25)


def test_png_16bit_round_trip(tmp_path):
    h = generate(3, (33, 47), 0.1)
    h = h - h.min()
    grid = GridSpec(0.1, h.shape)
    save_heightmap(tmp_path / "m.png", h, grid, scale=2.0)
    assert Image.open(tmp_path / "m.png").mode == "I;16"
    h2, g2 = load_heightmap(tmp_path / "m.png", resolution=0.1, scale=2.0)
    assert g2 == grid
    assert np.abs(h2 - h).max() <= 2.0 / 131070 + 1e-6  # half a 16-bit step


def test_png_grey_stored_as_rgb_is_accepted_colour_is_not(tmp_path):
    grey = np.repeat(np.arange(6, dtype=np.uint8).reshape(2, 3)[..., None] * 40, 3, axis=2)
    Image.fromarray(grey).save(tmp_path / "g.png")
    h, _ = load_heightmap(tmp_path / "g.png", resolution=1.0, scale=255.0)
    np.testing.assert_allclose(h, np.flipud(grey[..., 0]).astype(np.float32))
    grey[0, 0, 1] = 7
    Image.fromarray(grey).save(tmp_path / "c.png")
    with pytest.raises(ValueError, match="colour"):
        load_heightmap(tmp_path / "c.png", resolution=1.0, scale=1.0)


def test_real_dem_from_matplotlib():
    import matplotlib.cbook as cbook

    path = cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False)
    with np.load(path) as d:
        raw = d["elevation"]
    # 3 arc-seconds ~ 90 m cells; the file's own dx is in degrees, so the resolution comes from us.
    h, g = load_heightmap(path, resolution=90.0)
    assert h.shape == raw.shape == (344, 403) and g.resolution == 90.0
    np.testing.assert_array_equal(h, raw.astype(np.float32))
    assert 200 < h.min() < h.max() < 2000  # metres above sea level (Tennessee valley and ridges)


@pytest.mark.parametrize(
    "make, kwargs, exc, match",
    [
        (lambda p: np.savez(p / "m.npz", height=np.zeros((3, 3))), {}, ValueError, "no resolution"),
        (lambda p: np.savez(p / "m.npz", height=np.zeros((3, 3, 2)), resolution=0.1), {}, ValueError, "2-D"),
        (lambda p: np.savez(p / "m.npz", height=np.zeros((0, 4)), resolution=0.1), {}, ValueError, "empty"),
        (lambda p: np.savez(p / "m.npz", height=np.array([[0.0, np.nan]]), resolution=0.1), {}, ValueError, "non-finite"),
        (lambda p: np.savez(p / "m.npz", height=np.zeros((2, 2)), resolution=-1.0), {}, ValueError, "resolution"),
        (lambda p: np.savez(p / "m.npz", a=np.zeros((2, 2)), b=np.ones((2, 2))), {"resolution": 1}, ValueError, "key="),
        (lambda p: np.savez(p / "m.npz", height=np.array([{"a": 1}], dtype=object)), {"resolution": 1}, ValueError, "pickle"),
        (lambda p: (p / "m.npz").write_bytes(b"not a zip at all"), {"resolution": 1}, ValueError, "not a readable .npz"),
        (lambda p: (p / "m.npy").write_bytes(b"garbage"), {"resolution": 1}, ValueError, "not a readable .npy"),
        (lambda p: (p / "m.png").write_bytes(b"\x89PNG\r\n\x1a\n broken"), {"resolution": 1, "scale": 1}, ValueError, "PNG"),
        (lambda p: Image.new("L", (2, 2)).save(p / "m.png"), {"scale": 1.0}, ValueError, "no resolution"),
        (lambda p: Image.new("L", (2, 2)).save(p / "m.png"), {"resolution": 1.0}, ValueError, "scale="),
        (lambda p: (p / "m.tif").write_bytes(b"x"), {"resolution": 1}, ValueError, "unknown height-map extension"),
        (lambda p: None, {"resolution": 1}, FileNotFoundError, "does not exist"),
    ],
)
def test_bad_files_give_clear_errors(tmp_path, make, kwargs, exc, match):
    make(tmp_path)
    files = list(tmp_path.iterdir())
    path = files[0] if files else tmp_path / "missing.npz"
    with pytest.raises(exc, match=match):
        load_heightmap(path, **kwargs)


def test_save_rejects_bad_input(tmp_path):
    grid = GridSpec(0.1, (2, 2))
    with pytest.raises(ValueError, match="shape"):
        save_heightmap(tmp_path / "m.npz", np.zeros((3, 2)), grid)
    with pytest.raises(ValueError, match=">= 0"):
        save_heightmap(tmp_path / "m.png", -np.ones((2, 2)), grid)
    with pytest.raises(ValueError, match="scale"):
        save_heightmap(tmp_path / "m.png", np.ones((2, 2)), grid, scale=0.5)
    with pytest.raises(ValueError, match=".npz or .png"):
        save_heightmap(tmp_path / "m.txt", np.ones((2, 2)), grid)
    assert list(tmp_path.iterdir()) == []

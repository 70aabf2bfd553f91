"""The procedural terrain generator: determinism, variety, features of the asked size, bad input."""

import numpy as np
import pytest

from m4jax.terrain.generate import FEATURES, generate, generate_batch, gradient_noise

ONLY = {f: False for f in FEATURES}  # everything off; tests switch on what they look at


def test_deterministic_by_seed():
    a = generate(7, (60, 90), 0.05)
    b = generate(7, (60, 90), 0.05)
    assert a.dtype == np.float32 and a.shape == (60, 90)
    np.testing.assert_array_equal(a, b)


def test_different_seeds_differ():
    maps = generate_batch([0, 1, 2], (64, 64), 0.1)
    assert maps.shape == (3, 64, 64) and maps.dtype == np.float32
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.abs(maps[i] - maps[j]).mean() > 1e-3
    np.testing.assert_array_equal(maps[1], generate(1, (64, 64), 0.1))


def test_switching_a_family_off_leaves_the_others_in_place():
    full = generate(3, (80, 80), 0.05, **{**ONLY, "noise": True, "bumps": True, "walls": 2})
    no_walls = generate(3, (80, 80), 0.05, **{**ONLY, "noise": True, "bumps": True})
    walls_only = generate(3, (80, 80), 0.05, **{**ONLY, "walls": 2})
    np.testing.assert_allclose(full, no_walls + walls_only, atol=1e-6)


@pytest.mark.parametrize("shape, res", [((1, 1), 0.1), ((3, 200), 0.02), ((257, 31), 0.2)])
def test_shapes_and_finite(shape, res):
    h = generate(11, shape, res)
    assert h.shape == shape and h.dtype == np.float32 and np.isfinite(h).all()


def test_steps_jump_by_the_asked_height():
    h = generate(5, (120, 120), 0.05, **{**ONLY, "steps": 1}, feature_height=(0.17, 0.17))
    vals = np.unique(h)
    np.testing.assert_allclose(vals, [0.0, 0.17], atol=1e-6)
    jumps = np.concatenate([np.abs(np.diff(h, axis=0)).ravel(), np.abs(np.diff(h, axis=1)).ravel()])
    np.testing.assert_allclose(jumps.max(), 0.17, atol=1e-6)
    # A plateau of at least 1 m a side is mostly inside the 6 m map: a real patch, not a speck.
    assert (h > 0).sum() * 0.05**2 > 0.2


def test_walls_are_tall_and_thin():
    res = 0.05
    h = generate(2, (200, 200), res, **{**ONLY, "walls": 1}, wall_height=(0.8, 0.8), wall_thickness=(0.2, 0.2))
    assert np.isclose(h.max(), 0.8, atol=1e-6) and np.isin(h, [0.0, np.float32(0.8)]).all()
    area = (h > 0).sum() * res * res
    assert 0.1 < area < 6.0 * 0.2 * 1.2  # at most the longest wall, at least part of one on the map


def test_holes_go_down_bumps_go_up():
    holes = generate(4, (100, 100), 0.05, **{**ONLY, "holes": 3}, feature_height=(0.1, 0.25))
    assert holes.max() == 0.0 and -0.75 - 1e-6 <= holes.min() <= -0.1 + 1e-6
    bumps = generate(4, (100, 100), 0.05, **{**ONLY, "bumps": 3}, feature_height=(0.1, 0.25))
    assert bumps.min() >= 0.0 and 0.1 - 1e-6 <= bumps.max() <= 0.75 + 1e-6


def test_rails_and_bars_are_thin_ridges():
    res = 0.02
    h = generate(9, (200, 200), res, **{**ONLY, "rails": 1}, rail_width=(0.04, 0.04), feature_height=(0.1, 0.1))
    area = (h > 0).sum() * res * res
    assert 0.0 < area <= 5.0 * 0.06  # a ridge ~0.04 m wide, at most 5 m long (plus rasterisation)
    b = generate(9, (300, 300), res, **{**ONLY, "bars": 1}, feature_height=(0.1, 0.1))
    assert np.isclose(b.max(), 0.1, atol=1e-6)


def test_noise_amplitude_bound_and_smoothness():
    h = generate(1, (200, 200), 0.05, **{**ONLY, "noise": True}, noise_amplitude=0.3, noise_wavelengths=(4.0, 1.0))
    assert np.abs(h).max() <= 0.3 + 1e-6 and h.std() > 0.01
    # Smooth: neighbour differences are far below the amplitude (no lattice seams or white noise).
    assert np.abs(np.diff(h, axis=1)).max() < 0.1


def test_gradient_noise_is_bounded_with_the_asked_wavelength():
    rng = np.random.default_rng(0)
    n = gradient_noise(rng, (256, 256), 16.0)
    assert np.abs(n).max() <= 1.0 and n.std() > 0.1
    # Correlation length ~ the wavelength: neighbours correlate, cells 4 wavelengths apart do not.
    near = np.corrcoef(n[:, :-1].ravel(), n[:, 1:].ravel())[0, 1]
    far = np.corrcoef(n[:, :-64].ravel(), n[:, 64:].ravel())[0, 1]
    assert near > 0.95 and abs(far) < 0.2


def test_exact_count_is_resolution_independent():
    # The same features in metres at two resolutions: the plateau area agrees to rasterisation error.
    kw = {**ONLY, "steps": 1, "feature_height": (0.1, 0.1)}
    coarse = generate(8, (50, 50), 0.1, **kw)
    fine = generate(8, (100, 100), 0.05, **kw)
    assert abs((coarse > 0).sum() * 0.01 - (fine > 0).sum() * 0.0025) < 0.35


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"shape": (0, 5)}, "shape"),
        ({"shape": (5,)}, "shape"),
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": float("nan")}, "resolution"),
        ({"steps": -2}, "steps"),
        ({"feature_height": (0.3, 0.1)}, "feature_height"),
        ({"wall_thickness": (0.0, 0.1)}, "wall_thickness"),
        ({"density": {"craters": 1.0}}, "density"),
        ({"noise_wavelengths": ()}, "noise_wavelengths"),
    ],
)
def test_bad_input_is_named(kwargs, match):
    args = {"seed": 0, "shape": (10, 10), "resolution": 0.1, **kwargs}
    with pytest.raises(ValueError, match=match):
        generate(args.pop("seed"), args.pop("shape"), args.pop("resolution"), **args)

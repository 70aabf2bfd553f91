"""The classical geometric score against a brute-force NumPy evaluation of its documented formula."""

import numpy as np
import pytest

from m4jax.traversability.classical import ClassicalParams, classical_traversability, plane_grade

RES = 0.1


def _window(h, i, j, k):
    return h[max(i - k, 0): i + k + 1, max(j - k, 0): j + k + 1]  # in-map cells only


def _lstsq_grades(h, k, res):
    """``(H, W)`` grade of the least-squares plane ``z = a + b x + c y`` fitted by ``numpy.linalg.lstsq`` to each
    ``(2k+1)^2`` window of ``h`` (edge cells repeated outward)."""
    hp = np.pad(h, k, mode="edge")
    dy, dx = np.mgrid[-k:k + 1, -k:k + 1]
    A = np.column_stack([np.ones(dx.size), dx.ravel() * res, dy.ravel() * res])
    return np.array([[np.hypot(*np.linalg.lstsq(A, hp[i:i + 2 * k + 1, j:j + 2 * k + 1].ravel(), rcond=None)[0][1:])
                      for j in range(h.shape[1])] for i in range(h.shape[0])])


def _oracle(h, res, p=ClassicalParams()):
    """The module docstring's score, cell by cell: slope of the 3x3 mean surface (edge-padded central differences)
    max over the window; step = the larger of the window max - min less the window's least-squares plane's rise
    across it and the largest height difference from a window cell to one of its 4 neighbours (in the map) less the
    plane's rise over one cell; RMS roughness about the window mean; ``clip(1 - 0.5 max_i(x_i / L_i), 0, 1)``."""
    k = max(1, int(round(p.window_m / res)))
    H, W = h.shape

    def box(a, r):
        return np.array([[_window(a, i, j, r).mean() for j in range(W)] for i in range(H)])

    s = np.pad(box(h, 1), 1, mode="edge")
    slope = np.arctan(np.hypot((s[1:-1, 2:] - s[1:-1, :-2]) / (2 * res), (s[2:, 1:-1] - s[:-2, 1:-1]) / (2 * res)))
    grade = _lstsq_grades(h, k, res)
    mean_k = box(h, k)
    dev2 = (h - mean_k) ** 2
    jump = np.zeros_like(h)
    for i in range(H):
        for j in range(W):
            for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
                if 0 <= a < H and 0 <= b < W:
                    jump[i, j] = max(jump[i, j], abs(h[a, b] - h[i, j]))
    out = np.zeros_like(h)
    for i in range(H):
        for j in range(W):
            sl = _window(slope, i, j, k).max()
            win = _window(h, i, j, k)
            step = max(win.max() - win.min() - grade[i, j] * 2 * k * res, 0.0)
            step = max(step, _window(jump, i, j, k).max() - grade[i, j] * res)
            rough = np.sqrt(_window(dev2, i, j, k).mean())
            ratio = max(sl / np.deg2rad(p.max_slope_deg), step / p.max_step_m, rough / p.max_roughness_m)
            out[i, j] = np.clip(1 - 0.5 * ratio, 0, 1)
    return out


def test_plane_grade_is_the_least_squares_plane():
    rng = np.random.default_rng(3)
    h = rng.normal(0.0, 0.1, (9, 11)).astype(np.float32)
    np.testing.assert_allclose(np.asarray(plane_grade(h, 2, RES)), _lstsq_grades(h, 2, RES), rtol=1e-4, atol=1e-5)


def test_score_matches_brute_force_on_rough_ground_with_a_rail_and_a_ramp():
    rng = np.random.default_rng(7)
    y, x = np.mgrid[0:14, 0:16] * RES
    h = 0.02 * rng.normal(size=x.shape) + np.where(x > 0.8, np.tan(np.deg2rad(15)) * (x - 0.8), 0.0)
    h[:, 4] += 0.1  # a rail
    h = h.astype(np.float32)
    np.testing.assert_allclose(np.asarray(classical_traversability(h, RES)), _oracle(h.astype(np.float64), RES),
                               atol=2e-5)


def test_a_rail_above_the_step_limit_is_not_drivable_and_a_ramp_is_no_step():
    y, x = np.mgrid[0:20, 0:24] * RES
    rail = np.where(np.abs(x - 1.2) < 0.01, 0.15, 0.0).astype(np.float32)  # one cell wide, 0.15 m
    # on the rail the window is symmetric about it, so its plane is level and the whole 0.15 m is a step (the
    # smoothed-slope detrend took most of it away: 0.29)
    want = 1.0 - 0.5 * 0.15 / ClassicalParams().max_step_m
    assert float(np.asarray(classical_traversability(rail, RES))[10, 12]) == pytest.approx(want, abs=1e-4) and want < 0.5
    ramp = (np.tan(np.deg2rad(20.0)) * x).astype(np.float32)
    # a plane: the step criterion is 0, so the score is the slope's, 1 - 0.5 * 20 / 25
    assert float(np.asarray(classical_traversability(ramp, RES))[10, 12]) == pytest.approx(0.6, abs=1e-3)


@pytest.mark.parametrize("res", [0.05, 0.1, 0.2])
def test_a_kerb_is_a_step_and_a_ramp_at_any_resolution_is_not(res):
    """A kerb tilts the window's plane like a ramp, so the window's max - min less the plane's rise calls it no step;
    the rise between neighbouring cells does: a kerb of the step limit scores 0.5, a taller one less (at most that
    where the smoothed slope across it scores lower). A ramp rises evenly and scores its slope's score, at any cell size."""
    y, x = np.mgrid[0:24, 0:28] * res
    lim = ClassicalParams().max_step_m
    for h in (0.06, 0.08, 0.12):
        kerb = np.where(x > 14 * res, h, 0.0).astype(np.float32)
        got = float(np.asarray(classical_traversability(kerb, res)).min())
        # on 5 cm cells the smoothed slope across the kerb is steeper still (0.06 m: 22 deg) and scores lower
        assert got == pytest.approx(1 - 0.5 * h / lim, abs=1e-4) if res >= 0.1 else got < 1 - 0.5 * h / lim
    ramp = (np.tan(np.deg2rad(20.0)) * (x + y) / np.sqrt(2)).astype(np.float32)  # diagonal: rises in both axes
    assert float(np.asarray(classical_traversability(ramp, res))[12, 14]) == pytest.approx(0.6, abs=2e-3)

"""``m4jax bench energy``'s arithmetic."""

import pytest


def test_sensed_map_miss_splits_exactly():
    """``m4jax bench energy``'s split of a sensed-map miss: its three parts add up to the miss, each the difference
    the docstring names (hand arithmetic)."""
    from m4jax.bench.energy import decompose

    sensed = {"measured_J": 1300.0, "predicted_J": 1000.0}
    truth = {"measured_J": 1150.0, "predicted_J": 1080.0}
    d = decompose(sensed, truth)
    assert (d["exploration_J"], d["model_J"], d["first_plan_J"]) == (150.0, 70.0, 80.0)
    assert d["exploration_J"] + d["model_J"] + d["first_plan_J"] == d["miss_J"] == 300.0
    assert d["replanning_share"] == pytest.approx(0.5)

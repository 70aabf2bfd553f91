"""The shipped scenario files equal the builders; each scenario's start and goal sit on the map."""

import numpy as np
import pytest

from m4jax._paths import data_dir
from m4jax.terrain import SCENARIOS, scenario
from m4jax.terrain.io import load_heightmap


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_file_equals_builder(name):
    t = scenario(name)
    path = data_dir("terrains") / f"{name}.npz"
    height, grid = load_heightmap(path)
    np.testing.assert_array_equal(height, t.height)
    assert grid == t.grid
    with np.load(path, allow_pickle=False) as f:
        np.testing.assert_allclose(f["start"], t.start)
        np.testing.assert_allclose(f["goal"], t.goal)


def test_unknown_scenario_is_named():
    with pytest.raises(KeyError, match="choose from"):
        scenario("moon")

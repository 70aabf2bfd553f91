"""Terrains: the thesis scenarios, a seeded procedural generator, and loaders for user height maps."""

from m4jax.terrain._types import Terrain
from m4jax.terrain.scenarios import SCENARIOS, scenario

__all__ = ["SCENARIOS", "Terrain", "scenario"]

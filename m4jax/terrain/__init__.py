"""Terrains: the thesis scenarios, a seeded procedural generator, and loaders for user height maps."""

from m4jax.terrain._types import Terrain
from m4jax.terrain.generate import generate, generate_batch
from m4jax.terrain.io import load_heightmap, save_heightmap
from m4jax.terrain.scenarios import SCENARIOS, scenario

__all__ = ["SCENARIOS", "Terrain", "generate", "generate_batch", "load_heightmap", "save_heightmap", "scenario"]

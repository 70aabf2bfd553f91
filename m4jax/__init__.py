"""m4jax: energy-optimal drive-and-fly planning for multi-modal robots, as a JAX array pipeline.

Data flows one way:

    sensor clouds -> elevation map -> traversability -> costmap -> plan -> follow -> metrics

Each stage is a pure function over a small pytree. See ``docs/architecture.md``.
"""

from m4jax.grid import GridSpec

__all__ = ["GridSpec"]
__version__ = "0.1.0"

"""Traversability: a score in [0, 1] per cell and ground mode (1 = easy, < threshold = forbidden).

``classical_traversability`` is the geometric fallback (slope, step, roughness); the learned net lives in
``m4jax.traversability.net`` and is used by default where shipped weights exist.
"""

from m4jax.traversability.classical import ClassicalParams, classical_traversability

__all__ = ["ClassicalParams", "classical_traversability"]

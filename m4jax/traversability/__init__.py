"""Traversability: a score in [0, 1] per cell and ground mode (1 = easy, < threshold = forbidden).

``classical_traversability`` is the geometric fallback (slope, step, roughness); the learned net lives in
``m4jax.traversability.net`` and is used by default where shipped weights exist.
"""

from m4jax.traversability.classical import ClassicalParams, classical_traversability

__all__ = ["ClassicalParams", "classical_traversability"]


def default_traversability(height, grid, layers) -> dict:
    """Score each named layer with the shipped net where its weights exist, else with the classical score."""
    import jax.numpy as jnp

    out = {}
    classical = None
    for name in dict.fromkeys(layers):
        model = None
        try:
            from m4jax.traversability import net
        except ImportError:
            net = None
        if net is not None and hasattr(net, "default_model"):
            model = net.default_model(name)
        if model is not None:
            out[name] = jnp.asarray(net.predict(model, height, grid.resolution))
        else:
            if classical is None:
                classical = classical_traversability(height, grid.resolution)
            out[name] = classical
    return out


def traversability_source(layer: str) -> str:
    """Which scorer :func:`default_traversability` uses for ``layer``: the shipped net's file, or classical."""
    try:
        from m4jax.traversability import net
    except ImportError:
        return "classical"
    path = net.weights_path(layer) if hasattr(net, "weights_path") else None
    return f"net ({path.name})" if path is not None and path.is_file() else "classical"

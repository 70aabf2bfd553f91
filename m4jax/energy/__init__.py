"""The robot's energy: the electrical power model (:mod:`m4jax.energy.power`)."""

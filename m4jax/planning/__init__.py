"""Planning: multimodal costmap, exact (mode, heading, cell) value iteration, 3-D pruned paths, drone baseline."""

from m4jax.planning.calibrated import calibrated_modes, energy_model
from m4jax.planning.costmap import DIRS, Graph, build_graph
from m4jax.planning.lattice import Lattice
from m4jax.planning.modes import EnergyModel, Mode, Switch, thesis_modes
from m4jax.planning.plan import Plan, drone_plan, plan
from m4jax.planning.solve import goal_values, solve_value

__all__ = [
    "DIRS", "EnergyModel", "Graph", "Lattice", "Mode", "Plan", "Switch", "build_graph", "calibrated_modes", "drone_plan",
    "energy_model", "goal_values",
    "plan", "solve_value", "thesis_modes",
]

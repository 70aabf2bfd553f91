"""viser web viewer for maps, costs, plans and runs.

    from m4jax.terrain.scenarios import scenario
    from m4jax.viewer import show
    app = show(scenario("step"))          # prints the URL; a notebook cell renders a link
    app.plan.summary()                    # the plan the page shows
    app.stop()

Pure scene builders (testable without a browser) live in :mod:`m4jax.viewer.scene`; file formats in
:mod:`m4jax.viewer.io`; the server in :mod:`m4jax.viewer.app`.
"""

from __future__ import annotations

import os

from m4jax.viewer.io import MapData, PlanData, RunLog, load_map, load_plan, load_run, save_plan, save_run

__all__ = ["MapData", "PlanData", "RunLog", "load_map", "load_plan", "load_run", "save_plan", "save_run", "show"]


def _as_map(terrain, grid, start, goal, variance) -> MapData | None:
    from m4jax.terrain import Terrain

    if terrain is None:
        return None
    if isinstance(terrain, MapData):
        return terrain
    if isinstance(terrain, Terrain):
        return MapData(terrain.height, terrain.grid, start or terrain.start, goal or terrain.goal, variance, terrain.name)
    if isinstance(terrain, (str, os.PathLike)):
        m = load_map(terrain)
        return MapData(m.height, m.grid, start or m.start, goal or m.goal, variance if variance is not None else m.variance, m.name)
    if grid is None:
        raise ValueError("show(height_array, ...) needs grid=GridSpec(...) to place the array in the world")
    return MapData(grid.check_layer(terrain, "height"), grid, start, goal, variance, "map")


def show(terrain=None, *, grid=None, start=None, goal=None, variance=None, plan=None, run=None, energy=None,
         traversability=None, host: str = "127.0.0.1", port: int = 0, block: bool = False, unknown: str = "optimistic"):
    """Open the viewer on a terrain and (optionally) a plan or a run; returns the running
    :class:`~m4jax.viewer.app.ViewerApp`.

    Args:
        terrain: a :class:`~m4jax.terrain.Terrain`, a :class:`MapData`, a height-map file path, or an
            ``(H, W)`` array (then ``grid`` is required).
        start, goal: world ``(x, y)``; default the terrain's.
        variance: ``(H, W)`` elevation variance layer, if any.
        plan: a planner ``Plan`` (or :class:`PlanData`, or a plan-file path) to show instead of planning.
        run: a :class:`RunLog` or run-log path to play back (its map is used if ``terrain`` is None).
        energy: the :class:`~m4jax.planning.modes.EnergyModel` the sliders start from (default thesis).
        traversability: mode-layer name -> ``(H, W)`` scores (default classical).
        host: bind address; keep 127.0.0.1 unless you mean to expose it.
        port: 0 picks a free port.
        block: serve until interrupted (for scripts).
        unknown: unknown-cell policy for a map with unobserved cells (:mod:`m4jax.planning.unknown`).
    """
    from m4jax.viewer.app import ViewerApp

    if isinstance(plan, (str, os.PathLike)):
        plan_map, plan = load_plan(plan)
        terrain = terrain if terrain is not None else plan_map
    if isinstance(run, (str, os.PathLike)):
        run = load_run(run)
    if terrain is None and run is not None:
        terrain = run.map
    m = _as_map(terrain, grid, start, goal, variance)
    app = ViewerApp(m, plan=plan, run=run, energy=energy, traversability=traversability, host=host, port=port,
                    plan_on_start=plan is None and run is None, unknown=unknown)
    print(f"m4jax viewer: {app.url}")
    if block:
        try:
            app.server.sleep_forever()
        except KeyboardInterrupt:
            app.stop()
    return app

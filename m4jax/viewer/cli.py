"""``m4jax view``: open the web viewer on a scenario, a height-map file, a saved plan or a run log."""

from __future__ import annotations

import dataclasses
from pathlib import Path


@dataclasses.dataclass
class ViewConfig:
    """Serve the m4jax viewer (open the printed URL in a browser)."""

    scenario: str | None = None
    """Thesis scenario to show and plan on: hilly, step, enclosure, maze."""
    map: Path | None = None
    """Height-map file (.npz with height + resolution [+ origin, variance, start, goal], .npy/.png need --resolution),
    a GeoTIFF DEM, or a bag holding grid_map_msgs/GridMap (its last message, layer 'elevation')."""
    resolution: float | None = None
    """Metres per cell for a --map that stores none (.npy, .png)."""
    plan: Path | None = None
    """Plan file written by m4jax.viewer.save_plan (map + waypoints + modes)."""
    run: Path | None = None
    """Closed-loop run log (.npz: times, poses, modes [, cloud_points, cloud_frame, height, ...])."""
    host: str = "127.0.0.1"
    """Bind address. The default serves this machine only; pass 0.0.0.0 to expose the viewer on the network."""
    port: int = 8080
    """TCP port (0 = any free port)."""


def build_app(cfg: ViewConfig):
    """The app ``main`` serves, after loading every input: bad options or an unreadable ``--map``/``--plan``/``--run``
    raise :class:`m4jax._exit.CliError` (usage 64, bad data 65, missing file 66) before any server starts. Files
    chosen later in the running page report their errors in the page instead."""
    from m4jax import _exit
    from m4jax.viewer import io
    from m4jax.viewer.app import ViewerApp

    if not 0 <= cfg.port <= 65535:
        raise _exit.CliError(_exit.USAGE, f"--port must be a TCP port in 0..65535 (0 = any free port), got {cfg.port}")
    chosen = [k for k in ("scenario", "map", "plan") if getattr(cfg, k) is not None]
    if len(chosen) > 1:
        raise _exit.CliError(_exit.USAGE, f"pass one of --scenario, --map, --plan (got {', '.join(chosen)})")
    if not chosen and cfg.run is None:
        raise _exit.CliError(_exit.USAGE, "pass --scenario NAME, --map FILE, --plan FILE or --run LOG")
    m = plan = run = None
    if cfg.scenario is not None:
        from m4jax.terrain.scenarios import SCENARIOS, scenario

        if cfg.scenario not in SCENARIOS:
            raise _exit.CliError(_exit.USAGE, f"unknown scenario {cfg.scenario!r}; choose from {', '.join(SCENARIOS)}")
        t = scenario(cfg.scenario)
        m = io.MapData(t.height, t.grid, t.start, t.goal, None, t.name)
    with _exit.data():
        try:
            if cfg.map is not None:
                m = io.load_map(cfg.map, resolution=cfg.resolution)
            elif cfg.plan is not None:
                m, plan = io.load_plan(cfg.plan)
            if cfg.run is not None:
                run = io.load_run(cfg.run)
                if m is None:
                    m = run.map
                if m is None:
                    raise ValueError(f"{cfg.run}: the run log carries no map (height + resolution); add --scenario or --map")
        except (TypeError, OSError) as err:  # e.g. a folder or a device given as the file
            if isinstance(err, FileNotFoundError | PermissionError | IsADirectoryError):
                raise
            raise ValueError(f"could not open the input: {err}") from None
    return ViewerApp(m, plan=plan, run=run, host=cfg.host, port=cfg.port, error=None,
                     plan_on_start=plan is None and run is None)


def main(argv: list[str]) -> int:
    """``m4jax view``; exits non-zero (64/65/66, :mod:`m4jax._exit`) on bad input instead of serving a page."""
    from m4jax import _exit

    def serve(cfg: ViewConfig) -> int:
        app = build_app(cfg)
        print(f"m4jax viewer: {app.url}  (Ctrl-C to stop)")
        try:
            app.server.sleep_forever()
        except KeyboardInterrupt:
            app.stop()
        return 0

    return _exit.run("m4jax view", lambda: serve(_exit.parse(ViewConfig, argv, prog="m4jax view")))

"""``m4jax run``: the closed loop from the command line: a thesis scenario (or all four beside the thesis's table
4.1), a user's height map, or a generated world."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Literal

from m4jax.loop.run import LoopConfig, run
from m4jax.loop.tables import mode_table, summary_table, verdicts
from m4jax.loop.world import WorldConfig
from m4jax.loop.worlds import WorldSpec
from m4jax.planning.calibrated import energy_model
from m4jax.terrain import SCENARIOS, Terrain
from m4jax.terrain.mode_scenarios import MODE_SCENARIOS


@dataclasses.dataclass
class RunArgs:
    """Closed loop in MuJoCo: see, map, plan, morph, drive and fly to a goal, with measured energy."""

    scenario: Literal["hilly", "step", "enclosure", "maze", "sideslope"] = "step"
    """Built-in scenario (ignored with --heightmap or --world)."""
    all: bool = False
    """Run every scenario, M4 and drone, and print the table beside the thesis's table 4.1."""
    heightmap: Path | None = None
    """Your own map, read as ``m4jax plan --heightmap`` reads it: .npz (array 'height' + 'resolution') or .png
    (+ --resolution, --scale); needs --start and --goal."""
    resolution: float | None = None
    """Metres per cell for --heightmap (required for .png)."""
    scale: float | None = None
    """Metres for the brightest pixel of a .png."""
    layer: str = "elevation"
    """--heightmap from a GridMap bag: the layer holding heights."""
    gridmap_topic: str | None = None
    """--heightmap from a bag with several GridMap topics: which one."""
    start: str | None = None
    """Start as X,Y metres (--heightmap)."""
    goal: str | None = None
    """Goal as X,Y metres (--heightmap)."""
    world: int | None = None
    """Seed of a generated world (m4jax.terrain.generate + the tier's structures), start and goal on flattened pads
    with a ground or flight route, all chosen from the seed."""
    size: str = "16,12"
    """Generated world's X,Y extent in metres (--world)."""
    tier: Literal["open", "cluttered", "walled", "enclosed", "steps"] = "cluttered"
    """Generated world's difficulty tier (--world)."""
    robot: Literal["m4", "drone", "both"] = "both"
    """Which robot to run (``--all`` always runs both)."""
    map: Literal["truth", "sensed"] = "sensed"
    """``sensed``: the planner sees only what the cameras mapped; ``truth``: the terrain itself."""
    seed: int = 0
    """Sensor-noise seed."""
    traversability: Literal["net", "classical"] = "classical"
    """Ground score: ``classical`` or ``net`` (the shipped net at the map's resolution; classical where no weights
    exist). docs/loop.md has both measured."""
    unknown: Literal["optimistic", "fly", "fly-high"] = "optimistic"
    """Unknown-cell policy of the sensed map (docs/planning.md): ``optimistic`` drives into unseen space as
    ground, ``fly`` / ``fly-high`` close it to the ground (flight at the nearest / the highest observed height)."""
    replan_s: float = 2.0
    """Fixed replanning period while driving (s of simulated time)."""
    max_time_s: float | None = None
    plan_drive_W: float | None = None
    """Experiment only: drive power the M4's loop planner assumes (W); None: the energy model's, as ``m4jax plan``."""
    wheel_damping: float | None = None
    """Experiment only: wheel-joint viscous damping (N m s/rad) set in memory; None: the MJCF's 0.02."""
    energy: Literal["calibrated", "thesis", "m4_modes"] = "calibrated"
    """Energy model of the plans (:func:`m4jax.planning.calibrated.energy_model`); ``m4_modes`` adds crouch."""
    power: Literal["physical", "thesis"] = "physical"
    """Power model of the energy meter: ``physical`` (DC motors, momentum-theory rotors, avionics; docs/energy.md)
    or ``thesis`` (1 W drive, 60 W fly, 30 W morph, as table 4.1 assumes)."""
    out: Path = Path("runs")
    """Folder for the run logs ``<name>_<robot>_<map>.npz`` (``m4jax view --run FILE`` plays one back)."""
    png: Path | None = None
    """Draw each run (trajectory by mode over the terrain, first and last plan, energy per actuator group over time
    beside the plan's prediction) to this PNG; with several runs, ``<stem>_<name>_<robot>.png`` beside it."""
    json: bool = False
    """Print the summaries as one JSON object instead of tables."""
    quiet: bool = False


def _progress(label: str, quiet: bool):
    def cb(s: dict) -> None:
        if not quiet:
            print(f"  [{label}] t = {s['time_s']:6.1f} s  to goal {s['goal_dist_m']:5.2f} m  "
                  f"measured {s['energy_actuator_J']:7.1f} J  model {s['energy_model_J']:7.1f} J  "
                  f"modes {','.join(s['modes_used'])}  plans {s['plans']}", file=sys.stderr, flush=True)
    return cb


def _xy_pair(text: str, label: str) -> tuple[float, float]:
    from m4jax.planning.cli import _xy

    return _xy(text.replace("x", ","), label)


def _terrains(args: RunArgs, robots) -> list[Terrain | str]:
    """What to run: scenario names, the user's map, or a generated world. A user's task is refused before the loop
    starts, with the planner's message (:mod:`m4jax._exit` codes): a bad file (DATA / NO_INPUT), a start or goal off
    the map, not finite or in a forbidden cell (USAGE), no plan even on the true map (NO_PLAN)."""
    from m4jax import _exit
    from m4jax.loop.run import check_task

    chosen = [k for k, v in (("--heightmap", args.heightmap), ("--world", args.world), ("--all", args.all or None))
              if v is not None]
    if len(chosen) > 1:
        raise _exit.CliError(_exit.USAGE, f"pass at most one of --heightmap, --world, --all (got {', '.join(chosen)})")
    if args.heightmap is not None:
        from m4jax.planning.cli import heightmap_task

        name, height, grid, start, goal, _ = heightmap_task(args.heightmap, args.resolution, args.scale, args.start,
                                                            args.goal, args.layer, args.gridmap_topic)
        for robot in robots:
            with _exit.usage():
                p = check_task(height, grid, start, goal, robot, energy_model(args.energy), args.traversability)
            if not p.reachable:
                raise _exit.CliError(_exit.NO_PLAN, f"{name}: the goal {goal} is unreachable for the {robot} from "
                                                    f"{start} even on the true map")
        with _exit.usage():
            return [Terrain(name, height, grid, start, goal)]
    if args.start is not None or args.goal is not None:
        raise _exit.CliError(_exit.USAGE, "--start and --goal go with --heightmap (scenarios and generated worlds "
                                          "bring their own)")
    if args.world is not None:
        from m4jax.loop.worlds import generated_world

        with _exit.usage():
            return [generated_world(WorldSpec(args.world, _xy_pair(args.size, "size"), args.tier))]
    return list(SCENARIOS if args.all else (args.scenario,))


def _one(terrain: Terrain | str, robot: str, args: RunArgs, png: Path | None) -> dict:
    cfg = LoopConfig(robot=robot, map=args.map, seed=args.seed, replan_s=args.replan_s, max_time_s=args.max_time_s,
                     plan_drive_W=args.plan_drive_W, power=args.power, world=WorldConfig(wheel_damping=args.wheel_damping),
                     traversability=args.traversability, unknown=args.unknown)
    name = terrain if isinstance(terrain, str) else terrain.name
    path = args.out / f"{name}_{robot}_{args.map}.npz"
    if not args.quiet:
        print(f"{name} / {robot} / map {args.map} -> {path}", file=sys.stderr, flush=True)
    s = run(terrain, cfg, energy=energy_model(args.energy), log_path=path,
            progress=_progress(f"{name} {robot}", args.quiet))
    s["log"] = str(path)
    if png is not None:
        from m4jax.loop.figure import draw_run

        draw_run(png, path)
        s["png"] = str(png)
    return s


def main(argv: list[str] | None = None) -> int:
    """``m4jax run``; exit codes as documented in :mod:`m4jax._exit` (2: a robot did not reach its goal)."""
    from m4jax import _exit

    return _exit.run("m4jax run", lambda: _main(_exit.parse(RunArgs, argv, prog="m4jax run")))


def _main(args: RunArgs) -> int:
    from m4jax import _exit

    if args.png is not None:
        _exit.check_output(args.png, "--png")
    _exit.check_output_dir(args.out, "--out")
    robots = ("m4", "drone") if args.all or args.robot == "both" else (args.robot,)
    terrains = _terrains(args, robots)
    many = len(terrains) * len(robots) > 1
    results: dict = {}
    with _exit.usage():
        for t in terrains:
            name = t if isinstance(t, str) else t.name
            if isinstance(t, str) and t not in SCENARIOS + MODE_SCENARIOS:
                raise ValueError(f"unknown scenario {t!r}; choose from {', '.join(SCENARIOS + MODE_SCENARIOS)}")
            results[name] = {}
            for robot in robots:
                png = args.png
                if png is not None and many:
                    png = png.with_name(f"{png.stem}_{name}_{robot}.png")
                results[name][robot] = _one(t, robot, args, png)
    if args.json:
        print(json.dumps(results))
    else:
        print(summary_table(results))
        print()
        print(mode_table(results))
        print()
        for line in verdicts(results):
            print(line)
        print(f"\nmeasured J: electrical energy, power model {args.power!r} (DC motors, momentum-theory rotors, "
              "avionics; docs/energy.md); model J: the planner's energy model on the executed path; plan J: the plan on the true map (the prediction; "
              "energy model: the calibrated one, models/energy_m4.json).")
    ok = all(s["success"] for r in results.values() for s in r.values())
    return _exit.OK if ok else _exit.NO_PLAN


if __name__ == "__main__":
    sys.exit(main())

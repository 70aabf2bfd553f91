"""``m4jax plan`` and ``m4jax scenarios``: thin shells over :func:`m4jax.planning.plan`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Literal

import numpy as np

from m4jax import _exit
from m4jax.grid import GridSpec
from m4jax.planning.calibrated import calibrated_modes
from m4jax.planning.m4_modes import m4_modes
from m4jax.planning.modes import thesis_modes
from m4jax.planning.plan import Plan, drone_plan, plan
from m4jax.planning.unknown import POLICIES, planner_inputs
from m4jax.terrain import SCENARIOS, scenario
from m4jax.traversability import traversability_source

# Thesis table 4.1 (M4 vs drone): energy J, time s, length m. The hilly case has no row.
THESIS_TABLE = {
    "step": {"m4": (994, 21.67, 42), "drone": (1151, 19.18, 20)},
    "enclosure": {"m4": (475, 10.6, 21), "drone": (600, 10.0, 10)},
    "maze": {"m4": (60, 29.37, 30), "drone": (734, 20.22, 21)},
}


@dataclasses.dataclass
class EnergyArgs:
    """Energy model: ``calibrated`` (default; models/energy_m4.json, fitted by ``m4jax calibrate`` to MuJoCo
    rollouts) or ``thesis`` (1 W drive, 60 W fly, 30 W x 5 s morph at 1 m/s). A number given here replaces the
    model's."""

    name: Literal["calibrated", "thesis", "m4_modes"] = "calibrated"
    drive_power_W: float | None = None
    fly_power_W: float | None = None
    speed_mps: float | None = None
    """Drive and fly speed."""
    morph_power_W: float | None = None
    morph_time_s: float | None = None
    climb_efficiency: float | None = None
    """Thesis model only: fraction of m g dz the motors turn into height (default 0.5); 0 makes climbing free."""
    clearance_m: float = 0.5
    robot_radius_m: float = 0.35
    headings: bool = True
    """Calibrated model only: drive over 8 headings with turns in place priced (``--energy.no-headings``: the
    heading-free graph)."""

    def model(self):
        geo = dict(clearance_m=self.clearance_m, robot_radius_m=self.robot_radius_m)
        if self.name == "thesis":
            kw = {k: v for k, v in (("drive_W", self.drive_power_W), ("fly_W", self.fly_power_W),
                                    ("speed_mps", self.speed_mps), ("morph_W", self.morph_power_W),
                                    ("morph_s", self.morph_time_s), ("climb_efficiency", self.climb_efficiency))
                  if v is not None}
            return thesis_modes(**kw, **geo)
        if self.climb_efficiency is not None:
            raise ValueError("--energy.climb-efficiency applies to --energy.name thesis only (the calibrated model "
                             "has measured climb costs)")
        base = calibrated_modes(headings=self.headings, **({} if self.name == "m4_modes" else geo))
        e = m4_modes(base, **geo) if self.name == "m4_modes" else base
        power = {"drive": self.drive_power_W, "fly": self.fly_power_W}
        modes = tuple(dataclasses.replace(
            m, **({"power_W": power[m.name]} if power.get(m.name) is not None else {}),
            **({"speed_mps": self.speed_mps} if self.speed_mps is not None else {})) for m in e.modes)
        switches = tuple(dataclasses.replace(
            s, **({"power_W": self.morph_power_W} if self.morph_power_W is not None else {}),
            **({"time_s": self.morph_time_s} if self.morph_time_s is not None else {})) for s in e.switches)
        return e.replace(modes=modes, switches=switches)


@dataclasses.dataclass
class PlanArgs:
    """Plan an energy-optimal drive-and-fly path and compare it with a drone."""

    scenario: Literal["hilly", "step", "enclosure", "maze", "sideslope"] = "step"
    """Built-in scenario (ignored with --heightmap); ``sideslope`` is for ``--energy.name m4_modes`` (crouch)."""
    heightmap: Path | None = None
    """Your own map: .npz (array 'height' + 'resolution'), .png (+ --resolution, --scale), a GeoTIFF DEM, or a bag
    (rosbag2 folder / .mcap / .db3 / ROS 1 .bag) holding grid_map_msgs/GridMap; an elevation map saved by
    ``m4jax map`` (or any .npz with an 'is_valid' layer) knows only its valid cells (see --unknown)."""
    gridmap_topic: str | None = None
    """GridMap topic of a --heightmap bag (default: its only GridMap topic); the last message is used."""
    layer: str = "elevation"
    """GridMap layer holding heights (unknown cells: NaN, or is_valid < 0.5; treated by --unknown)."""
    resolution: float | None = None
    """Metres per cell for --heightmap (required for .png)."""
    scale: float | None = None
    """Metres for the brightest pixel of a .png."""
    start: str | None = None
    """Start as X,Y metres (default: the scenario's)."""
    goal: str | None = None
    """Goal as X,Y metres (default: the scenario's)."""
    costmap: Literal["energy", "thesis"] = "energy"
    modes: str = ""
    """Comma-separated modes the robot may use, e.g. 'drive' for a ground-only robot (default: every mode of the
    energy model: drive,fly; with --energy.name m4_modes drive,crouch,fly)."""
    traversability: Literal["net", "classical"] = "net"
    """Ground score: ``net`` (the shipped net at the map's resolution where weights exist; else classical) or
    ``classical``."""
    unknown: Literal["optimistic", "fly", "fly-high"] = "optimistic"
    """What unobserved cells of a --heightmap are (docs/planning.md): ``optimistic`` = drivable ground at the nearest
    observed ground's height; ``fly`` = closed to the ground, flown at the nearest observed height; ``fly-high`` =
    closed to the ground, flown at the map's highest observed height."""
    snap_tolerance_m: float = 0.0
    """Snap a start/goal in a forbidden cell to the nearest allowed cell within this distance."""
    energy: EnergyArgs = dataclasses.field(default_factory=EnergyArgs)
    json: bool = False
    """Print one JSON object instead of tables."""
    png: Path | None = None
    """Draw terrain, costmap and paths to this PNG."""
    save: Path | None = None
    """Write the plan file (.npz; m4jax.interop.planfile): map, waypoints, modes, times, frame, and the planner's
    traversability, move/switch costs and value. `m4jax view --plan FILE` opens it."""
    bag: Path | None = None
    """Write a rosbag2 folder (MCAP): nav_msgs/Path + modes, nav_msgs/OccupancyGrid per mode, grid_map_msgs/GridMap."""
    frame_id: str = "map"
    """Frame of the saved plan and bag (a GridMap --heightmap gives its own)."""
    config: Path | None = None
    """YAML file of these options (nested `energy:` section); flags override it."""
    dump_config: bool = False
    """Print the effective configuration as YAML and exit."""


def _xy(text: str, label: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--{label} must be X,Y in metres, e.g. --{label} 2.0,3.5; got {text!r}") from None
    return x, y


def load_task(args: PlanArgs):
    """(name, height, grid, start, goal) from the scenario or the user's height map."""
    if args.heightmap is not None:
        from m4jax.terrain.io import load_heightmap

        height, grid = load_heightmap(args.heightmap, resolution=args.resolution, scale=args.scale)
        if args.start is None or args.goal is None:
            raise ValueError("--heightmap needs --start X,Y and --goal X,Y")
        return args.heightmap.stem, height, grid, _xy(args.start, "start"), _xy(args.goal, "goal")
    t = scenario(args.scenario)
    start = _xy(args.start, "start") if args.start else t.start
    goal = _xy(args.goal, "goal") if args.goal else t.goal
    return t.name, t.height, t.grid, start, goal


def load_user_heightmap(path: Path, resolution: float | None = None, scale: float | None = None,
                        layer: str = "elevation", topic: str | None = None):
    """``(height, grid, known, upper, frame_id)`` of a user's ``--heightmap`` file: a GridMap bag or GeoTIFF DEM
    (:func:`m4jax.interop.sources.load_terrain`: ``known`` from its valid cells, ``frame_id`` the file's frame), else
    a height-map file (:func:`m4jax.terrain.io.load_observed`: ``known`` and ``upper`` where the file has them;
    ``frame_id`` None). A missing or unreadable file is a ``NO_INPUT`` error, bad contents a ``DATA`` error
    (:class:`m4jax._exit.CliError`)."""
    with _exit.data():
        from m4jax.interop.sources import load_terrain
        from m4jax.terrain.io import load_observed

        if not path.exists():
            raise FileNotFoundError(f"height map {path} does not exist")
        src = load_terrain(path, layer=layer, topic=topic)
        if src is not None:
            known = np.ones(src.height.shape, bool) if src.valid is None else np.asarray(src.valid, bool)
            return src.height, src.grid, known, None, src.frame_id
        height, grid, known, upper = load_observed(path, resolution=resolution, scale=scale)
        return height, grid, known, upper, None


def heightmap_task(path: Path, resolution: float | None, scale: float | None, start: str | None,
                   goal: str | None, layer: str = "elevation", topic: str | None = None):
    """``(name, height, grid, start, goal, known)`` of a user's height map and ``X,Y`` start and goal, as
    ``--heightmap`` reads them (:func:`load_user_heightmap`); a missing or malformed start or goal is a ``USAGE``
    error (:class:`m4jax._exit.CliError`)."""
    height, grid, known, _, _ = load_user_heightmap(path, resolution, scale, layer, topic)
    with _exit.usage():
        if start is None or goal is None:
            raise ValueError("--heightmap needs --start X,Y and --goal X,Y")
        return path.stem, height, grid, _xy(start, "start"), _xy(goal, "goal"), known


def run_pair(height, grid: GridSpec, start, goal, energy, costmap="energy", snap=0.0,
             traversability=None) -> tuple[Plan, Plan | None]:
    m4 = plan(height, grid, start, goal, energy=energy, costmap=costmap, snap_tolerance_m=snap,
              traversability=traversability)
    has_fly = any(not m.ground for m in energy.modes)
    drone = drone_plan(height, grid, start, goal, energy=energy) if has_fly else None
    return m4, drone


def _metrics(p: Plan) -> dict:
    s = p.summary()
    return {k: s[k] for k in ("energy_J", "time_s", "length_m", "mode_switches", "modes", "graph_cost_J", "segments")}


def _table(rows, header) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in rows])


def _print_tables(name, m4: Plan, drone: Plan, layers=("drive",), source: str = "net") -> None:
    print(f"scenario {name}: M4 segments")
    rows = [(i, s.mode, f"{s.energy_J:.1f}", f"{s.time_s:.2f}", f"{s.length_m:.2f}", len(s.waypoints))
            for i, s in enumerate(m4.segments)]
    print(_table(rows, ("#", "mode", "energy J", "time s", "length m", "waypoints")))
    for src, dst, e, t, dz in m4.events:
        print(f"  switch {src}->{dst}: {e:.1f} J, {t:.2f} s, vertical {dz:.2f} m")
    print()
    rows = [(lbl, f"{p.energy_J:.1f}", f"{p.time_s:.2f}", f"{p.length_m:.2f}", p.mode_switches, ",".join(sorted({s.mode for s in p.segments})))
            for lbl, p in (("M4", m4), ("drone", drone)) if p is not None]
    print(_table(rows, ("robot", "energy J", "time s", "length m", "switches", "modes")))
    print("\ntraversability: " + ", ".join(f"{k}: {traversability_source(k, source)}" if len(layers) > 1
                                         else traversability_source(k, source) for k in layers))
    print(f"solver: {m4.rounds} rounds, {m4.solve_s * 1e3:.1f} ms (first call includes jit compile)")


def _save(path: Path, height, grid, trav, m4: Plan, start, goal, frame_id: str, valid=None) -> None:
    """Write the plan file (:mod:`m4jax.interop.planfile`) with the planner's arrays as extras."""
    from m4jax.interop import planfile
    from m4jax.interop.path_msg import waypoint_times_s

    per_wp = {"headings_rad": np.asarray(m4.headings)} if getattr(m4, "headings", None) is not None else {}
    seg = np.concatenate([np.full(len(sg.waypoints), i, np.int32) for i, sg in enumerate(m4.segments)]) if m4.segments else None
    planfile.write(path, height=height, grid=grid, start=start, goal=goal, waypoints=m4.waypoints, modes=m4.modes,
                   frame_id=frame_id, segment=seg, times_s=waypoint_times_s(m4) if m4.reachable else None,
                   energy_J=m4.energy_J, time_s=m4.time_s, length_m=m4.length_m, reachable=m4.reachable,
                   per_waypoint=per_wp, valid=valid,
                   extras=dict(traversability=np.asarray(trav), move=np.asarray(m4.graph.move),
                               switch=np.asarray(m4.graph.switch), value=m4.value))


def _path_json(m4: Plan, frame_id: str) -> dict:
    """The plan's waypoints as JSON: frame, (N, 3) world x, y, z, mode and time per waypoint."""
    from m4jax.interop.path_msg import waypoint_times_s

    times = waypoint_times_s(m4) if m4.reachable else np.zeros(0)
    return {"frame_id": frame_id, "waypoints": np.asarray(m4.waypoints, np.float64).tolist(), "modes": list(m4.modes),
            "times_s": times.tolist()}


def _write_bag(path: Path, m4: Plan, height, grid, frame_id: str, valid) -> None:
    from m4jax.interop.export import write_plan_bag
    from m4jax.interop.occupancy import cost_per_m
    from m4jax.planning.costmap import DIRS

    cost = cost_per_m(np.asarray(m4.graph.move), grid.resolution, DIRS)
    lm = np.asarray(m4.graph.layer_mode)  # heading layers: a mode's cost is the least over its layers
    cost = np.stack([cost[lm == i].min(axis=0) for i in range(len(m4.mode_names))])
    write_plan_bag(path, m4, height, grid, {n: cost[i] for i, n in enumerate(m4.mode_names)}, frame_id, valid)


def _check_bag(path: Path, what: str) -> None:
    """Refuse a bag target that is a file or a non-bag folder (``CliError(IO)``) before any work."""
    from m4jax.interop.bag import check_bag_target

    _exit.check_output_dir(path.parent, what)
    try:
        check_bag_target(path)
    except ValueError as err:
        raise _exit.CliError(_exit.IO, f"{what} {err}") from None


def _parse(argv: list[str] | None) -> PlanArgs:
    """PlanArgs from the command line over the ``--config`` file's values."""
    import sys

    from m4jax.interop import config

    argv = list(sys.argv[1:] if argv is None else argv)
    default = PlanArgs()
    path = config.config_path(argv)
    if path is not None:
        try:
            default = config.apply(default, config.load_yaml(path), str(path))
        except FileNotFoundError as err:
            raise _exit.CliError(_exit.NO_INPUT, str(err)) from None
        except ValueError as err:
            raise _exit.CliError(_exit.DATA, str(err)) from None
    return _exit.parse(PlanArgs, argv, prog="m4jax plan", default=default)


def main(argv: list[str] | None = None) -> int:
    """``m4jax plan``; exit codes as documented in :mod:`m4jax._exit` (0 ok, 2 unreachable, 64/65/66/74 errors)."""
    return _exit.run("m4jax plan", lambda: _main(_parse(argv)))


def _main(args: PlanArgs) -> int:
    if args.dump_config:
        from m4jax.interop import config

        print(config.dump(args), end="")
        return _exit.OK
    for out, what in ((args.png, "--png"), (args.save, "--save")):  # refuse a bad output before planning
        if out is not None:
            _exit.check_output(out, what)
    if args.bag is not None:
        _check_bag(args.bag, "--bag")
    known = upper = None
    frame_id = args.frame_id
    if args.heightmap is not None:
        height, grid, known, upper, src_frame = load_user_heightmap(args.heightmap, args.resolution, args.scale,
                                                                    args.layer, args.gridmap_topic)
        if src_frame is not None and args.frame_id == "map":
            frame_id = src_frame
    with _exit.usage():
        if args.heightmap is not None:
            if args.start is None or args.goal is None:
                raise ValueError("--heightmap needs --start X,Y and --goal X,Y")
            name, start, goal = args.heightmap.stem, _xy(args.start, "start"), _xy(args.goal, "goal")
        else:
            name, height, grid, start, goal = load_task(args)
        energy = args.energy.model()
        if args.modes:
            energy = energy.restrict(tuple(m.strip() for m in args.modes.split(",")))
        layers = [m.traversability for m in energy.modes if m.ground]
        if known is None:
            known = np.ones(height.shape, bool)
        height, trav = planner_inputs(args.unknown, height, known, grid, layers, upper_bound=upper,
                                      source=args.traversability)
        m4, drone = run_pair(height, grid, start, goal, energy, args.costmap, args.snap_tolerance_m, trav)
    valid = None if known.all() else known
    if args.json:
        out = {"scenario": name, "reachable": m4.reachable, "m4": _metrics(m4), "path": _path_json(m4, frame_id),
               "drone": _metrics(drone) if drone is not None else None, "start": list(start), "goal": list(goal), "snapped_m": m4.snapped,
               "traversability": traversability_source("drive", args.traversability), "unknown": args.unknown,
               "unknown_cells": int((~known).sum())}
        print(json.dumps(out))
    elif m4.reachable:
        _print_tables(name, m4, drone, tuple(m.traversability for m in energy.modes if m.ground), args.traversability)
        if not known.all():
            print(f"unknown cells: {int((~known).sum())} of {known.size}, policy {args.unknown} "
                  f"({POLICIES[args.unknown]})")
    else:
        print(f"scenario {name}: goal unreachable for M4 from {start} (no path on the ground or in the air)")
    if args.png is not None:
        from m4jax.planning.figure import draw_plan

        draw_plan(args.png, height, grid, m4, drone, title=name)
    if args.save is not None:
        from m4jax.traversability import default_traversability

        drive = trav["drive"] if trav and "drive" in trav else default_traversability(
            height, grid, ["drive"], source=args.traversability)["drive"]
        _save(args.save, height, grid, drive, m4, start, goal, frame_id, valid)
    if args.bag is not None:
        _write_bag(args.bag, m4, height, grid, frame_id, valid)
    return _exit.OK if m4.reachable else _exit.NO_PLAN


@dataclasses.dataclass
class ScenariosArgs:
    """Plan all thesis scenarios and print them beside the thesis's table 4.1."""

    energy: EnergyArgs = dataclasses.field(default_factory=EnergyArgs)
    json: bool = False
    only: tuple[str, ...] = ()
    """Plan just these thesis scenarios (empty: all four)."""
    more_modes: bool = True
    """Also plan the scenarios of modes beyond drive and fly (``sideslope``: crouch) with the ``m4_modes`` model:
    its M4, the same M4 without them, and the drone (JSON key ``more_modes``)."""


WHY = {
    "hilly": "no thesis row; M4 drives round the steep hills since climbing costs m g dz / 0.5 = 118 J per metre",
    "step": "the thesis's own row is inconsistent with its assumptions: 42 m at 1 m/s takes 42 s plus 4 x 5 s of "
            "morphs, not 21.67 s. Ours also charges the work of climbing and the vertical take-off and landing",
    "enclosure": "the thesis's 21 m in 10.6 s is impossible at 1 m/s, and 475 J leaves 175 J after two 150 J morphs "
                 "for 21 m; ours climbs 1.5 m over a 1 m wall (M4 and drone both pay it)",
    "maze": "thesis: 60 J for 30 m is 2 J/m at 1 W and 1 m/s, and the drone's 734 J is 12 s of flight, not 20.22 s. "
            "Our maze is our own rebuild (longer ground route); both plans drive or fly the whole way as in the thesis",
}


def scenarios_main(argv: list[str] | None = None) -> int:
    return _exit.run("m4jax scenarios", lambda: _scenarios(_exit.parse(ScenariosArgs, argv, prog="m4jax scenarios")))


def _scenarios(args: ScenariosArgs) -> int:
    with _exit.usage():
        energy = args.energy.model()
        thesis_model = thesis_modes(clearance_m=args.energy.clearance_m, robot_radius_m=args.energy.robot_radius_m)
        unknown = sorted(set(args.only) - set(SCENARIOS))
        if unknown:
            raise ValueError(f"--only: no scenario {', '.join(unknown)} (the thesis scenarios: {', '.join(SCENARIOS)})")
    names = [n for n in SCENARIOS if not args.only or n in args.only]
    rows, out = [], {}
    for name in names:
        t = scenario(name)
        m4, drone = run_pair(t.height, t.grid, t.start, t.goal, energy)
        tm4, tdrone = run_pair(t.height, t.grid, t.start, t.goal, thesis_model)
        th = THESIS_TABLE.get(name)
        out[name] = {"m4": _metrics(m4), "drone": _metrics(drone), "thesis": th, "why": WHY[name],
                     "thesis_model": {"m4": _metrics(tm4), "drone": _metrics(tdrone)}}
        fmt = lambda v: "-" if v is None else str(v)  # noqa: E731
        rows.append((name, args.energy.name, f"{m4.energy_J:.0f}", f"{drone.energy_J:.0f}",
                     ",".join(sorted({s.mode for s in m4.segments})), f"{tm4.energy_J:.0f}", fmt(th and th["m4"][0]),
                     f"{tdrone.energy_J:.0f}", fmt(th and th["drone"][0]),
                     f"{m4.time_s:.1f}", fmt(th and th["m4"][1]), f"{drone.time_s:.1f}", fmt(th and th["drone"][1]),
                     f"{m4.length_m:.1f}", fmt(th and th["m4"][2]), f"{drone.length_m:.1f}", fmt(th and th["drone"][2]),
                     ",".join(sorted({s.mode for s in tm4.segments}))))
    more = _more_modes(args) if args.more_modes else {}
    if more:
        out["more_modes"] = more
    if args.json:
        print(json.dumps(out))
        return 0
    header = ("scenario", "model", "M4 J", "drone J", "M4 modes", "M4 J (thesis model)", "thesis", "drone J (thesis model)",
              "thesis", "M4 s", "thesis", "drone s", "thesis", "M4 m", "thesis", "drone m", "thesis", "M4 modes (thesis model)")
    print(_table(rows, header))
    print("\nmodel: the energy model of the first columns (--energy.name; calibrated = models/energy_m4.json); "
          "thesis model: thesis_modes() (1 W drive, 60 W fly, 30 W x 5 s morph), beside the thesis's table 4.1. "
          "Times and lengths: the first model's plans.")
    print()
    for name in names:
        print(f"{name}: {WHY[name]}")
    if more:
        rows = [(name, r["modes_model"], lbl, f"{r[k]['energy_J']:.0f}", f"{r[k]['time_s']:.1f}", f"{r[k]['length_m']:.1f}",
                 ",".join(r[k]["modes"]))
                for name, r in more.items() for k, lbl in (("m4", "M4, all modes"), ("m4_drive_fly", "M4, drive+fly"),
                                                          ("drone", "drone"))]
        print("\nmodes beyond drive and fly (energy model m4_modes: models/energy_m4.json + models/energy_modes.json):")
        print(_table(rows, ("scenario", "model", "robot", "energy J", "time s", "length m", "modes")))
        for name, r in more.items():
            print(f"{name}: {r['why']}")
    return 0


def _more_modes(args: ScenariosArgs) -> dict:
    """``{scenario: {"m4", "m4_drive_fly", "drone", "modes_model", "why"}}`` for each scenario of
    :data:`m4jax.terrain.mode_scenarios.MODE_SCENARIOS`, planned with :func:`m4_modes`."""
    from m4jax.terrain.mode_scenarios import BUILDERS, MODE_SCENARIOS

    e = m4_modes(calibrated_modes(), clearance_m=args.energy.clearance_m, robot_radius_m=args.energy.robot_radius_m)
    out = {}
    for name in MODE_SCENARIOS:
        t = scenario(name)
        m4, drone = run_pair(t.height, t.grid, t.start, t.goal, e)
        two = plan(t.height, t.grid, t.start, t.goal, energy=e.restrict(("drive", "fly")))
        out[name] = {"m4": _metrics(m4), "m4_drive_fly": _metrics(two), "drone": _metrics(drone), "modes_model": "m4_modes",
                     "why": BUILDERS[name]().description}
    return out

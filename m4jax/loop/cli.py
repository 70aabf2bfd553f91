"""``m4jax run``: the closed loop from the command line (one scenario, or all four beside the thesis's table 4.1)."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Literal

from m4jax.loop.run import LoopConfig, run
from m4jax.loop.world import WorldConfig
from m4jax.planning.calibrated import energy_model
from m4jax.planning.cli import THESIS_TABLE, _table
from m4jax.terrain import SCENARIOS
from m4jax.terrain.mode_scenarios import MODE_SCENARIOS


@dataclasses.dataclass
class RunArgs:
    """Closed loop in MuJoCo: see, map, plan, morph, drive and fly a scenario to its goal, with measured energy."""

    scenario: Literal["hilly", "step", "enclosure", "maze", "sideslope"] = "step"
    all: bool = False
    """Run every scenario, M4 and drone, and print the table beside the thesis's table 4.1."""
    robot: Literal["m4", "drone", "both"] = "both"
    """Which robot to run (``--all`` always runs both)."""
    map: Literal["truth", "sensed"] = "sensed"
    """``sensed``: the planner sees only what the cameras mapped; ``truth``: the terrain itself."""
    seed: int = 0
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
    """Folder for the run logs ``<scenario>_<robot>_<map>.npz`` (``m4jax view --run FILE`` plays one back)."""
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


def _one(name: str, robot: str, args: RunArgs) -> dict:
    cfg = LoopConfig(robot=robot, map=args.map, seed=args.seed, replan_s=args.replan_s, max_time_s=args.max_time_s,
                     plan_drive_W=args.plan_drive_W, power=args.power, world=WorldConfig(wheel_damping=args.wheel_damping),
                     traversability=args.traversability, unknown=args.unknown)
    path = args.out / f"{name}_{robot}_{args.map}.npz"
    if not args.quiet:
        print(f"{name} / {robot} / map {args.map} -> {path}", file=sys.stderr, flush=True)
    s = run(name, cfg, energy=energy_model(args.energy), log_path=path, progress=_progress(f"{name} {robot}", args.quiet))
    s["log"] = str(path)
    return s


def _fmt(v, nd=0):
    return "-" if v is None else f"{v:.{nd}f}"


def summary_table(results: dict) -> str:
    """Scenario rows: success, actuator and model energy, plan energy, thesis energy, time, distance, morphs."""
    rows = []
    for name, r in results.items():
        th = THESIS_TABLE.get(name)
        for robot in ("m4", "drone"):
            s = r.get(robot)
            if s is None:
                continue
            plan_e = s["planned"]["energy_J"]
            rows.append((
                name, robot, "yes" if s["success"] else "NO", _fmt(s["energy_actuator_J"]), _fmt(s["energy_model_J"]),
                _fmt(plan_e), f"{100 * (plan_e / s['energy_actuator_J'] - 1):+.0f}%" if s["energy_actuator_J"] else "-",
                _fmt(th and th[robot][0]), _fmt(s["time_s"], 1), _fmt(th and th[robot][1], 2),
                _fmt(s["distance_m"], 1), _fmt(th and th[robot][2]), s["morphs"], ",".join(m for m in s["modes_used"]),
            ))
    header = ("scenario", "robot", "goal", "measured J", "model J", "plan J", "plan vs measured", "thesis J", "time s",
              "thesis s", "dist m", "thesis m", "morphs", "modes")
    return _table(rows, header)


def mode_table(results: dict) -> str:
    """Predicted (the plan on the true map) vs measured (the meter) energy per mode, J."""
    rows = []
    for name, r in results.items():
        for robot in ("m4", "drone"):
            s = r.get(robot)
            if s is None:
                continue
            pred, meas = s.get("predicted_by_mode_J", {}), s["energy_actuator_by_mode_J"]
            for mode in sorted(set(pred) | set(meas)):
                p, m = pred.get(mode), meas.get(mode)
                rows.append((name, robot, mode, _fmt(p), _fmt(m),
                             f"{100 * (p / m - 1):+.0f}%" if p is not None and m else "-"))
    return _table(rows, ("scenario", "robot", "mode", "predicted J", "measured J", "predicted vs measured"))


def verdicts(results: dict) -> list[str]:
    out = []
    for name, r in results.items():
        m4, dr = r.get("m4"), r.get("drone")
        if m4 and dr:
            out.append(f"{name}: M4 measured {m4['energy_actuator_J']:.0f} J vs drone {dr['energy_actuator_J']:.0f} J "
                       f"({'M4 lower' if m4['energy_actuator_J'] < dr['energy_actuator_J'] else 'M4 NOT lower'}); "
                       f"model {m4['energy_model_J']:.0f} vs {dr['energy_model_J']:.0f} J; M4 flew: "
                       f"{'fly' in m4['modes_used']}")
    return out


def main(argv: list[str] | None = None) -> int:
    """``m4jax run``; exit codes as documented in :mod:`m4jax._exit` (2: a robot did not reach its goal)."""
    from m4jax import _exit

    return _exit.run("m4jax run", lambda: _main(_exit.parse(RunArgs, argv, prog="m4jax run")))


def _main(args: RunArgs) -> int:
    from m4jax import _exit

    names = SCENARIOS if args.all else (args.scenario,)
    robots = ("m4", "drone") if args.all or args.robot == "both" else (args.robot,)
    results: dict = {}
    with _exit.usage():
        for name in names:
            if name not in SCENARIOS + MODE_SCENARIOS:
                raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS + MODE_SCENARIOS)}")
            results[name] = {robot: _one(name, robot, args) for robot in robots}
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

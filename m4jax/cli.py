"""The ``m4jax`` command: a thin dispatcher to per-stage tyro CLIs, imported lazily so ``--help`` is fast."""

from __future__ import annotations

import importlib
import sys

# name -> ("module:function", one-line help). Each function takes ``argv: list[str]`` and returns an exit code.
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("m4jax.planning.cli:main", "plan an energy-optimal drive-and-fly path (M4 vs drone)"),
    "scenarios": ("m4jax.planning.cli:scenarios_main", "all thesis scenarios beside the thesis's table 4.1"),
    "map": ("m4jax.mapping.cli:main", "build an elevation map from simulated cameras or a bag"),
    "label": ("m4jax.sim.cli:main", "MJX batch rollouts that label traversability per mode"),
    "train": ("m4jax.traversability.train_cli:main", "train the traversability net on MJX labels"),
    "calibrate": ("m4jax.loop.calibrate:main", "fit the calibrated energy model to MuJoCo rollouts (models/energy_m4.json)"),
    "run": ("m4jax.loop.cli:main", "closed loop in MuJoCo: see, map, plan, morph, drive and fly"),
    "view": ("m4jax.viewer.cli:main", "viser web viewer for maps, costs, plans and runs"),
    "export": ("m4jax.interop.cli:main", "write a closed-loop run log as a rosbag2 / MCAP folder"),
    "bench": ("m4jax.bench:main", "benchmarks: planner | mapping | labels | net | energy | loop | all"),
}


def _usage() -> str:
    lines = ["usage: m4jax COMMAND [options]   (m4jax COMMAND --help for each)", "", "commands:"]
    lines += [f"  {name:<10} {desc}" for name, (_, desc) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"m4jax: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 64
    target, _ = COMMANDS[name]
    if "--help" not in rest and "-h" not in rest:
        from m4jax import _compile_cache

        _compile_cache.enable()  # compiled solvers and kernels survive the process (M4JAX_COMPILE_CACHE=0: off)
    module_name, func_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name and module_name.startswith(err.name):
            print(f"m4jax {name}: not available in this version ({err.name} missing)", file=sys.stderr)
            return 69  # EX_UNAVAILABLE
        raise
    try:
        rc = int(getattr(module, func_name)(rest) or 0)
        return 64 if name == "bench" and rc == 2 else rc  # bench's 2 is its usage error (it has no "no plan")
    except SystemExit as err:  # tyro's usage errors exit 2, which means "no plan" here: report them as 64
        if err.code == 2:
            return 64
        raise


if __name__ == "__main__":
    sys.exit(main())

"""``m4jax export``: write a closed-loop run log as a rosbag2 (MCAP) folder for RViz, Foxglove and ``ros2 bag play``.

    m4jax export --run runs/step.npz --out runs/step_bag

Topics: :mod:`m4jax.interop.export` (``/tf`` map -> base_link, the run's clouds, modes, plans and map snapshots).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

from m4jax import _exit


@dataclasses.dataclass
class ExportArgs:
    """Write a run log as a bag."""

    run: Path
    """Closed-loop run log (.npz written by `m4jax run`)."""
    out: Path
    """Bag folder to write (replaced if it is already a bag)."""
    frame_id: str = "map"
    """World frame of the run."""
    child_frame_id: str = "base_link"
    """Frame of the robot's body in /tf."""
    storage: Literal["mcap", "sqlite3"] = "mcap"


def main(argv: list[str] | None = None) -> int:
    """``m4jax export``; exit codes as documented in :mod:`m4jax._exit`."""
    return _exit.run("m4jax export", lambda: _main(_exit.parse(ExportArgs, argv, prog="m4jax export")))


def _main(args: ExportArgs) -> int:
    from m4jax.interop.bag import check_bag_target
    from m4jax.interop.export import write_run_bag

    _exit.check_output_dir(args.out.parent, "--out")
    try:
        check_bag_target(args.out)
    except ValueError as err:
        raise _exit.CliError(_exit.IO, f"--out {err}") from None
    with _exit.data():
        out = write_run_bag(args.run, args.out, args.frame_id, args.child_frame_id, args.storage)
    print(f"m4jax export: wrote {out}")
    return _exit.OK

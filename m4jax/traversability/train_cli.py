"""``m4jax train --data DIR --mode drive``: train the traversability net on MJX labels (tyro CLI)."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """``m4jax train [options]``: train, print the held-out metrics and the exported file; returns the exit code
    as documented in :mod:`m4jax._exit` (73: another run holds ``--out``)."""
    from m4jax import _exit
    from m4jax.traversability.train import TrainConfig

    argv = list(sys.argv[1:] if argv is None else argv)
    desc = "Train the traversability net on MJX label shards; export models/traversability_<mode>.safetensors."
    return _exit.run("m4jax train", lambda: _main(_exit.parse(TrainConfig, argv, prog="m4jax train", description=desc)))


def _main(cfg) -> int:
    from m4jax import _exit
    from m4jax._lock import FolderLocked
    from m4jax.traversability.train import train

    _exit.check_output_dir(cfg.run_dir(), "--out")
    if cfg.data is not None and not Path(cfg.data).exists():
        raise _exit.CliError(_exit.NO_INPUT, f"--data {cfg.data}: no such folder")
    try:
        with _exit.usage():
            result = train(cfg)
    except FolderLocked as err:
        raise _exit.CliError(_exit.BUSY, str(err)) from None
    m = result["metrics"]
    keys = ("step", "val_auc", "val_acc", "val_ece", "val_bce", "classical_min_auc", "classical_mean_auc")
    print(json.dumps({k: m[k] for k in keys if k in m}))
    print(f"wrote {result['export']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

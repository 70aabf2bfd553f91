"""``m4jax train --data DIR --mode drive``: train the traversability net on MJX labels (tyro CLI)."""

from __future__ import annotations

import json
import sys


def main(argv: list[str] | None = None) -> int:
    """``m4jax train [options]``: train, print the held-out metrics and the exported file; returns the exit code."""
    import tyro

    from m4jax.traversability.train import TrainConfig, train

    cfg = tyro.cli(TrainConfig, args=list(sys.argv[1:] if argv is None else argv), prog="m4jax train",
                   description="Train the traversability net on MJX label shards; export models/traversability_<mode>.safetensors.")
    try:
        result = train(cfg)
    except (ValueError, FileNotFoundError) as err:
        print(f"m4jax train: {err}", file=sys.stderr)
        return 2
    m = result["metrics"]
    keys = ("step", "val_auc", "val_acc", "val_ece", "val_bce", "classical_min_auc", "classical_mean_auc")
    print(json.dumps({k: m[k] for k in keys if k in m}))
    print(f"wrote {result['export']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

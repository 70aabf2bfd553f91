"""Train the traversability net: ``python train/train.py --data DIR --mode drive`` (same as ``m4jax train``)."""

import sys

from m4jax.traversability.train_cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

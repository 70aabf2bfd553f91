"""One-off: add ``tensors_sha256`` to the metadata of weights files that lack it (``models/*.safetensors``).

    python tools/checksum_weights.py                 # every models/*.safetensors
    python tools/checksum_weights.py FILE [FILE...]

The tensors are written back bit-identical (checked by re-reading them) and every other metadata string is kept
as it was; the file is replaced atomically. Files that already carry a matching checksum are left alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's m4jax


def add_checksum(path: Path) -> str:
    import json

    from safetensors import safe_open
    from safetensors.numpy import save_file

    from m4jax._atomic import atomic_path
    from m4jax.traversability.weights import CHECKSUM_KEY, load_weights, tensors_sha256

    with safe_open(str(path), framework="numpy") as f:
        header = dict(f.metadata() or {})
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    digest = tensors_sha256(tensors)
    if header.get(CHECKSUM_KEY) == json.dumps(digest):
        return "already has it"
    header[CHECKSUM_KEY] = json.dumps(digest)
    with atomic_path(path, mode=0o666) as tmp:
        save_file(tensors, str(tmp), metadata=header)
    with safe_open(str(path), framework="numpy") as f:
        again = {k: f.get_tensor(k) for k in f.keys()}
    assert again.keys() == tensors.keys() and all(
        again[k].dtype == tensors[k].dtype and np.array_equal(again[k].view(np.uint8), tensors[k].view(np.uint8))
        for k in tensors), f"{path}: tensors changed on rewrite"
    load_weights(path)  # verifies the checksum
    return f"added {digest[:16]}..."


def main(argv=None) -> int:
    files = [Path(a) for a in (sys.argv[1:] if argv is None else argv)]
    files = files or sorted((Path(__file__).resolve().parents[1] / "models").glob("*.safetensors"))
    for p in files:
        print(f"{p}: {add_checksum(p)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

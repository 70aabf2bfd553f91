"""Add ``tensors_sha256`` to the metadata of weights files that lack it (``models/*.safetensors``), and, with
``--ground-physics-from REV``, the ``ground_physics_sha256`` of the robot the labels were made with.

    python tools/checksum_weights.py                 # every models/*.safetensors
    python tools/checksum_weights.py FILE [FILE...]
    python tools/checksum_weights.py --ground-physics-from 05aca03 models/traversability_drive.safetensors

``REV`` is the git revision whose ``models/m4.xml`` labelled the net; the stamp is refused unless that MJCF's
ground physics (:func:`m4jax.robot.ground_physics_sha256`) equals today's, since the stamp claims the net describes
today's robot.

The tensors are written back bit-identical (checked by re-reading them) and every other metadata string is kept
as it was; the file is replaced atomically. Files that already carry a matching checksum are left alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's m4jax


def add_checksum(path: Path, extra: dict | None = None) -> str:
    import json

    from safetensors import safe_open
    from safetensors.numpy import save_file

    from m4jax._atomic import atomic_path
    from m4jax.traversability.weights import CHECKSUM_KEY, load_weights, tensors_sha256

    with safe_open(str(path), framework="numpy") as f:
        header = dict(f.metadata() or {})
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    digest = tensors_sha256(tensors)
    want = {CHECKSUM_KEY: json.dumps(digest), **{k: json.dumps(v) for k, v in (extra or {}).items()}}
    if all(header.get(k) == v for k, v in want.items()):
        return "already has it"
    header.update(want)
    with atomic_path(path, mode=0o666) as tmp:
        save_file(tensors, str(tmp), metadata=header)
    with safe_open(str(path), framework="numpy") as f:
        again = {k: f.get_tensor(k) for k in f.keys()}
    assert again.keys() == tensors.keys() and all(
        again[k].dtype == tensors[k].dtype and np.array_equal(again[k].view(np.uint8), tensors[k].view(np.uint8))
        for k in tensors), f"{path}: tensors changed on rewrite"
    load_weights(path)  # verifies the checksum
    return f"added {digest[:16]}..." + "".join(f", {k}" for k in extra or {})


def ground_physics_at(rev: str) -> str:
    """:func:`m4jax.robot.ground_physics_sha256` of ``models/m4.xml`` at git revision ``rev``."""
    import subprocess

    import mujoco

    from m4jax.robot import ground_physics_sha256

    root = Path(__file__).resolve().parents[1]
    xml = subprocess.run(["git", "-C", str(root), "show", f"{rev}:models/m4.xml"], check=True, capture_output=True,
                         text=True).stdout
    return ground_physics_sha256(mujoco.MjModel.from_xml_string(xml))


def main(argv=None) -> int:
    import argparse

    from m4jax.robot import ground_physics_sha256

    ap = argparse.ArgumentParser(prog="tools/checksum_weights.py")
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--ground-physics-from", metavar="REV", help="stamp the ground physics of models/m4.xml at REV")
    a = ap.parse_args(sys.argv[1:] if argv is None else argv)
    extra = None
    if a.ground_physics_from:
        then, now = ground_physics_at(a.ground_physics_from), ground_physics_sha256()
        if then != now:
            print(f"models/m4.xml at {a.ground_physics_from} drives differently from today's ({then[:12]} vs {now[:12]}): "
                  "relabel and retrain instead", file=sys.stderr)
            return 65
        extra = {"ground_physics_sha256": now}
    files = a.files or sorted((Path(__file__).resolve().parents[1] / "models").glob("*.safetensors"))
    for p in files:
        print(f"{p}: {add_checksum(p, extra)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

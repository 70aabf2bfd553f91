"""``m4jax label``: MJX batch rollouts that label traversability for one locomotion mode.

    m4jax label --mode drive --n 100000 --out data/labels_drive            # all local devices
    m4jax label --mode drive --n 100000 --out data/labels_drive --resume   # continue a stopped run
    m4jax label --backend mujoco --n 2000 --out /tmp/l                     # C MuJoCo on the CPU
    m4jax label --fill-patches --out data/labels_drive                     # rebuild patches of a --no-patches run
    m4jax label --mode crouch --tilt-max-deg 40 --out data/labels_crouch_slopes   # terrains tilted 0-40 deg
"""

from __future__ import annotations

import dataclasses
from typing import Literal


@dataclasses.dataclass
class Config:
    out: str
    """Dataset folder (manifest.json + shard_XXXXX.npz)."""
    mode: str = "drive"
    """Ground mode: drive | crouch."""
    n: int = 100_000
    """Number of labels (one rollout each)."""
    seed: int = 0
    """Dataset seed: fixes terrains, poses and therefore every label."""
    resume: bool = False
    """Continue the run in --out (same settings), skipping finished shards."""
    backend: Literal["mjx", "mujoco"] = "mjx"
    """mjx: batched on all local devices; mujoco: C MuJoCo on the host (fast on a CPU-only box)."""
    per_device_batch: int = 1024
    """Rollouts per device per chunk (GPU: 8192-32768; CPU: 16-64). Part of the dataset's identity."""
    shard_size: int = 8192
    """Labels per shard file."""
    labels_per_terrain: int = 64
    """Start poses per generated 12.8 m terrain."""
    tilt_max_deg: float = 0.0
    """Tilt every generated terrain by a plane of slope uniform in [0, this] degrees (0: no tilt, the generator's
    default mix); long slopes and side slopes are what separate the drive and crouch postures."""
    patches: bool = True
    """Store the (N, P, P) float32 patches (--no-patches for compact shards; --fill-patches adds them later)."""
    fill_patches: bool = False
    """Only rebuild missing patches of an existing dataset in --out, then exit."""
    iterations: int = 4
    """Constraint solver iterations (4 is the fewest that stays stable for this model; see docs/sim.md)."""
    ls_iterations: int = 4
    """Line-search iterations."""
    quiet: bool = False
    """No progress bar."""


def main(argv: list[str]) -> int:
    """``m4jax label``; exit codes as documented in :mod:`m4jax._exit` (73: another run holds ``--out``)."""
    from m4jax import _exit

    return _exit.run("m4jax label", lambda: _main(_exit.parse(Config, argv, description=__doc__)))


def _main(c: Config) -> int:
    from m4jax import _exit
    from m4jax._lock import FolderLocked
    from m4jax.sim.dataset import DatasetConfig, fill_patches, write_dataset
    from m4jax.sim.labels import LabelConfig
    from m4jax.sim.model import ModelConfig

    _exit.check_output_dir(c.out, "--out")
    try:
        if c.fill_patches:
            with _exit.data():
                man = fill_patches(c.out)
            print(f"patches rebuilt in {c.out}: {sum(s['n'] for s in man['shards'])} labels")
            return 0
        with _exit.usage():
            lcfg = LabelConfig(mode=c.mode, model=ModelConfig(iterations=c.iterations, ls_iterations=c.ls_iterations))
            if not 0.0 <= c.tilt_max_deg < 90.0:
                raise ValueError(f"--tilt-max-deg must lie in [0, 90), got {c.tilt_max_deg}")
            gen = {"tilt_deg": (0.0, c.tilt_max_deg)} if c.tilt_max_deg > 0 else {}
            dcfg = DatasetConfig(shard_size=c.shard_size, labels_per_terrain=c.labels_per_terrain, generator=gen)
            for name in ("n", "per_device_batch"):
                if getattr(c, name) < 1:
                    raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(c, name)}")
    except FolderLocked as err:
        raise _exit.CliError(_exit.BUSY, str(err)) from None

    bar = None
    if not c.quiet:
        from tqdm import tqdm

        bar = tqdm(total=c.n, unit="label", dynamic_ncols=True)

    def progress(k: int, stats: dict) -> None:
        if bar is not None:
            bar.update(k)
            bar.set_postfix(labels_s=f"{stats['labels'] / max(stats['seconds'], 1e-9):.0f}")

    try:
        with _exit.usage():  # settings that contradict the run already in --out, an existing dataset
            try:
                man = write_dataset(c.out, c.n, lcfg, dcfg, c.seed, backend=c.backend,
                                    per_device_batch=c.per_device_batch, resume=c.resume, patches=c.patches,
                                    progress=progress)
            except FileExistsError as err:
                raise ValueError(str(err)) from None
    except FolderLocked as err:
        raise _exit.CliError(_exit.BUSY, str(err)) from None
    finally:
        if bar is not None:
            bar.close()
    st = man.pop("_stats")
    import numpy as np

    from m4jax.sim.dataset import read_dataset

    _, arrays = read_dataset(c.out)
    rate = st["labels"] / max(st["seconds"], 1e-9)
    print(
        f"{c.out}: {len(arrays['label'])} labels (mode {c.mode}), positive rate {arrays['label'].mean():.3f}; "
        f"this run {st['labels']} labels in {st['seconds']:.1f} s = {rate:,.0f} labels/s, "
        f"{st['env_steps'] / max(st['seconds'], 1e-9):,.0f} env-steps/s; "
        f"median advance {np.median(arrays['advance_m']):.3f} m, mean energy {arrays['energy_J'].mean():.2f} J"
    )
    return 0

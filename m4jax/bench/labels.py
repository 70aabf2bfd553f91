"""``m4jax bench labels``: env-steps/s and labels/s of the MJX label rollouts (and C MuJoCo on the CPU).

Times full label rollouts (``Labeler.from_crops`` on generated-terrain crops, compile excluded) for a few
per-device batch sizes and solver settings, on 1 device and, with ``--devices all``, on all local devices
(scaling efficiency = rate(all) / (n_devices * rate(1))). Writes ``labels-cpu`` or ``labels-gpu`` in
BENCHMARKS.md with the anchors: MuJoCo Playground ~1-3 M env-steps/s on an H100 for legged robots; a naive
MJX rover (default solver) 55 k env-steps/s at batch 8192 (docs/anchors.md).
"""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np

PLAYGROUND_STEPS_S = 1.0e6  # lower end of ~1-3 M env-steps/s
NAIVE_STEPS_S = 55e3  # naive MJX rover at batch 8192, H100


@dataclasses.dataclass
class Config:
    """Options of ``m4jax bench labels``."""

    devices: str = "1"
    """``all`` = also run sharded over every local device; an integer = that many devices."""
    batches: tuple[int, ...] = ()
    """Per-device batch sizes (default: 16 on CPU, 8192 16384 32768 on GPU)."""
    naive: bool = True
    """Also time the MuJoCo default solver (iterations 100, ls 50) at the first batch size."""
    steps: int = 0
    """Env steps per timed rollout (0 = the label recipe's own, settle + window)."""
    repeat: int = 2
    """Timed repetitions (median)."""
    c_mujoco: bool = True
    """On the CPU, also time the C MuJoCo reference of the same recipe."""
    json_out: str = ""
    """Also write the raw rows to this JSON file."""
    write: bool = True
    """Write the section into BENCHMARKS.md."""


def _crops(cfg, n: int, seed: int = 0) -> np.ndarray:
    from m4jax.sim.dataset import DatasetConfig, host_crops, make_terrains, shard_plan

    dcfg = DatasetConfig(shard_size=max(64, -(-n // 64) * 64), labels_per_terrain=64)
    seeds, tidx, x, y, yaw = shard_plan(seed, 0, cfg, dcfg, n)
    return host_crops(make_terrains(seeds, cfg, dcfg), tidx, x, y, yaw, cfg).astype(np.float32)


def _label_cfg(steps: int, **model):
    from m4jax.sim.labels import LabelConfig
    from m4jax.sim.model import ModelConfig

    cfg = LabelConfig(model=ModelConfig(**model))
    if steps:
        settle = min(cfg.settle_s, 0.5 * steps * cfg.dt)
        cfg = dataclasses.replace(cfg, settle_s=settle, window_s=steps * cfg.dt - settle, stuck_s=min(cfg.stuck_s, steps * cfg.dt - settle))
    return cfg


def _time_mjx(cfg, devices, per_device_batch: int, crops: np.ndarray, repeat: int) -> dict:
    import jax

    from m4jax.sim.rollout import Labeler

    lab = Labeler(cfg, devices, per_device_batch)
    x = np.resize(crops, (lab.chunk,) + crops.shape[1:])
    t0 = time.perf_counter()
    lab.from_crops(x)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = lab.from_crops(x)
        jax.block_until_ready(res.advance_m)
        times.append(time.perf_counter() - t0)
    t = float(np.median(times))
    return {
        "engine": "MJX", "devices": len(lab.devices), "batch": lab.chunk,
        "iterations": cfg.model.iterations, "ls_iterations": cfg.model.ls_iterations,
        "steps": cfg.n_steps, "seconds": t, "compile_s": compile_s,
        "env_steps_s": lab.chunk * cfg.n_steps / t, "labels_s": lab.chunk / t,
        "positive_rate": float(res.label.mean()),
    }


def _time_c(cfg, crops: np.ndarray) -> dict:
    from m4jax.sim.rollout import reference_labels

    t0 = time.perf_counter()
    res = reference_labels(cfg, crops)
    t = time.perf_counter() - t0
    return {
        "engine": "C MuJoCo (1 thread, Python loop)", "devices": 1, "batch": len(crops),
        "iterations": cfg.model.iterations, "ls_iterations": cfg.model.ls_iterations,
        "steps": cfg.n_steps, "seconds": t, "compile_s": 0.0,
        "env_steps_s": len(crops) * cfg.n_steps / t, "labels_s": len(crops) / t,
        "positive_rate": float(res.label.mean()),
    }


def _emit(c: Config, rows: list[dict]) -> None:
    print(rows[-1], flush=True)
    if c.json_out:  # after every row, so a run cut short keeps what it measured
        with open(c.json_out, "w") as f:
            json.dump(rows, f, indent=1)


def run(c: Config) -> list[dict]:
    """Time the label rollouts of ``c``: one row dict per engine, device count and batch size."""
    import jax

    gpu = jax.default_backend() != "cpu"
    batches = c.batches or ((8192, 16384, 32768) if gpu else (16,))
    all_dev = jax.local_devices()
    ndev = len(all_dev) if c.devices == "all" else int(c.devices)
    if not 1 <= ndev <= len(all_dev):
        raise ValueError(f"--devices {c.devices!r}: this machine has {len(all_dev)} local device(s)")
    cfg = _label_cfg(c.steps)
    crops = _crops(cfg, min(max(batches) * ndev, 4096))
    rows = []
    if c.naive:
        naive = _label_cfg(c.steps or 30, iterations=100, ls_iterations=50)
        rows.append(_time_mjx(naive, all_dev[:1], batches[0], crops, 1) | {"note": "MuJoCo default solver"})
        _emit(c, rows)
    for b in batches:
        rows.append(_time_mjx(cfg, all_dev[:1], b, crops, c.repeat) | {"note": "label config"})
        _emit(c, rows)
        if ndev > 1:
            r = _time_mjx(cfg, all_dev[:ndev], b, crops, c.repeat)
            r["scaling_eff"] = r["env_steps_s"] / (ndev * rows[-1]["env_steps_s"])
            rows.append(r | {"note": f"sharded over {ndev} devices"})
            _emit(c, rows)
    if not gpu and c.c_mujoco:
        rows.append(_time_c(cfg, crops[:64]) | {"note": "same recipe, CPU reference"})
        _emit(c, rows)
    return rows


def table(rows: list[dict]) -> str:
    """The markdown section (machine line, description, table) for the rows of :func:`run`."""
    from m4jax.bench._report import machine, markdown_table

    out = [
        f"Machine: {machine()}",
        "",
        "Label rollouts of models/m4.xml (4 sphere wheels + 2 belly spheres on a 48x48 height field at 0.05 m, "
        "a different generated-terrain crop per env, timestep 0.01 s). Env-steps/s = batch x steps / wall time "
        "(compile excluded); labels/s = one label per rollout. Anchors: MuJoCo Playground ~1-3 M env-steps/s "
        "(H100, legged robots), naive MJX rover 55 k env-steps/s (H100, batch 8192).",
        "",
    ]
    hdr = ["engine", "devices", "batch", "solver it/ls", "steps", "env-steps/s", "labels/s", "compile s",
           "vs Playground 1M", "vs naive 55k", "scaling eff.", "note"]
    body = []
    for r in rows:
        body.append([
            r["engine"], r["devices"], r["batch"], f"{r['iterations']}/{r['ls_iterations']}", r["steps"],
            f"{r['env_steps_s']:,.0f}", f"{r['labels_s']:,.1f}", f"{r['compile_s']:.1f}",
            f"{r['env_steps_s'] / PLAYGROUND_STEPS_S:.3f}x", f"{r['env_steps_s'] / NAIVE_STEPS_S:.2f}x",
            f"{r['scaling_eff']:.2f}" if "scaling_eff" in r else "", r.get("note", ""),
        ])
    out.append(markdown_table(hdr, body))
    return "\n".join(out)


def main(argv: list[str]) -> int:
    """``m4jax bench labels [options]``: run, print, and (``--write``) rewrite the section; returns 0."""
    import jax
    import tyro

    c = tyro.cli(Config, args=argv)
    rows = run(c)
    md = table(rows)
    print(md)
    if c.write:
        from m4jax.bench._report import write_section

        write_section("labels-gpu" if jax.default_backend() != "cpu" else "labels-cpu", md)
    return 0

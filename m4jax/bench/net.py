"""``m4jax bench net``: traversability-net inference time on 200^2, 1000^2 and 2000^2 maps.

Times :func:`m4jax.traversability.predict.predict` (NumPy in, device array out: validation, transfer and the
jitted net) and the jitted core alone on a device-resident map, for the orientation-free map (4 axis
headings) and the +x heading, for the shipped net and both architectures. Writes section ``net-cpu`` or
``net-gpu`` of BENCHMARKS.md, by the JAX backend it runs on.

Anchor: elevation_mapping_cupy's whole ``input_pointcloud`` update *including* its traversability net at
200^2 cells took 1.64 ms on an H100 (docs/anchors.md); its net alone is a part of that.
"""

from __future__ import annotations

import dataclasses
import functools
import sys

import numpy as np

ANCHOR_MS_200 = 1.64
"""elevation_mapping_cupy full update with traversability, 200^2 cells, H100 (docs/anchors.md)."""


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Benchmark the traversability net."""

    sizes: tuple[int, ...] = (200, 1000, 2000)
    """Map sides in cells."""
    repeat: int = 5
    write: bool = True
    """Rewrite this machine's section of BENCHMARKS.md."""
    out: str = "BENCHMARKS.md"


def _run_api(net, h, res):
    from m4jax.traversability.predict import predict

    return predict(net, h, res).block_until_ready()


def _run_free(params, config, hj, vj, dilations, fused):
    import jax.numpy as jnp

    from m4jax.traversability.predict import _predict

    return _predict(params, config, hj, vj, dilations, fused, jnp.float32(0), hj.shape, fill=False).block_until_ready()


def _terrain(n: int, res: float) -> np.ndarray:
    rng = np.random.default_rng(n)
    x = np.linspace(0, n * res, n)
    h = 0.3 * np.sin(x[None, :] / 1.7) * np.cos(x[:, None] / 2.3) + 0.02 * rng.normal(size=(n, n))
    h[:, n // 2 :] += 0.15
    return h.astype(np.float32)


def run(cfg: BenchConfig = BenchConfig()) -> str:
    """Time the net on ``cfg.sizes`` square maps; returns the markdown section (written too, with ``cfg.write``)."""
    import jax
    import jax.numpy as jnp

    from m4jax.bench._report import machine, markdown_table, time_fn, write_section
    from m4jax.traversability.config import NetConfig, init_params
    from m4jax.traversability.weights import TraversabilityNet, default_model

    nets = []
    for variant in ("", "deep"):
        model = default_model("drive", variant)
        if model is not None:
            c = model.config
            width = f"{c.channels} ch" if c.arch == "shallow" else f"{c.channels}/{c.hidden} ch"
            nets.append((f"shipped drive{' ' + variant if variant else ''} ({c.arch}, {width})", model))
    have = {m.config.arch for _, m in nets}
    for arch in ("shallow", "deep"):
        if arch not in have:
            cfg_n = NetConfig(arch=arch, channels=4 if arch == "shallow" else 8)
            init = {k: np.asarray(v) for k, v in init_params(cfg_n).items()}
            nets.append((f"{arch} (untrained weights, same cost)", TraversabilityNet(cfg_n, init)))
    gpu = jax.default_backend() != "cpu"
    rows = []
    for name, net in nets:
        params = {k: jnp.asarray(v) for k, v in net.params.items()}
        res = net.config.resolution_m
        for n in cfg.sizes:
            h = _terrain(n, res)
            hj, vj = jnp.asarray(h), jnp.ones(h.shape, bool)
            t_api = time_fn(functools.partial(_run_api, net, h, res), repeat=cfg.repeat)
            t_free = time_fn(functools.partial(_run_free, params, net.config, hj, vj, (0, 2, 4, 6), True),
                             repeat=cfg.repeat)
            t_fwd = time_fn(functools.partial(_run_free, params, net.config, hj, vj, (0,), False), repeat=cfg.repeat)
            mcells = n * n / 1e6
            note = f"{t_free * 1e3 / ANCHOR_MS_200:.2f}x anchor" if n == 200 else f"{mcells / t_free:.1f} Mcell/s free"
            rows.append([name, f"{n}^2", f"{t_api * 1e3:.2f}", f"{t_free * 1e3:.2f}", f"{t_fwd * 1e3:.2f}", note])
    table = markdown_table(
        ["net", "map", "predict() ms", "core free ms", "core +x ms", "vs anchor / rate"], rows)
    body = (
        f"### Traversability net inference ({'GPU' if gpu else 'CPU'})\n\n{machine()}\n\n{table}\n\n"
        f"predict(): NumPy (H, W) in, checks + transfer + jitted net, orientation-free (min over 4 headings). "
        f"core: the jitted function on a device-resident map; free = 4 headings fused, +x = one heading. "
        f"Anchor: elevation_mapping_cupy's whole map update *with* its traversability net, 200^2, H100: "
        f"{ANCHOR_MS_200} ms (ratio = ours / anchor; < 1 is faster).\n"
    )
    if cfg.write:
        write_section("net-gpu" if gpu else "net-cpu", body, cfg.out)
    return body


def main(argv: list[str] | None = None) -> int:
    """``m4jax bench net [options]``: run and print; returns 0."""
    import tyro

    cfg = tyro.cli(BenchConfig, args=list(sys.argv[1:] if argv is None else argv), prog="m4jax bench net")
    print(run(cfg))
    return 0

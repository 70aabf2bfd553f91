"""Shared helpers for benchmarks: timing, machine description, tables (:func:`m4jax._table.markdown_table`), and
writing one section of BENCHMARKS.md."""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

from m4jax._atomic import write_text
from m4jax._table import markdown_table

__all__ = ["HEADER", "machine", "markdown_table", "parse_config", "time_fn", "write_section"]

HEADER = "# m4jax benchmarks\n\nWritten by `m4jax bench ...`; each section is rewritten by its own benchmark.\n"


def machine() -> str:
    """One line naming the machine, the JAX backend and device, and versions."""
    import jax

    dev = jax.devices()[0]
    return (
        f"{platform.node() or 'host'}: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
        f"JAX {jax.__version__} on {dev.platform} ({getattr(dev, 'device_kind', dev.platform)}) x{jax.device_count()}; "
        f"{time.strftime('%Y-%m-%d')}"
    )


def time_fn(fn: Callable[[], object], repeat: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds; ``fn`` must block until its result is ready."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2]


def write_section(key: str, body: str, path: str | Path = "BENCHMARKS.md") -> Path:
    """Replace (or append) the section between ``<!-- bench:key -->`` markers, atomically.

    ``key`` may carry a machine suffix (e.g. ``planner-cpu``, ``planner-gpu``) so CPU and GPU tables coexist.
    """
    path = Path(path)
    text = path.read_text() if path.exists() else HEADER
    start, end = f"<!-- bench:{key} -->", f"<!-- /bench:{key} -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        pre, rest = text.split(start, 1)
        _, post = rest.split(end, 1)
        text = pre + block + post
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    write_text(path, text)
    return path


def parse_config(cls, argv: list[str], prog: str):
    """A benchmark's options dataclass from ``argv``: tyro where installed, else (a minimal image) a plain
    argparse over the same fields (bools as ``--x/--no-x``, tuples as lists)."""
    try:
        import tyro
    except ImportError:
        ap = argparse.ArgumentParser(prog=prog, description=cls.__doc__)
        for f in dataclasses.fields(cls):
            flag = "--" + f.name.replace("_", "-")
            if f.type in ("bool", bool):
                ap.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default)
            elif str(f.type).startswith("tuple"):
                conv = int if "int" in str(f.type) else str
                ap.add_argument(flag, nargs="*", type=conv, default=f.default)
            else:
                conv = float if "float" in str(f.type) else int if f.type in ("int", int) else str
                ap.add_argument(flag, type=conv, default=f.default)
        ns = ap.parse_args(argv)
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in vars(ns).items()})
    return tyro.cli(cls, args=argv, prog=prog)

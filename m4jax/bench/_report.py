"""Shared helpers for benchmarks: timing, machine description, and writing one section of BENCHMARKS.md."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path
from typing import Callable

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


def markdown_table(header: list[str], rows: list[list[object]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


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
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path

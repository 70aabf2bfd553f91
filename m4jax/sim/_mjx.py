"""The MJX import, checked once: mujoco and mujoco-mjx from one release, jax and jaxlib in the tested range.

MuJoCo ships ``mujoco`` and ``mujoco-mjx`` in lockstep, and MJX reads fields of the C model that other
releases add or drop (``mjx.put_model`` of mujoco-mjx 3.17.0 on mujoco 4.1.0 fails deep inside with
``AttributeError: ... 'geom_solmix'``). Importing this module checks the installed versions and raises an
:class:`ImportError` that names them and the fix, instead of that traceback. ``M4JAX_SKIP_VERSION_CHECK=1``
skips the check (for trying a newer release on purpose).

MJX also tries to import the optional NVIDIA warp backend and prints a line to stdout when it is absent;
the import here keeps that line off the terminal (the JAX backend, the one m4jax uses, needs no warp).
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from importlib import metadata

JAX_TESTED = ((0, 10), (0, 12))
"""jax / jaxlib releases the project is tested with: ``[low, high)`` as (major, minor)."""

FIX = "pip install -c constraints.txt -e .  (in the m4jax checkout), or pip install 'mujoco=={v}' 'mujoco-mjx=={v}'"


def _release(version: str) -> tuple[int, ...]:
    """``"3.17.0"`` -> ``(3, 17, 0)``; pre-release and local tags are dropped (``"3.3.7.dev0"`` -> ``(3, 3, 7)``)."""
    out = []
    for part in version.split("+")[0].split("."):
        digits = ""
        for ch in part:
            if not ch.isdigit():
                break
            digits += ch
        if not digits:
            break
        out.append(int(digits))
        if digits != part:
            break
    return tuple(out)


def version_problem(mujoco: str | None, mjx: str | None, jax: str | None, jaxlib: str | None) -> str | None:
    """Why these installed versions do not work together, or ``None`` when they do.

    Args:
        mujoco, mjx, jax, jaxlib: version strings of the installed distributions (``None``: not installed).

    Returns:
        A message naming the versions and the command that fixes them, or ``None``.
    """
    if mujoco is None or mjx is None:
        missing = "mujoco" if mujoco is None else "mujoco-mjx"
        return f"{missing} is not installed; install m4jax with its dependencies: pip install -c constraints.txt -e ."
    if _release(mujoco)[:3] != _release(mjx)[:3]:
        return (f"mujoco {mujoco} and mujoco-mjx {mjx} are from different releases; MJX works only with the "
                f"mujoco of its own release. Fix: {FIX.format(v=mjx)}")
    if jax is None or jaxlib is None:
        return "jax and jaxlib must both be installed: pip install -c constraints.txt -e ."
    lo, hi = JAX_TESTED
    jv, lv = _release(jax)[:2], _release(jaxlib)[:2]
    if jv != lv:
        return f"jax {jax} and jaxlib {jaxlib} are from different releases. Fix: pip install -c constraints.txt -e ."
    if not lo <= jv < hi:
        return (f"jax {jax} is outside the range m4jax is tested with (>= {lo[0]}.{lo[1]}, < {hi[0]}.{hi[1]}). "
                "Fix: pip install -c constraints.txt -e .  (or set M4JAX_SKIP_VERSION_CHECK=1 to try it anyway)")
    return None


def _installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _import_mjx():
    if os.environ.get("M4JAX_SKIP_VERSION_CHECK") != "1":
        problem = version_problem(_installed("mujoco"), _installed("mujoco-mjx"), _installed("jax"),
                                  _installed("jaxlib"))
        if problem:
            raise ImportError(f"m4jax's MJX path cannot run: {problem}")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        from mujoco import mjx as module
    for line in buf.getvalue().splitlines():  # pass on anything but the optional-warp notices
        if not line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
            print(line, file=sys.stdout)
    return module


mjx = _import_mjx()
"""The ``mujoco.mjx`` module, imported after the version check."""

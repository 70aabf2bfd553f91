"""JAX's persistent compilation cache for the ``m4jax`` command: :func:`enable`.

A GPU solve compiles its Pallas tile kernel once per bucket of map shapes (``m4jax.planning.solve.GPU_BUCKETS``),
which takes a minute or more. With the cache on, that compile happens once per machine and bucket: every later
process (a new ``m4jax plan``, ``run`` or ``view``) loads the compiled kernel from disk in well under a second.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_DIR = "M4JAX_COMPILE_CACHE"
"""Environment variable: a folder for the cache, or ``0`` / ``off`` to leave JAX's cache as it is."""


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/m4jax/jax`` (``~/.cache/m4jax/jax`` when ``XDG_CACHE_HOME`` is unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "m4jax" / "jax"


def enable(path: str | os.PathLike | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at ``path`` (default: ``$M4JAX_COMPILE_CACHE`` or
    :func:`default_dir`) and return the folder.

    Nothing changes, and ``None`` is returned, when the user configured a cache already (``JAX_COMPILATION_CACHE_DIR``
    or ``jax_compilation_cache_dir``), when ``M4JAX_COMPILE_CACHE`` is ``0`` or ``off``, or when the folder cannot
    be created (the cache is an optimisation: a read-only home must not stop a plan)."""
    import jax

    setting = os.environ.get(ENV_DIR, "").strip()
    if setting.lower() in ("0", "off", "false", "no"):
        return None
    if os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
        return None
    folder = Path(path or setting or default_dir()).expanduser()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(folder, os.W_OK):
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    return folder

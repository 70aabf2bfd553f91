"""Settings shared by every test, applied before JAX or matplotlib are imported.

- JAX keeps to the CPU unless ``JAX_PLATFORMS`` says otherwise, and does not grab all host memory.
- One persistent compilation cache for the whole run, shared with the subprocesses that tests start (the CLI,
  the notebook kernel, the kill-and-resume runs), so a computation compiled once is not compiled again in
  each process. It lives in a fresh temporary folder: nothing persists between runs.
"""

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="m4jax-jax-cache-")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

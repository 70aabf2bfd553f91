"""The import graph: tools/check_imports.py finds circles and upward imports (checked on a made-up package),
and m4jax has none."""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _checker():
    spec = importlib.util.spec_from_file_location("check_imports", ROOT / "tools" / "check_imports.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["check_imports"] = mod
    spec.loader.exec_module(mod)
    return mod


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_checker_finds_hidden_circles_and_upward_imports(tmp_path):
    ci = _checker()
    _write(tmp_path, {
        "m4jax/__init__.py": "",
        "m4jax/grid.py": "",
        "m4jax/planning/__init__.py": "from m4jax.planning.solve import f\n",
        "m4jax/planning/solve.py": "def f():\n    from m4jax.planning import tiled\n",  # hidden in a function
        "m4jax/planning/tiled.py": "from .solve import f\nimport m4jax.grid\n",  # relative import
        "m4jax/mapping/__init__.py": "",
        "m4jax/mapping/update.py": "from m4jax.loop.run import x\n",  # mapping is before loop: upward
        "m4jax/loop/__init__.py": "",
        "m4jax/loop/run.py": "from m4jax.mapping import update\nx = 1\n",
    })
    found = ci.problems(tmp_path)
    assert "import circle: m4jax.planning.solve <-> m4jax.planning.tiled" in found
    assert "import circle: m4jax.loop.run <-> m4jax.mapping.update" in found
    assert "upward import: m4jax.mapping.update (mapping) imports m4jax.loop.run (loop)" in found
    assert len(found) == 3, found


def test_m4jax_has_no_circles_and_no_upward_imports():
    assert _checker().problems() == []

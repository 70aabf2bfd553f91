"""docs/architecture.md matches the code: every ``m4jax.x.y`` name it cites resolves, every path exists."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"

# Dotted names: m4jax followed by identifiers (a trailing '.' or '(' is prose / a call, not part of the name).
NAME = re.compile(r"\bm4jax(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
# Repository paths the page points at: m4jax/... .py files, docs/*.md, tests/*.py, models/..., notebooks/...
PATH = re.compile(r"\b(?:m4jax|docs|tests|models|notebooks)/[\w./-]*\w")


def resolve(dotted: str):
    """Import the longest importable module prefix of ``dotted`` and getattr the rest; raise if any step fails."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as err:
            if err.name and not ".".join(parts[:i]).startswith(err.name):
                raise  # the module exists but imports something missing: a real failure
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)  # AttributeError names the first missing piece
        return obj
    raise ModuleNotFoundError(dotted)


def _names() -> list[str]:
    return sorted(set(NAME.findall(DOC.read_text())))


def _paths() -> list[str]:
    text = DOC.read_text()
    out = set()
    for m in PATH.finditer(text):
        if text[m.end() : m.end() + 1] in ("<", "*"):  # a pattern such as models/traversability_<mode>.safetensors
            continue
        out.add(m.group(0))
    return sorted(out)


def _test_ids() -> list[str]:
    """``tests/file.py::test_name`` references."""
    return sorted(set(re.findall(r"\btests/[\w/]+\.py::\w+", DOC.read_text())))


def test_page_cites_the_core_modules():
    names = set(_names())
    for must in ("m4jax.planning.build_graph", "m4jax.planning.solve_value", "m4jax.planning.path.build_segments",
                 "m4jax.loop.follow.Follower", "m4jax.mapping.update", "m4jax.traversability.weights.default_model",
                 "m4jax.grid.GridSpec"):
        assert must in names, f"docs/architecture.md should cite {must}"
    assert len(names) >= 40


@pytest.mark.parametrize("name", _names())
def test_cited_name_resolves(name):
    try:
        resolve(name)
    except (ImportError, AttributeError) as err:
        pytest.fail(f"docs/architecture.md cites {name}, which does not resolve: {err}")


@pytest.mark.parametrize("path", _paths())
def test_cited_path_exists(path):
    assert (ROOT / path).exists(), f"docs/architecture.md points at {path}, which does not exist"


@pytest.mark.parametrize("ref", _test_ids())
def test_cited_test_exists(ref):
    path, name = ref.split("::")
    assert re.search(rf"^def {name}\(", (ROOT / path).read_text(), re.M), f"{ref} is cited but not defined"


def test_resolver_rejects_made_up_names():
    with pytest.raises((ImportError, AttributeError)):
        resolve("m4jax.planning.no_such_function")
    with pytest.raises((ImportError, AttributeError)):
        resolve("m4jax.no_such_module.thing")
    assert resolve("m4jax.planning.costmap.DIRS")[0] == (0, 1)

"""The public API states its contracts: every exported function and class has a docstring, and every exported
function that takes or returns arrays names a shape such as ``(H, W)`` or ``(N, 3)`` in its docstring or
annotations.

"Exported" means the names in each package's ``__all__``. A class's own public methods and properties need a
docstring too.
"""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

PACKAGES = (
    "m4jax", "m4jax.mapping", "m4jax.planning", "m4jax.planning.solve", "m4jax.sensors", "m4jax.sim",
    "m4jax.terrain", "m4jax.traversability", "m4jax.viewer",
)
OPTIONAL = {"m4jax.sim": "mujoco", "m4jax.viewer": "viser"}
"""Packages whose import needs an optional dependency: skipped where it is missing."""

NO_ARRAYS = {
    "m4jax.mapping.bucket_size": "maps a point count to a padded point count",
    "m4jax.planning.thesis_modes": "builds an EnergyModel from scalars",
    "m4jax.planning.calibrated_modes": "builds an EnergyModel from the scalars of models/energy_m4.json",
    "m4jax.planning.energy_model": "builds an EnergyModel by name",
    "m4jax.sim.load_model": "returns an MjModel from a config of scalars",
    "m4jax.sim.write_dataset": "writes files from a config; returns the output folder",
    "m4jax.traversability.default_model": "returns a net (or None) for a layer name",
    "m4jax.traversability.traversability_source": "returns a description string for a layer name",
    "m4jax.traversability.weights_path": "returns a file path for a layer name",
}
"""Exported functions that neither take nor return arrays, with the reason."""

PENDING: set[str] = set()
"""Known gaps in modules changed elsewhere at the same time; each must still fail (remove it once fixed)."""

DIM = r"(?:\.\.\.|[A-Z]\w*|\d+|[A-Za-z_]\w*(?:\s*[-+*/.]\s*\w+)+|n|k|nu)"
SHAPE = re.compile(rf"\(\s*{DIM}\s*,\s*(?:{DIM}\s*(?:,\s*{DIM}\s*)*,?\s*)?\)")


def _exports() -> list[tuple[str, object]]:
    out = []
    for pkg in PACKAGES:
        if pkg in OPTIONAL:
            pytest.importorskip(OPTIONAL[pkg])
        mod = importlib.import_module(pkg)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.isclass(obj) or callable(obj):
                out.append((f"{pkg}.{name}", obj))
    return out


def _own_doc(obj) -> str:
    """The object's own docstring; '' for none (dataclasses invent one from the signature, which is not one)."""
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else getattr(obj, "__doc__", None)
    doc = (doc or "").strip()
    if inspect.isclass(obj) and doc.startswith(obj.__name__ + "("):
        return ""
    return doc


def _annotations(fn) -> str:
    try:
        sig = inspect.signature(inspect.unwrap(fn))
    except (TypeError, ValueError):
        return ""
    return str(sig)


def test_shape_pattern():
    for text in ("(H, W)", "(N, 3)", "(M, 8, H, W)", "(3,)", "(n*n,)", "(..., P, P)", "(nT + 1, T, M, T)",
                 "(cam.height, cam.width)"):
        assert SHAPE.search(text), text
    for text in ("(x, y)", "(m, cell)", "(default: 0)", "(rad)"):
        assert not SHAPE.search(text), text


def test_allow_list_names_exist():
    exported = {name for name, _ in _exports()}
    assert set(NO_ARRAYS) <= exported, sorted(set(NO_ARRAYS) - exported)


def test_every_export_has_a_docstring():
    missing = [name for name, obj in _exports() if not _own_doc(obj)]
    assert not missing, f"public names without a docstring: {missing}"


def _methods_without_docstrings() -> list[str]:
    missing = []
    for name, obj in _exports():
        if not inspect.isclass(obj):
            continue
        for attr, member in vars(obj).items():
            if attr.startswith("_"):
                continue
            fn = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
            if inspect.isfunction(fn) and not (fn.__doc__ or "").strip():
                missing.append(f"{name}.{attr}")
    return missing


def test_public_methods_have_docstrings():
    missing = [m for m in _methods_without_docstrings() if m not in PENDING]
    assert not missing, f"public methods without a docstring: {missing}"


def _functions_without_shapes() -> list[str]:
    missing = []
    for name, obj in _exports():
        if inspect.isclass(obj) or name in NO_ARRAYS:
            continue
        if not SHAPE.search(_own_doc(obj) + _annotations(obj)):
            missing.append(name)
    return missing


def test_array_functions_state_shapes():
    missing = [m for m in _functions_without_shapes() if m not in PENDING]
    assert not missing, f"functions on arrays whose docstring or annotations name no shape: {missing}"


def test_pending_gaps_are_still_gaps():
    fixed = PENDING - set(_methods_without_docstrings()) - set(_functions_without_shapes())
    assert not fixed, f"these now pass: remove them from PENDING: {sorted(fixed)}"

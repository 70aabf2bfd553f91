"""Where the shipped data (``models/``, ``terrains/``) lives, for editable and wheel installs."""

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """Return the folder ``name`` (``"models"`` or ``"terrains"``) of the installed project."""
    for candidate in (_PKG / "_data" / name, _PKG.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"m4jax data folder {name!r} not found next to {_PKG}; reinstall m4jax.")

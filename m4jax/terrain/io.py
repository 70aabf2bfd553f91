"""Load and save user height maps: ``.npz`` / ``.npy`` arrays and greyscale ``.png`` images.

Axis convention (:mod:`m4jax.grid`): the returned array is ``height[row=y, col=x]`` with **row 0 the
smallest y**.

* ``.npz`` / ``.npy``: the array is taken as stored, already in that convention (row 0 = smallest y).
  An ``.npz`` holds the heights under ``height`` (or ``elevation``, or as its only 2-D array, or under the
  ``key`` you pass) and optionally ``resolution`` (metres per cell, scalar) and ``origin`` (world x, y of
  the corner of cell (0, 0)). Loaded with ``allow_pickle=False``.
* ``.png``: an image's row 0 is its *top*, which on a map is the *largest* y (north up), so the image is
  flipped vertically on load and on save: the picture you see in an image viewer is the map seen from
  above with +x right and +y up. Greyscale 8- or 16-bit; ``height = pixel / max_pixel * scale`` where
  ``max_pixel`` is 255 or 65535 (the format's, not the image's, maximum). PNGs carry no resolution or
  scale, so both are required.

Arguments ``resolution``, ``scale`` and ``origin`` override what a file stores; ``scale`` multiplies
``.npz`` heights too (e.g. 0.001 for millimetres).
"""

from __future__ import annotations

import math
import os
import zipfile
from pathlib import Path

import numpy as np

from m4jax.grid import GridSpec, finite_float32

HEIGHT_KEYS = ("height", "elevation")
"""Keys looked up, in order, for the height array in an ``.npz``."""

_PNG_MAX = {"1": 1, "L": 255, "LA": 255, "RGB": 255, "RGBA": 255, "I;16": 65535, "I;16B": 65535, "I;16L": 65535, "I": 65535}


def _positive(name: str, value, path) -> float:
    try:
        value = float(np.asarray(value).reshape(()))
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {name} must be one number, got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{path}: {name} must be a positive finite number, got {value!r}")
    return value


def _origin(value, path) -> tuple[float, float]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (2,) or not np.isfinite(arr).all():
        raise ValueError(f"{path}: origin must be a finite (x, y) pair in metres, got {value!r}")
    return float(arr[0]), float(arr[1])


def _check_height(arr: np.ndarray, path, what: str) -> np.ndarray:
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{path}: {what} has dtype {arr.dtype}; need a numeric array")
    if arr.ndim != 2:
        raise ValueError(f"{path}: {what} has {arr.ndim} dimension(s) {arr.shape}; need a 2-D (H, W) array (rows = y)")
    if arr.size == 0:
        raise ValueError(f"{path}: {what} is empty {arr.shape}")
    return finite_float32(arr, f"{path}: {what}", "fill the holes first (e.g. np.nan_to_num or an inpainting filter)")


def _read_npz(path: Path, key: str | None):
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not a readable .npz file (not a zip archive)")
    try:
        with np.load(path, allow_pickle=False) as data:
            names = list(data.files)
            hkey: str | None
            if key is not None:
                if key not in names:
                    raise ValueError(f"{path}: no array {key!r}; the file holds {names}")
                hkey = key
            else:
                hkey = next((k for k in HEIGHT_KEYS if k in names), None)
                if hkey is None:
                    two_d = [k for k in names if data[k].ndim == 2]
                    if len(names) == 1 or len(two_d) == 1:
                        hkey = names[0] if len(names) == 1 else two_d[0]
                    else:
                        raise ValueError(
                            f"{path}: cannot tell which array is the height map among {names}; "
                            f"name it 'height' or pass key=..."
                        )
            height = data[hkey]
            res = data["resolution"] if "resolution" in names else None
            origin = data["origin"] if "origin" in names else None
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise ValueError(f"{path}: holds Python objects (pickle); only plain numeric arrays are loaded") from None
        raise
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise ValueError(f"{path}: not a readable .npz file ({err})") from None
    return height, res, origin, f"array {hkey!r}"


def _read_npy(path: Path):
    with open(path, "rb") as f:
        if f.read(6) != b"\x93NUMPY":
            raise ValueError(f"{path}: not a readable .npy file (no NumPy header)")
    try:
        return np.load(path, allow_pickle=False)
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise ValueError(f"{path}: holds Python objects (pickle); only plain numeric arrays are loaded") from None
        raise ValueError(f"{path}: not a readable .npy file ({err})") from None
    except (OSError, EOFError) as err:
        raise ValueError(f"{path}: not a readable .npy file ({err})") from None


def _read_png(path: Path) -> np.ndarray:
    """Greyscale pixels divided by the format's maximum, flipped so row 0 is the image's bottom (smallest y)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode not in _PNG_MAX:
                raise ValueError(f"{path}: PNG mode {mode!r} is not greyscale; save the height map as 8- or 16-bit grey")
            px = np.asarray(im)
    except (UnidentifiedImageError, OSError, SyntaxError) as err:
        raise ValueError(f"{path}: not a readable PNG image ({err})") from None
    if px.ndim == 3:  # grey stored as LA / RGB / RGBA: accept only if the colour channels agree
        colour = px[..., :1] if mode == "LA" else px[..., :3]
        if (colour != colour[..., :1]).any():
            raise ValueError(f"{path}: PNG is in colour ({mode}); a height map must be greyscale")
        px = colour[..., 0]
    return np.flipud(px.astype(np.float64) / _PNG_MAX[mode])


def load_heightmap(
    path: str | os.PathLike,
    resolution: float | None = None,
    scale: float | None = None,
    origin: tuple[float, float] | None = None,
    *,
    key: str | None = None,
) -> tuple[np.ndarray, GridSpec]:
    """Read a height map from ``.npz``, ``.npy`` or ``.png`` (see the module docstring for each format).

    Args:
        path: The file.
        resolution: Metres per cell; overrides the file's ``resolution``. Required for ``.png``/``.npy``.
        scale: For ``.png`` the height in metres of the brightest possible pixel (required); for arrays an
            optional factor applied to the stored heights.
        origin: World ``(x, y)`` of the corner of cell (0, 0); default the file's ``origin`` or ``(0, 0)``.
        key: ``.npz`` only: the name of the height array, if it is neither ``height`` nor ``elevation``.

    Returns:
        ``(height, grid)``: ``(H, W)`` float32 metres with row 0 = smallest y, and its :class:`GridSpec`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: unknown extension, unreadable file, missing resolution or scale, not 2-D, empty, NaN.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"height map {path} does not exist (or is not a file)")
    ext = path.suffix.lower()
    file_res = file_origin = None
    if ext == ".npz":
        raw, file_res, file_origin, what = _read_npz(path, key)
    elif ext == ".npy":
        raw, what = _read_npy(path), "array"
    elif ext == ".png":
        if scale is None:
            raise ValueError(f"{path}: a PNG stores no heights in metres; pass scale= (metres at the brightest pixel)")
        raw, what = _read_png(path), "image"
    else:
        raise ValueError(f"{path}: unknown height-map extension {path.suffix!r}; use .npz, .npy or .png")
    if key is not None and ext != ".npz":
        raise ValueError(f"{path}: key= only applies to .npz files")

    if resolution is not None:
        res = _positive("resolution", resolution, path)
    elif file_res is not None:
        res = _positive("the file's 'resolution'", file_res, path)
    else:
        hint = "store a 'resolution' array in the .npz or pass" if ext == ".npz" else "pass"
        raise ValueError(f"{path}: no resolution (metres per cell); {hint} resolution=...")
    height = _check_height(np.asarray(raw), path, what)
    if scale is not None:
        height = height * np.float32(_positive("scale", scale, path))
    if origin is not None:
        org = _origin(origin, path)
    elif file_origin is not None:
        org = _origin(file_origin, path)
    else:
        org = (0.0, 0.0)
    return height, GridSpec(res, height.shape, org)


def save_heightmap(path: str | os.PathLike, height, grid: GridSpec, *, scale: float | None = None) -> Path:
    """Write an ``(H, W)`` height map (metres on ``grid``) atomically (temporary file beside it, then a rename).

    ``.npz`` stores ``height`` (float32, row 0 = smallest y), ``resolution`` and ``origin``; it loads back
    exactly. ``.png`` stores 16-bit grey, flipped so the image top is the largest y, with
    ``pixel = round(height / scale * 65535)``; ``scale`` (default: the map's maximum) must cover every
    height and heights must be >= 0. Quantisation error is at most ``scale / 131070`` metres.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".npz", ".png"):
        raise ValueError(f"{path}: can save .npz or .png, not {path.suffix!r}")
    height = grid.check_layer(height, "height")
    if ext == ".png":
        from PIL import Image

        top = float(height.max())
        scale = top if scale is None else float(scale)
        if float(height.min()) < 0:
            raise ValueError(f"{path}: PNG heights must be >= 0 (min is {height.min():.4g} m); shift the map or use .npz")
        if not (math.isfinite(scale) and scale > 0) or top > scale * (1 + 1e-6):
            raise ValueError(f"{path}: scale must be positive and >= the highest cell ({top:.4g} m), got {scale!r}")
        px = np.round(np.flipud(height.astype(np.float64)) / scale * 65535).clip(0, 65535).astype(np.uint16)
        image = Image.fromarray(px)  # uint16 -> mode "I;16"

        def write(f):
            image.save(f, format="PNG")
    else:

        def write(f):
            np.savez(f, height=height, resolution=np.float64(grid.resolution), origin=np.asarray(grid.origin))

    from m4jax._atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)
    return path


def load_observed(
    path: str | os.PathLike,
    resolution: float | None = None,
    scale: float | None = None,
    origin: tuple[float, float] | None = None,
) -> tuple[np.ndarray, GridSpec, np.ndarray, np.ndarray | None]:
    """Read a height map that may know only some of its cells: ``(height, grid, known, upper_bound)``.

    * An elevation map saved by ``m4jax map`` (:func:`m4jax.mapping.io.save_map`: ``elevation_world``, NaN where
      unobserved, with ``is_valid`` and ``upper_bound_world``): ``known`` is where the cell is valid and finite,
      ``upper_bound`` the world heights the terrain lies below (NaN where none).
    * An ``.npz`` with ``height`` (or ``elevation``) and an ``is_valid`` layer: ``known = is_valid >= 0.5``; the
      heights of unknown cells are ignored (they may be 0 or NaN).
    * Anything else :func:`load_heightmap` reads: every cell known, no upper bound.

    Heights of unknown cells are returned as 0: the caller fills them (:func:`m4jax.planning.unknown.fill_heights`).
    Raises ``ValueError`` when no cell is known or a layer's shape differs from the heights'.
    """
    path = Path(path)
    layers: dict[str, np.ndarray] = {}
    if path.suffix.lower() == ".npz" and path.is_file() and zipfile.is_zipfile(path):
        try:
            with np.load(path, allow_pickle=False) as data:
                layers = {k: data[k] for k in ("elevation_world", "is_valid", "upper_bound_world", "height",
                                                "elevation", "resolution", "origin") if k in data.files}
        except ValueError as err:
            raise ValueError(f"{path}: holds Python objects (pickle) or is unreadable ({err})") from None
    if "elevation_world" not in layers and "is_valid" not in layers:
        height, grid = load_heightmap(path, resolution, scale, origin)
        return height, grid, np.ones(height.shape, bool), None
    key = "elevation_world" if "elevation_world" in layers else next((k for k in HEIGHT_KEYS if k in layers), None)
    if key is None:
        raise ValueError(f"{path}: an 'is_valid' layer but no 'height' array to go with it")
    raw = np.asarray(layers[key])
    if raw.dtype.kind not in "biuf" or raw.ndim != 2 or raw.size == 0:
        raise ValueError(f"{path}: {key!r} must be a non-empty numeric 2-D (H, W) array, got {raw.dtype} {raw.shape}")
    raw = raw.astype(np.float64)
    known = np.isfinite(raw)
    if "is_valid" in layers:
        valid = np.asarray(layers["is_valid"])
        if valid.shape != raw.shape:
            raise ValueError(f"{path}: 'is_valid' has shape {valid.shape} but {key!r} has {raw.shape}; they must match")
        known &= valid >= 0.5
    if not known.any():
        raise ValueError(f"{path}: the map has no observed cell (is_valid is 0 or the heights are NaN everywhere)")
    if scale is not None:
        raw = raw * _positive("scale", scale, path)
    res_value = resolution if resolution is not None else layers.get("resolution")
    if res_value is None:
        raise ValueError(f"{path}: no resolution (metres per cell); store a 'resolution' array or pass resolution=...")
    res = _positive("resolution", res_value, path)
    org = _origin(origin, path) if origin is not None else (
        _origin(layers["origin"], path) if "origin" in layers else (0.0, 0.0))
    ub = None
    if "upper_bound_world" in layers:
        ub = np.asarray(layers["upper_bound_world"], np.float64)
        if ub.shape != raw.shape:
            raise ValueError(f"{path}: 'upper_bound_world' has shape {ub.shape} but {key!r} has {raw.shape}")
        ub = np.where(np.isfinite(ub), ub * (1.0 if scale is None else float(scale)), np.nan).astype(np.float32)
    height = np.where(known, raw, 0.0).astype(np.float32)
    return height, GridSpec(res, height.shape, org), known, ub

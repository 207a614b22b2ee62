"""Pillow access shared by the Nav2 and plain-image readers: bounded, lazy, and error-wrapped."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..memory import human_bytes
from .base import check_budget, regular_file_size
from .errors import MapError

__all__ = ["load_quanta", "BYTES_PER_PIXEL"]

BYTES_PER_PIXEL = 64
"""Peak memory per pixel while decoding and thresholding (Pillow's RGBA and its copy, int64 sums
and alpha, float64 shade and occupancy, masks); the budget check made before any pixel is
decoded uses it."""

_GRAY16 = ("I;16", "I;16B", "I;16L", "I;16N", "I")


def load_quanta(
    path: Path,
    max_bytes: int,
    *,
    what: str = "image",
    field: str | None = None,
    yaml_path: Path | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64] | None, int]:
    """Decode an image into 16-bit quanta, as GraphicsMagick (Q16) hands them to Nav2.

    Returns
    -------
    color_sum : int64 array (H, W)
        Sum of the red, green and blue quanta, each in 0..65535 (an 8-bit value v becomes v·257;
        grey images count as three equal channels). Rows in file order (top row first).
    alpha : int64 array (H, W) or None
        Opacity in 0..65535 (65535 = opaque) when the image has an alpha channel (or a palette
        transparency), else None.
    bits : int
        8 or 16, the sample depth of the decoded image.
    """
    # local import: Pillow is a dependency, but keep `import hjbplan.maps` light
    try:
        from PIL import Image
    except ImportError as e:  # pragma: no cover - pillow is a hard dependency
        raise ImportError("reading images needs Pillow: pip install pillow") from e

    err_path = yaml_path if yaml_path is not None else path

    def fail(problem: str) -> MapError:
        if yaml_path is not None:
            return MapError(yaml_path, f"its image {str(path)!r} {problem}", field=field)
        return MapError(path, problem, field=field)

    try:
        regular_file_size(path)
    except MapError as e:
        raise fail(e.problem) from None

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                width, height = im.size
                if width <= 0 or height <= 0:
                    raise fail(f"has no pixels ({width} x {height}); give a non-empty {what}")
                try:
                    check_budget(err_path, height, width, BYTES_PER_PIXEL, max_bytes, field=field)
                except MapError as e:
                    raise fail(e.problem) from None
                im.load()
                return _to_quanta(im)
    except MapError:
        raise
    except Image.DecompressionBombError as e:
        m = re.search(r"\((\d+) pixels\)", str(e))
        if m:
            n = int(m.group(1))
            raise fail(
                f"has {n} pixels and needs about {human_bytes(n * BYTES_PER_PIXEL)} to load, more "
                "than Pillow's decompression-bomb limit allows; crop or downsample it"
            ) from None
        raise fail(
            f"is too large for Pillow's decompression-bomb guard ({e}); crop or downsample it"
        ) from None
    except Image.UnidentifiedImageError:
        raise fail(
            f"is not an image Pillow can read (PGM, PNG, BMP, ...); check that it is the {what}"
        ) from None
    except MemoryError:
        raise fail("needs more memory than is available to decode; crop or downsample it") from None
    except Exception as e:  # noqa: BLE001 - Pillow raises many types on corrupt data
        raise fail(
            f"cannot be decoded ({type(e).__name__}: {e}); the file is corrupt or truncated"
        ) from None


def _to_quanta(im) -> tuple[NDArray[np.int64], NDArray[np.int64] | None, int]:
    mode = im.mode
    if mode in _GRAY16:
        g = np.clip(np.asarray(im), 0, 65535).astype(np.int64)
        return 3 * g, None, 16
    if mode in ("P", "PA"):
        has_alpha = mode == "PA" or "transparency" in im.info
        im = im.convert("RGBA" if has_alpha else "RGB")
        mode = im.mode
    elif mode == "1":
        im = im.convert("L")
        mode = "L"
    elif mode == "La":
        im = im.convert("LA")
        mode = "LA"
    elif mode == "RGBa":
        im = im.convert("RGBA")
        mode = "RGBA"
    elif mode not in ("L", "LA", "RGB", "RGBA"):
        im = im.convert("RGB")
        mode = "RGB"
    a = np.asarray(im)  # uint8, (H, W) or (H, W, channels)
    if mode == "L":
        return a.astype(np.int64) * (3 * 257), None, 8
    if mode == "LA":
        return a[:, :, 0].astype(np.int64) * (3 * 257), a[:, :, 1].astype(np.int64) * 257, 8
    csum = a[:, :, :3].sum(axis=2, dtype=np.int64) * 257
    if mode == "RGB":
        return csum, None, 8
    return csum, a[:, :, 3].astype(np.int64) * 257, 8

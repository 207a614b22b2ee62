"""Plain images as occupancy maps: dark pixels are obstacles.

A pixel's shade is the mean of its red, green and blue values scaled to [0, 1] (grey images: the
grey value). A pixel is an **obstacle when its shade is below** ``threshold`` (default 0.5), or
above ``1 − threshold`` with ``negate=True`` (white obstacles on black). A fully transparent pixel
(alpha 0) is **unknown** (an obstacle by default, free with ``unknown="free"``). The image's top
row is the last grid row (largest y). Images carry no scale: ``resolution`` (default 1 m) and
``origin`` (default (0, 0), the centre of the lower-left pixel) come from the options.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from ..atomic import atomic_write
from ._imageio import load_quanta
from .base import DEFAULT_MAX_BYTES, MapData, apply_unknown, check_options

__all__ = ["read_image", "write_image", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".pgm", ".bmp", ".ppm", ".pbm", ".pnm", ".gif", ".tif", ".tiff")
_WRITE_FORMATS = {".png": "PNG", ".pgm": "PPM", ".bmp": "BMP"}


def read_image(
    path: str | os.PathLike[str],
    *,
    threshold: float = 0.5,
    negate: bool = False,
    unknown: Literal["obstacle", "free"] = "obstacle",
    resolution: float | None = None,
    origin: Sequence[float] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> MapData:
    """Read a PNG/PGM/BMP/... image as an occupancy map (dark = obstacle).

    Parameters
    ----------
    path : path of the image
    threshold : float in (0, 1]
        Shades strictly below it are obstacles (default 0.5: 8-bit values 0..127).
    negate : bool
        Light pixels are obstacles instead (shade > 1 − threshold).
    unknown : {"obstacle", "free"}
        What fully transparent pixels become.
    resolution, origin : optional
        Metres per pixel (default 1) and world point of the lower-left pixel's centre (default
        (0, 0)).
    max_bytes : int
        Memory budget (default 2 GiB), checked from the image header before decoding.

    Returns
    -------
    MapData
        ``unknown`` holds the transparent pixels (None if the image has no alpha channel);
        ``meta["shade"]`` the shades in grid orientation.
    """
    check_options(unknown, max_bytes, resolution, origin)
    t = float(threshold)
    if not (math.isfinite(t) and 0.0 < t <= 1.0):
        raise ValueError(f"threshold must be in (0, 1]; got {threshold!r}")
    path = Path(os.fspath(path))
    csum, alpha, _bits = load_quanta(path, max_bytes, what="image")
    shade = (csum / (3 * 65535.0))[::-1]
    del csum
    dark = (shade > 1.0 - t) if negate else (shade < t)
    unk = None if alpha is None else np.ascontiguousarray((alpha == 0)[::-1])
    shade = np.ascontiguousarray(shade)
    shade.setflags(write=False)
    res = 1.0 if resolution is None else float(resolution)
    org = (0.0, 0.0) if origin is None else tuple(float(v) for v in origin)
    occupied = np.ascontiguousarray(dark)
    if unk is not None:
        occupied &= ~unk
    return MapData(
        apply_unknown(occupied, unk, unknown),
        resolution=res,
        origin=org,  # type: ignore[arg-type]
        unknown=unk,
        source=str(path),
        meta=dict(format="image", threshold=t, negate=bool(negate), shade=shade),
    )


def write_image(path: str | os.PathLike[str], map_: MapData) -> None:
    """Write a map as an 8-bit image: obstacles black (0), free white (255), top row = last row.

    PNG only: unknown cells (``map_.unknown``) are written fully transparent, so they read back as
    unknown. PGM and BMP have no alpha channel and keep only the obstacle mask.
    """
    from PIL import Image

    path = Path(os.fspath(path))
    fmt = _WRITE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(f"images are written as .png, .pgm or .bmp; got {str(path)!r}")
    gray = np.where(map_.obstacle, 0, 255).astype(np.uint8)[::-1]
    if fmt == "PNG" and map_.unknown is not None and map_.unknown.any():
        a = np.where(map_.unknown, 0, 255).astype(np.uint8)[::-1]
        im = Image.fromarray(np.ascontiguousarray(np.stack([gray, a], axis=-1)))
    else:
        im = Image.fromarray(np.ascontiguousarray(gray))
    with atomic_write(path, "wb") as f:
        im.save(f, format=fmt)

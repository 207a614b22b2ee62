"""ROS map_server / Nav2 occupancy maps: a YAML file and its PGM/PNG/BMP image.

Semantics follow ``nav2_map_server``'s ``loadMapYaml`` and ``loadMapFromFile`` (map_io.cpp):

* **YAML keys.** ``image`` (required, non-empty; a relative path is resolved against the YAML
  file's folder), ``resolution`` (m/cell), ``origin`` ``[x, y, yaw]`` (exactly three numbers: the
  pose of the **lower-left corner** of the lower-left pixel), ``negate`` (0/1 or a boolean),
  ``occupied_thresh``, ``free_thresh`` (all required, as in Nav2) and ``mode`` (optional:
  ``trinary`` (default), ``scale`` or ``raw``).
* **Shade.** Each pixel's channels are read as 16-bit quanta (an 8-bit value v is v·257); grey
  images have three equal channels. ``shade = trunc(mean of the channels) / 65535`` where, in
  *trinary* mode only and only when the image has an alpha channel, the opacity (65535 = opaque)
  is averaged in as a fourth channel — Nav2's documented quirk.
* **Occupancy.** ``occ = shade`` if ``negate`` else ``1 − shade``. *trinary*: ``occ >
  occupied_thresh`` → occupied (100), ``occ < free_thresh`` → free (0), otherwise unknown (−1);
  both comparisons are strict. *scale*: a pixel that is not fully opaque → unknown; otherwise as
  trinary, except that values in between become ``rint((occ − free) / (occupied − free) · 100)``.
  *raw*: ``v = round(shade · 255)``; 0 ≤ v ≤ 100 is the occupancy, anything else unknown
  (``negate`` and alpha are ignored).
* **Rows.** The image's top row is the **last** grid row (largest y); node ``(row, col)`` is the
  centre of its cell, at ``origin[:2] + (col + ½, row + ½) · resolution``, so
  :attr:`MapData.origin` = YAML origin + ``resolution / 2``.
* **To obstacles.** As ``nav2_costmap_2d``'s static layer with its defaults: occupancy ≥
  ``lethal_threshold`` (default 100) is an obstacle, −1 is unknown, everything else is free.
  Unknown cells are obstacles unless ``unknown="free"``.

A non-zero yaw cannot be represented on an axis-aligned grid: it is refused unless
``allow_yaw=True``, which places the map unrotated (as many Nav2 components do) and keeps the yaw
in ``meta["yaw"]``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .._validate import quote
from ..atomic import atomic_write
from ._imageio import load_quanta
from .base import (
    DEFAULT_MAX_BYTES,
    MapData,
    apply_unknown,
    check_options,
    override,
    read_bounded,
)
from .errors import MapError

__all__ = [
    "Nav2Params",
    "read_nav2_yaml",
    "nav2_occupancy",
    "read_nav2",
    "write_nav2",
    "MAX_YAML_BYTES",
]

MAX_YAML_BYTES = 64 * 1024
"""A map YAML is a few lines; larger files are refused unread."""

Nav2Mode = Literal["trinary", "scale", "raw"]
_MODES = ("trinary", "scale", "raw")

# values of nav_msgs/OccupancyGrid (nav2_util/occ_grid_values.hpp)
OCC_FREE, OCC_OCCUPIED, OCC_UNKNOWN = 0, 100, -1


@dataclass(frozen=True)
class Nav2Params:
    """The validated contents of a Nav2 map YAML (``LoadParameters`` in Nav2)."""

    yaml: Path
    image: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: Nav2Mode


_MAX_ALIASES = 16


class _TooManyAliases(Exception):
    pass


def _bounded_loader():
    import yaml

    class BoundedLoader(yaml.SafeLoader):
        """SafeLoader that counts alias uses and stops past :data:`_MAX_ALIASES`."""

        aliases = 0

        def compose_node(self, parent, index):
            if self.check_event(yaml.events.AliasEvent):
                self.aliases += 1
                if self.aliases > _MAX_ALIASES:
                    raise _TooManyAliases
            return super().compose_node(parent, index)

    return BoundedLoader


def _line_of(doc_text: str, key: str) -> int | None:
    for i, line in enumerate(doc_text.splitlines(), start=1):
        if line.lstrip().startswith(f"{key}:") or line.lstrip().startswith(f"{key} :"):
            return i
    return None


def _number(path: Path, text: str, doc: dict, key: str, hint: str) -> float:
    if key not in doc:
        raise MapError(path, f"the required key '{key}' is missing; add '{key}: {hint}'", field=key)
    v = doc[key]
    line = _line_of(text, key)
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise MapError(path, f"'{key}' must be a number; got {quote(v)}", field=key, line=line)
    try:
        f = float(v)
    except (ValueError, OverflowError):
        raise MapError(path, f"'{key}' must be a number; got {quote(v)}", field=key, line=line) from None
    if not math.isfinite(f):
        raise MapError(path, f"'{key}' must be a finite number; got {quote(v)}", field=key, line=line)
    return f


# Long by design (~120 lines): one pass over the file whose line and field bookkeeping every
# error message names; split, the state would travel between the pieces.
def read_nav2_yaml(path: str | os.PathLike[str]) -> Nav2Params:
    """Read and validate a Nav2 map YAML (no pixels are read).

    Raises
    ------
    MapError
        Unreadable or malformed YAML, a missing or invalid key; the message names the key and,
        where known, its line.
    """
    import yaml  # pyyaml, a dependency

    path = Path(os.fspath(path))
    raw = read_bounded(path, MAX_YAML_BYTES, "a map YAML")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MapError(path, f"is not UTF-8 text (byte {e.start}); is this a map YAML?") from None
    try:
        # the pure-Python SafeLoader (no object construction, recursion guarded by Python) with
        # alias use bounded: a "billion laughs" document is refused before anything expands it
        doc = yaml.load(text, Loader=_bounded_loader())  # noqa: S506
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise MapError(path, f"is not valid YAML ({problem}); fix the syntax", line=line) from None
    except _TooManyAliases:
        raise MapError(
            path, f"uses YAML aliases (*name) more than {_MAX_ALIASES} times; a map YAML needs none: "
            "write the values out") from None
    except RecursionError:
        raise MapError(path, "nests too deeply to be a map YAML; is this the right file?") from None
    except Exception as e:  # noqa: BLE001 - e.g. a ValueError from a malformed timestamp/int
        raise MapError(path, f"is not a valid map YAML ({type(e).__name__}: {str(e)[:80]})") from None
    if not isinstance(doc, dict):
        raise MapError(
            path,
            "must be a YAML mapping with keys image, resolution, origin, negate, occupied_thresh, "
            f"free_thresh; got {type(doc).__name__}",
        )
    # image
    if "image" not in doc:
        raise MapError(
            path, "the required key 'image' is missing; add 'image: map.pgm'", field="image"
        )
    img = doc["image"]
    if not isinstance(img, str) or not img.strip():
        raise MapError(
            path,
            f"'image' must name the image file (e.g. map.pgm); got {quote(img)}",
            field="image",
            line=_line_of(text, "image"),
        )
    if "\x00" in img:
        raise MapError(path, "'image' holds a NUL character", field="image")
    image = Path(img)
    if not image.is_absolute():
        image = path.parent / image
    resolution = _number(path, text, doc, "resolution", "0.05")
    if resolution <= 0:
        raise MapError(
            path,
            f"'resolution' must be > 0 (metres per cell); got {quote(doc['resolution'])}",
            field="resolution",
            line=_line_of(text, "resolution"),
        )
    # origin
    if "origin" not in doc:
        raise MapError(
            path,
            "the required key 'origin' is missing; add 'origin: [0.0, 0.0, 0.0]'",
            field="origin",
        )
    org = doc["origin"]
    oline = _line_of(text, "origin")
    if not isinstance(org, list) or len(org) != 3:
        n = len(org) if isinstance(org, list) else None
        raise MapError(
            path,
            "'origin' must be a list of 3 numbers [x, y, yaw]"
            + (f", not {n}" if n is not None else f"; got {quote(org)}"),
            field="origin",
            line=oline,
        )
    try:
        if any(isinstance(v, bool) for v in org):
            raise ValueError
        origin = tuple(float(v) for v in org)
    except (TypeError, ValueError, OverflowError):
        raise MapError(
            path, f"'origin' must hold numbers [x, y, yaw]; got {quote(org)}", field="origin", line=oline
        ) from None
    if not all(math.isfinite(v) for v in origin):
        raise MapError(
            path, f"'origin' must hold finite numbers; got {quote(org)}", field="origin", line=oline
        )
    occ_t = _number(path, text, doc, "occupied_thresh", "0.65")
    free_t = _number(path, text, doc, "free_thresh", "0.196")
    # negate: an int (non-zero = true) or a boolean, as Nav2 reads it
    if "negate" not in doc:
        raise MapError(
            path, "the required key 'negate' is missing; add 'negate: 0'", field="negate"
        )
    neg = doc["negate"]
    if isinstance(neg, bool):
        negate = neg
    elif isinstance(neg, int):
        negate = neg != 0
    else:
        raise MapError(
            path,
            f"'negate' must be 0, 1, true or false; got {quote(neg)}",
            field="negate",
            line=_line_of(text, "negate"),
        )
    mode = doc.get("mode", "trinary")
    if mode not in _MODES:
        raise MapError(
            path,
            f"'mode' must be one of trinary, scale, raw; got {quote(mode)}",
            field="mode",
            line=_line_of(text, "mode"),
        )
    if mode == "scale" and not free_t < occ_t:
        raise MapError(
            path,
            f"mode 'scale' needs free_thresh < occupied_thresh; got {free_t} and {occ_t}",
            field="free_thresh",
            line=_line_of(text, "free_thresh"),
        )
    return Nav2Params(path, image, resolution, origin, negate, occ_t, free_t, mode)  # type: ignore[arg-type]


def nav2_occupancy(
    params: Nav2Params | str | os.PathLike[str], *, max_bytes: int = DEFAULT_MAX_BYTES
) -> NDArray[np.int8]:
    """The ``nav_msgs/OccupancyGrid`` data Nav2's map_server would publish for this map.

    Parameters
    ----------
    params : Nav2Params or path of the YAML
    max_bytes : int
        Memory budget; a larger image is refused before its pixels are decoded.

    Returns
    -------
    occupancy : int8 array, shape ``(height, width)``
        −1 unknown, 0..100 occupancy. **Row 0 = the image's bottom row** (smallest y), i.e.
        ``occupancy.ravel()`` equals the message's ``data``.
    """
    if not isinstance(params, Nav2Params):
        params = read_nav2_yaml(params)
    csum, alpha, _bits = load_quanta(
        params.image, max_bytes, what="map image", field="image", yaml_path=params.yaml
    )
    if params.mode == "trinary" and alpha is not None:
        mean_q = (csum + alpha) // 4  # the Quantum argument truncates the double mean
    else:
        mean_q = csum // 3
    del csum
    shade = mean_q / 65535.0
    occ = shade if params.negate else 1.0 - shade
    out = np.full(shade.shape, OCC_UNKNOWN, np.int8)
    if params.mode == "trinary":
        out[occ < params.free_thresh] = OCC_FREE
        out[params.occupied_thresh < occ] = OCC_OCCUPIED
    elif params.mode == "scale":
        opaque = np.ones(shade.shape, bool) if alpha is None else alpha == 65535
        occupied = opaque & (params.occupied_thresh < occ)
        free = opaque & ~occupied & (occ < params.free_thresh)
        between = opaque & ~occupied & ~free
        span = params.occupied_thresh - params.free_thresh
        vals = np.rint((occ[between] - params.free_thresh) / span * 100.0)
        out[between] = np.clip(vals, -128, 127).astype(np.int8)
        out[free] = OCC_FREE
        out[occupied] = OCC_OCCUPIED
    else:  # raw
        x = shade * 255.0
        t = np.trunc(x)
        v = t + (x - t >= 0.5)  # std::round: half away from zero
        ok = (v >= 0) & (v <= 100)
        out[ok] = v[ok].astype(np.int8)
    return np.ascontiguousarray(out[::-1])


def read_nav2(
    path: str | os.PathLike[str],
    *,
    unknown: Literal["obstacle", "free"] = "obstacle",
    lethal_threshold: int = 100,
    allow_yaw: bool = False,
    max_bytes: int = DEFAULT_MAX_BYTES,
    resolution: float | None = None,
    origin: Sequence[float] | None = None,
) -> MapData:
    """Read a ROS map_server / Nav2 map (YAML + image) with Nav2's semantics.

    Parameters
    ----------
    path : path of the ``.yaml`` file
    unknown : {"obstacle", "free"}
        What unknown cells (occupancy −1) become. Default: obstacles.
    lethal_threshold : int in 1..100
        Occupancy at or above which a cell is an obstacle (Nav2 costmap default 100).
    allow_yaw : bool
        Accept a non-zero yaw in ``origin`` and place the map unrotated.
    max_bytes : int
        Memory budget (default 2 GiB); a larger map is refused before decoding.
    resolution, origin : optional
        Override the YAML's resolution and the node-(0, 0) position (cell centre), in metres.

    Returns
    -------
    MapData
        ``origin`` = YAML origin[:2] + resolution / 2 (the lower-left cell's centre);
        ``unknown`` = occupancy −1; ``meta`` holds ``mode``, ``negate``, ``occupied_thresh``,
        ``free_thresh``, ``yaw``, ``yaml_origin``, ``image`` and ``occupancy`` (the int8 grid).

    Raises
    ------
    MapError
        Any problem with the YAML or the image, naming the file and the key.
    """
    check_options(unknown, max_bytes, resolution, origin)
    if (
        isinstance(lethal_threshold, bool)
        or not isinstance(lethal_threshold, int | np.integer)
        or not (1 <= lethal_threshold <= 100)
    ):
        raise ValueError(f"lethal_threshold must be an integer in 1..100; got {lethal_threshold!r}")
    p = read_nav2_yaml(path)
    yaw = p.origin[2]
    if yaw != 0.0 and not allow_yaw:
        raise MapError(
            p.yaml,
            f"the map is rotated (origin yaw = {yaw:g} rad) and hjbplan grids are axis-aligned; "
            "rotate the image and set yaw to 0, or pass allow_yaw=True to ignore the rotation",
            field="origin",
        )
    occ = nav2_occupancy(p, max_bytes=max_bytes)
    occ.setflags(write=False)
    unk = occ == OCC_UNKNOWN
    occupied = occ >= lethal_threshold
    res, org = override(
        resolution,
        origin,
        p.resolution,
        (p.origin[0] + 0.5 * p.resolution, p.origin[1] + 0.5 * p.resolution),
    )
    meta: dict[str, Any] = dict(
        format="nav2",
        mode=p.mode,
        negate=p.negate,
        occupied_thresh=p.occupied_thresh,
        free_thresh=p.free_thresh,
        yaw=yaw,
        yaml_origin=(p.origin[0], p.origin[1]),
        image=str(p.image),
        occupancy=occ,
    )
    return MapData(
        apply_unknown(occupied, unk, unknown),
        resolution=res,
        origin=org,
        unknown=unk,
        source=str(p.yaml),
        meta=meta,
    )


def _short(corner: float, centre: float, h: float) -> float:
    for digits in (6, 9, 12, 15):
        c = float(f"{corner:.{digits}g}")
        if c + h == centre:
            return c
    return corner


def _fmt(v: float) -> str:
    return repr(float(v))


def write_nav2(
    path: str | os.PathLike[str],
    map_: MapData,
    *,
    image: str | os.PathLike[str] | None = None,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> Path:
    """Write a map as a Nav2 YAML plus a trinary image (what ``map_saver`` writes).

    Pixels: obstacle → 0 (black), free → 254, unknown (``map_.unknown``) → 205, top image row =
    last grid row. The YAML gets ``mode: trinary``, ``negate: 0``, the thresholds (defaults 0.65
    and 0.196, the classic map_server values: with them 205 reads back as unknown, 254 as free and
    0 as occupied) and ``origin`` = ``map_.origin − resolution / 2`` with the yaw kept from
    ``meta["yaw"]`` (else 0). Both files are written atomically, the image first.

    Parameters
    ----------
    path : path of the ``.yaml`` to write
    map_ : MapData
    image : path, optional
        The image file (``.pgm`` default, next to the YAML with the same stem; ``.png`` or
        ``.bmp`` also work). A relative path is taken relative to the YAML's folder.

    Returns
    -------
    Path of the image written.
    """
    from PIL import Image

    path = Path(os.fspath(path))
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"a Nav2 map is written to a .yaml file; got {str(path)!r}")
    for name, v in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError(f"{name} must be in [0, 1]; got {quote(v)}")
    if not free_thresh < occupied_thresh:
        raise ValueError("free_thresh must be smaller than occupied_thresh")
    img_path = path.with_suffix(".pgm") if image is None else Path(os.fspath(image))
    if not img_path.is_absolute() and image is not None:
        img_path = path.parent / img_path
    fmt = {".pgm": "PPM", ".png": "PNG", ".bmp": "BMP"}.get(img_path.suffix.lower())
    if fmt is None:
        raise ValueError(f"the image must be .pgm, .png or .bmp; got {str(img_path)!r}")
    # check the thresholds really classify the three shades as intended
    for shade, want in ((0, "occupied"), (254, "free"), (205, "unknown")):
        occ = 1.0 - (shade * 257) / 65535.0
        got = "occupied" if occupied_thresh < occ else "free" if occ < free_thresh else "unknown"
        if got != want and not (want == "unknown" and map_.unknown is None):
            raise ValueError(
                f"with occupied_thresh={occupied_thresh} and free_thresh={free_thresh} shade "
                f"{shade} would read back as {got}, not {want}; choose other thresholds"
            )
    pix = np.full(map_.shape, 254, np.uint8)
    pix[map_.obstacle] = 0
    if map_.unknown is not None:
        pix[map_.unknown] = 205
    im = Image.fromarray(np.ascontiguousarray(pix[::-1]))
    with atomic_write(img_path, "wb") as f:
        im.save(f, format=fmt)
    try:
        rel = os.path.relpath(img_path, path.parent)
    except ValueError:  # another drive on Windows
        rel = str(img_path)
    rel = rel.replace(os.sep, "/")
    yaw = float(map_.meta.get("yaw", 0.0))
    h = 0.5 * map_.resolution
    # the corner is origin − h; prefer a short decimal when it gives back the same cell centre
    x0, y0 = (_short(c - h, c, h) for c in map_.origin)
    text = (
        f"image: {_yaml_str(rel)}\n"
        "mode: trinary\n"
        f"resolution: {_fmt(map_.resolution)}\n"
        f"origin: [{_fmt(x0)}, {_fmt(y0)}, {_fmt(yaw)}]\n"
        "negate: 0\n"
        f"occupied_thresh: {_fmt(occupied_thresh)}\n"
        f"free_thresh: {_fmt(free_thresh)}\n"
    )
    with atomic_write(path, "w") as f:
        f.write(text)
    return img_path


def _yaml_str(s: str) -> str:
    """A YAML scalar for a file name: plain when safe, else double-quoted."""
    import re

    import yaml

    if re.fullmatch(r"[A-Za-z0-9_./-][A-Za-z0-9_./ -]*", s) and not s.endswith(" "):
        try:
            if yaml.load(s, Loader=yaml.SafeLoader) == s:  # noqa: S506
                return s
        except yaml.YAMLError:
            pass
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'

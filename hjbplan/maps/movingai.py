"""Moving AI benchmark grids (``.map``) and scenario files (``.scen``).

``.map`` (https://movingai.com/benchmarks/formats.html)::

    type octile
    height H
    width W
    map
    <H rows of W characters>

Characters: ``.`` and ``G`` passable ground, ``@`` and ``O`` out of bounds, ``T`` trees (blocked),
``S`` swamp and ``W`` water. Our documented choice: **S is free, W is blocked** (swamp is passable
from ground, water is not); change it with ``passable=`` (the characters read as free; default
``".GS"``). Any other character is an error naming its line and column.

Coordinates: Moving AI's ``(x, y) = (0, 0)`` is the **upper-left** cell and y grows downwards, so
the file's first row is the **last** grid row. With ``resolution`` r and ``origin`` (x₀, y₀)
(defaults 1 and (0, 0): world units are cells), cell (x, y) is node ``(row, col) = (H − 1 − y, x)``
at world point ``(x₀ + x·r, y₀ + (H − 1 − y)·r)``.

``.scen``: an optional ``version 1`` line, then one scenario per line with nine fields (tab
separated; whitespace accepted): bucket, map file, map width, map height, start x, start y, goal
x, goal y, optimal length (in cells).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..atomic import atomic_write
from .base import (
    DEFAULT_MAX_BYTES,
    MapData,
    check_budget,
    check_options,
    regular_file_size,
)
from .errors import MapError

__all__ = [
    "Scenario",
    "read_movingai",
    "write_movingai",
    "read_scen",
    "read_scen_map",
    "scen_map_path",
    "write_scen",
    "MOVINGAI_CHARS",
    "MAX_HEADER_LINE",
]

MOVINGAI_CHARS = ".G@OTSW"
"""Every character a Moving AI ``.map`` may hold."""

MAX_HEADER_LINE = 256
"""Longest header line accepted (bytes); longer is refused without reading further."""

_MAX_HEADER_LINES = 16
_MAX_SCEN_LINE = 4096
_MAX_SCEN_BYTES = 256 * 1024**2
_BYTES_PER_CELL = 4


def _open(path: Path):
    try:
        return open(path, "rb")
    except OSError as e:
        raise MapError(path, f"cannot be read ({e.strerror or e})") from None


def _text(path: Path, raw: bytes, lineno: int) -> str:
    try:
        return raw.decode("ascii")
    except UnicodeDecodeError:
        raise MapError(
            path, "holds a non-ASCII byte; a Moving AI file is plain ASCII text", line=lineno
        ) from None


def _int_field(path: Path, value: str, key: str, lineno: int) -> int:
    try:
        n = int(value, 10)
    except ValueError:
        raise MapError(
            path, f"'{key}' must be a whole number; got {value!r}", line=lineno, field=key
        ) from None
    if n < 1:
        raise MapError(path, f"'{key}' must be at least 1; got {n}", line=lineno, field=key)
    return n


# Long by design (~130 lines): one pass over the file whose line and field bookkeeping every
# error message names; split, the state would travel between the pieces.
def read_movingai(
    path: str | os.PathLike[str],
    *,
    passable: str = ".GS",
    resolution: float | None = None,
    origin: Sequence[float] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    unknown: Literal["obstacle", "free"] = "obstacle",
) -> MapData:
    """Read a Moving AI ``.map`` grid.

    Parameters
    ----------
    path : path of the ``.map``
    passable : str
        Characters read as free (default ``".GS"``: ground and swamp); every other legal
        character is an obstacle.
    resolution, origin : optional
        Cell size in metres (default 1) and world point of node (0, 0) = the centre of the
        lower-left cell, i.e. Moving AI cell ``(0, H − 1)`` (default (0, 0)).
    max_bytes : int
        Memory budget (default 2 GiB); a larger ``height × width`` is refused before reading rows.
    unknown : accepted for a uniform reader interface; the format has no unknown cells.

    Returns
    -------
    MapData
        ``meta``: ``format``, ``type`` (e.g. ``"octile"``), ``passable`` and ``terrain`` (the
        characters as a uint8 array in grid orientation, row 0 = smallest y).

    Raises
    ------
    MapError
        A missing or malformed header line, a row of the wrong length, a bad character, too
        few or too many rows; the message names the line.
    """
    check_options(unknown, max_bytes, resolution, origin)
    if not isinstance(passable, str) or not set(passable) <= set(MOVINGAI_CHARS):
        raise ValueError(
            f"passable must be a string of characters from {MOVINGAI_CHARS!r}; got {passable!r}"
        )
    path = Path(os.fspath(path))
    size = regular_file_size(path)
    header: dict[str, Any] = {}
    lineno = 0
    with _open(path) as f:
        while True:
            raw = f.readline(MAX_HEADER_LINE + 1)
            lineno += 1
            if not raw:
                raise MapError(
                    path,
                    "ends before the 'map' line; a Moving AI map starts with the lines "
                    "'type octile', 'height H', 'width W', 'map'",
                    line=lineno,
                )
            if len(raw) > MAX_HEADER_LINE:
                raise MapError(
                    path,
                    f"header line longer than {MAX_HEADER_LINE} characters; is "
                    "this a Moving AI .map file?",
                    line=lineno,
                )
            line = _text(path, raw, lineno).strip()
            if not line:
                if lineno > _MAX_HEADER_LINES:
                    raise MapError(path, "no 'map' line in the header", line=lineno)
                continue
            if lineno > _MAX_HEADER_LINES:
                raise MapError(
                    path,
                    f"no 'map' line within the first {_MAX_HEADER_LINES} lines; "
                    "a Moving AI header is 'type', 'height', 'width', 'map'",
                    line=lineno,
                )
            parts = line.split()
            key = parts[0].lower()
            if key == "map" and len(parts) == 1:
                break
            if key not in ("type", "height", "width") or len(parts) != 2:
                raise MapError(
                    path,
                    f"unexpected header line {line[:60]!r}; expected 'type NAME', 'height H', "
                    "'width W' or 'map'",
                    line=lineno,
                )
            if key in header:
                raise MapError(
                    path, f"'{key}' is given twice in the header", line=lineno, field=key
                )
            header[key] = parts[1] if key == "type" else _int_field(path, parts[1], key, lineno)
            header[key + "_line"] = lineno
        for key in ("height", "width"):
            if key not in header:
                raise MapError(
                    path, f"the header has no '{key}' line; add '{key} N' before 'map'", field=key
                )
        H, W = header["height"], header["width"]
        check_budget(
            path, H, W, _BYTES_PER_CELL, max_bytes, line=header["height_line"], field="height"
        )
        # the rows must fit in the file: refuse a header that promises more than the file holds
        if H * W > size:
            raise MapError(
                path,
                f"the header says {H} rows of {W} characters but the file holds only {size} bytes; "
                "the file is truncated or the header is wrong",
                field="height",
            )
        chars = np.empty((H, W), np.uint8)
        first_row_line = lineno + 1
        for r in range(H):
            raw = f.readline(W + 3)
            lineno += 1
            row = raw.rstrip(b"\r\n")
            if not raw:
                raise MapError(
                    path,
                    f"ends after {r} of the {H} rows the header promises; the file "
                    "is truncated or 'height' is wrong",
                    line=lineno,
                )
            if len(row) != W:
                n = f"more than {W}" if len(row) > W else str(len(row))
                raise MapError(
                    path,
                    f"row {r + 1} of the map has {n} characters; 'width' says {W}",
                    line=lineno,
                )
            chars[r] = np.frombuffer(row, np.uint8)
        rest = f.read(4097)
    if rest.strip():
        raise MapError(
            path,
            f"holds more than the {H} rows the header promises; fix 'height' or "
            "remove the extra lines",
            line=lineno + 1,
        )
    legal = np.zeros(256, bool)
    legal[np.frombuffer(MOVINGAI_CHARS.encode(), np.uint8)] = True
    bad = ~legal[chars]
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        ch = chr(chars[r, c])
        raise MapError(
            path,
            f"column {c + 1} holds {ch!r}, which is not a Moving AI map character (one of "
            f"{MOVINGAI_CHARS!r})",
            line=first_row_line + r,
        )
    free_lut = np.zeros(256, bool)
    free_lut[np.frombuffer(passable.encode(), np.uint8)] = True
    terrain = np.ascontiguousarray(chars[::-1])
    obstacle = ~free_lut[terrain]
    terrain.setflags(write=False)
    res = 1.0 if resolution is None else float(resolution)
    org = (0.0, 0.0) if origin is None else tuple(float(v) for v in origin)
    return MapData(
        obstacle,
        resolution=res,
        origin=org,
        source=str(path),  # type: ignore[arg-type]
        meta=dict(
            format="movingai", type=header.get("type", "octile"), passable=passable, terrain=terrain
        ),
    )


def write_movingai(path: str | os.PathLike[str], map_: MapData, *, type_: str = "octile") -> None:
    """Write a Moving AI ``.map``: ``@`` on obstacles, ``.`` elsewhere; top row = last grid row.

    If ``map_.meta["terrain"]`` holds the original characters (a map read by
    :func:`read_movingai`) and they agree with ``map_.obstacle`` under its ``passable`` set, they
    are written back unchanged.
    """
    path = Path(os.fspath(path))
    if not type_.isidentifier():
        raise ValueError(f"type_ must be a single word; got {type_!r}")
    terrain = map_.meta.get("terrain")
    passable = map_.meta.get("passable", ".GS")
    chars = None
    if (
        isinstance(terrain, np.ndarray)
        and terrain.shape == map_.shape
        and terrain.dtype == np.uint8
    ):
        lut = np.zeros(256, bool)
        lut[np.frombuffer(str(passable).encode(), np.uint8)] = True
        if np.array_equal(~lut[terrain], map_.obstacle):
            chars = terrain
    if chars is None:
        chars = np.where(map_.obstacle, ord("@"), ord(".")).astype(np.uint8)
    H, W = map_.shape
    with atomic_write(path, "wb") as f:
        f.write(f"type {type_}\nheight {H}\nwidth {W}\nmap\n".encode("ascii"))
        for r in range(H - 1, -1, -1):
            f.write(chars[r].tobytes() + b"\n")


@dataclass(frozen=True)
class Scenario:
    """One line of a ``.scen``: a start/goal pair.

    Attributes
    ----------
    bucket : int
    map_name : str
        The map file named on the line (relative to the benchmark's root).
    width, height : int
        The map size the scenario was made for.
    start_cell, goal_cell : (int, int)
        Moving AI cell coordinates ``(x, y)``, (0, 0) = upper left.
    optimal_length : float
        Optimal octile path length in **cells**.
    start, goal : (float, float)
        The same points in world coordinates (metres), see the module docstring.
    resolution : float
        Metres per cell used for ``start``/``goal``.
    line : int
        Line number in the file.
    """

    bucket: int
    map_name: str
    width: int
    height: int
    start_cell: tuple[int, int]
    goal_cell: tuple[int, int]
    optimal_length: float
    start: tuple[float, float]
    goal: tuple[float, float]
    resolution: float = 1.0
    line: int = 0

    @property
    def optimal_length_m(self) -> float:
        """Optimal length in metres (``optimal_length · resolution``)."""
        return self.optimal_length * self.resolution


def _cell_to_world(
    x: int, y: int, height: int, res: float, origin: Sequence[float]
) -> tuple[float, float]:
    return (float(origin[0]) + x * res, float(origin[1]) + (height - 1 - y) * res)


def read_scen(
    path: str | os.PathLike[str],
    map_: MapData | None = None,
    *,
    resolution: float | None = None,
    origin: Sequence[float] | None = None,
    max_bytes: int = _MAX_SCEN_BYTES,
) -> tuple[Scenario, ...]:
    """Read a Moving AI ``.scen`` file.

    Parameters
    ----------
    path : path of the ``.scen``
    map_ : MapData, optional
        The map the scenarios belong to: its resolution and origin place the points, and every
        line's width and height must match it.
    resolution, origin : optional
        Used when ``map_`` is None (defaults 1 and (0, 0), as :func:`read_movingai`).
    max_bytes : int
        Largest file accepted (default 256 MiB).

    Raises
    ------
    MapError
        A malformed line (naming it), points outside the stated map size, or a size that does not
        match ``map_``.
    """
    check_options("obstacle", max_bytes, resolution, origin)
    path = Path(os.fspath(path))
    size = regular_file_size(path)
    if size > max_bytes:
        raise MapError(path, f"is {size} bytes, more than max_bytes={max_bytes}; split the file")
    if map_ is not None:
        res, org = map_.resolution, map_.origin
    else:
        res = 1.0 if resolution is None else float(resolution)
        org = (0.0, 0.0) if origin is None else tuple(float(v) for v in origin)
    out: list[Scenario] = []
    with _open(path) as f:
        lineno = 0
        while True:
            raw = f.readline(_MAX_SCEN_LINE + 1)
            if not raw:
                break
            lineno += 1
            if len(raw) > _MAX_SCEN_LINE:
                raise MapError(
                    path,
                    f"line longer than {_MAX_SCEN_LINE} characters; is this a .scen file?",
                    line=lineno,
                )
            line = _text(path, raw, lineno).strip()
            if not line:
                continue
            if lineno == 1 and line.split()[0].lower() == "version":
                parts = line.split()
                try:
                    ok = len(parts) == 2 and math.isfinite(float(parts[1]))
                except ValueError:
                    ok = False
                if not ok:
                    raise MapError(
                        path,
                        f"the first line should be 'version 1'; got {line[:60]!r}",
                        line=1,
                        field="version",
                    )
                continue
            fields = (
                raw.decode("ascii").rstrip("\r\n").split("\t") if "\t" in line else line.split()
            )
            fields = [s.strip() for s in fields]
            if len(fields) != 9:
                raise MapError(
                    path,
                    f"a scenario line has 9 fields (bucket, map, width, height, start x, start y, "
                    f"goal x, goal y, optimal length); this one has {len(fields)}",
                    line=lineno,
                )
            try:
                bucket = int(fields[0])
                w, h, sx, sy, gx, gy = (int(v) for v in fields[2:8])
                opt = float(fields[8])
            except ValueError:
                raise MapError(
                    path,
                    "bucket, width, height and the coordinates must be whole "
                    "numbers and the optimal length a number",
                    line=lineno,
                ) from None
            if w < 1 or h < 1:
                raise MapError(path, f"map size must be positive; got {w} x {h}", line=lineno)
            if not (math.isfinite(opt) and opt >= 0):
                raise MapError(
                    path,
                    f"optimal length must be a finite number >= 0; got {fields[8]!r}",
                    line=lineno,
                )
            for name, x, y in (("start", sx, sy), ("goal", gx, gy)):
                if not (0 <= x < w and 0 <= y < h):
                    raise MapError(
                        path, f"{name} ({x}, {y}) lies outside the {w} x {h} map", line=lineno
                    )
            if map_ is not None and (w, h) != (map_.width, map_.height):
                raise MapError(
                    path,
                    f"the scenario is for a {w} x {h} map but the map {map_.source!r} is "
                    f"{map_.width} x {map_.height}; pair the .scen with its own map",
                    line=lineno,
                )
            out.append(
                Scenario(
                    bucket,
                    fields[1],
                    w,
                    h,
                    (sx, sy),
                    (gx, gy),
                    opt,
                    _cell_to_world(sx, sy, h, res, org),
                    _cell_to_world(gx, gy, h, res, org),
                    float(res),
                    lineno,
                )
            )
    return tuple(out)


def write_scen(
    path: str | os.PathLike[str],
    map_: MapData,
    pairs: Sequence[tuple[Sequence[int], Sequence[int]]],
    *,
    map_name: str,
    optimal_lengths: Sequence[float] | None = None,
    buckets: Sequence[int] | None = None,
) -> None:
    """Write a ``.scen`` for ``map_``.

    Parameters
    ----------
    pairs : sequence of ((start x, start y), (goal x, goal y))
        Moving AI **cell** coordinates, (0, 0) = upper left.
    map_name : str
        The map file named on each line (usually the ``.map``'s file name).
    optimal_lengths : sequence of float, optional
        Optimal lengths in cells (default 0, "unknown").
    buckets : sequence of int, optional
        Default ``floor(optimal_length / 4)``, the benchmark's convention.
    """
    if any(c in map_name for c in "\t\r\n"):
        raise ValueError("map_name must not hold tabs or line breaks")
    n = len(pairs)
    lengths = [0.0] * n if optimal_lengths is None else [float(v) for v in optimal_lengths]
    if len(lengths) != n:
        raise ValueError("optimal_lengths must have one entry per pair")
    bks = [int(v // 4) for v in lengths] if buckets is None else [int(b) for b in buckets]
    H, W = map_.shape
    lines = ["version 1"]
    for (s, g), opt, b in zip(pairs, lengths, bks, strict=True):
        sx, sy = (int(v) for v in s)
        gx, gy = (int(v) for v in g)
        for x, y in ((sx, sy), (gx, gy)):
            if not (0 <= x < W and 0 <= y < H):
                raise ValueError(f"cell ({x}, {y}) lies outside the {W} x {H} map")
        lines.append(f"{b}\t{map_name}\t{W}\t{H}\t{sx}\t{sy}\t{gx}\t{gy}\t{opt:.8f}")
    with atomic_write(path, "w") as f:
        f.write("\n".join(lines) + "\n")


# the .scen → map resolution and goal sharing live in movingai_scen.py (re-exported here)
from .movingai_scen import read_scen_map, scen_map_path, scenarios_to_points  # noqa: E402, F401

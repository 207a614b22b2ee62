"""A small text format for hand-made maps, with goals and starts.

Example (``.txt``)::

    # hjbplan text map: anything after "# " is a comment
    # resolution: 0.5
    # origin: 0.25 0.25
    ##########
    #S...#..1#
    #....#...#
    #.......G#
    ##########

Rules:

* **Top line of the map = top of the map** (largest y); the last line is grid row 0, and
  ``origin`` is the world point (x, y) of the centre of its first cell (default (0, 0)).
  ``resolution`` is metres per character (default 1).
* Cells: ``#`` or ``@`` obstacle, ``.`` free, ``?`` unknown (an obstacle unless
  ``unknown="free"``), ``S`` a start (free), ``G`` a goal with label 1, ``1`` … ``9`` goals with
  that label (``G`` and ``1`` are the same goal).
* A line that starts with ``#`` followed by a space is a comment; the comments
  ``# resolution: R`` and ``# origin: X Y`` set the scale (each at most once). Map rows hold no
  spaces, so a row of walls (``#####``) is never a comment.
* All rows have the same length; trailing spaces are ignored; blank lines are allowed before and
  after the map but not inside it. Tabs are not allowed in rows.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from ..atomic import atomic_write
from .base import DEFAULT_MAX_BYTES, MapData, apply_unknown, check_options, override, read_bounded
from .errors import MapError
from .goals import point_to_index

__all__ = ["read_text", "write_text", "TEXT_CHARS"]

TEXT_CHARS = "#@.?SG123456789"
"""Every character a text-map row may hold."""

_HEADER = re.compile(r"^#\s+([A-Za-z_][A-Za-z_ ]*?)\s*:\s*(.*?)\s*$")
_KEYS = ("resolution", "origin")
_BYTES_PER_CHAR = 8


# Long by design (~130 lines): one pass over the file whose line and field bookkeeping every
# error message names; split, the state would travel between the pieces.
def read_text(
    path: str | os.PathLike[str],
    *,
    unknown: Literal["obstacle", "free"] = "obstacle",
    resolution: float | None = None,
    origin: Sequence[float] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> MapData:
    """Read a hand-made text map (format in the module docstring).

    Returns
    -------
    MapData
        ``goal_labels`` from ``G``/``1``–``9`` (None when there are none), ``starts`` from ``S``
        (world points, in reading order: top line first, left to right), ``unknown`` from ``?``.

    Raises
    ------
    MapError
        Naming the line (and column) of a bad character, a row of the wrong length, a bad header.
    """
    check_options(unknown, max_bytes, resolution, origin)
    path = Path(os.fspath(path))
    raw = read_bounded(
        path, max(1, max_bytes // _BYTES_PER_CHAR), "a text map of this memory budget"
    )
    try:
        text = raw.decode("utf-8-sig")  # a leading byte-order mark is dropped
    except UnicodeDecodeError as e:
        raise MapError(path, f"is not UTF-8 text (byte {e.start}); is this a text map?") from None
    rows: list[tuple[int, str]] = []
    header: dict[str, tuple[int, str]] = {}
    blank_after_rows: int | None = None
    for lineno, line in enumerate(text.split("\n"), start=1):
        line = line.rstrip("\r")
        if line.startswith("# ") or line.startswith("#\t"):
            m = _HEADER.match(line)
            if m:
                key = m.group(1).strip().lower()
                if key in _KEYS:
                    if key in header:
                        raise MapError(
                            path,
                            f"'{key}' is given twice (first on line {header[key][0]})",
                            line=lineno,
                            field=key,
                        )
                    header[key] = (lineno, m.group(2))
                elif difflib.get_close_matches(key, _KEYS, n=1, cutoff=0.75):
                    near = difflib.get_close_matches(key, _KEYS, n=1, cutoff=0.75)[0]
                    raise MapError(
                        path,
                        f"unknown header '{key}'; did you mean '{near}'?",
                        line=lineno,
                        field=key,
                    )
            continue
        row = line.rstrip(" \t")
        if not row:
            if rows and blank_after_rows is None:
                blank_after_rows = lineno
            continue
        if blank_after_rows is not None:
            raise MapError(
                path,
                f"a blank line (line {blank_after_rows}) splits the map; remove it",
                line=blank_after_rows,
            )
        rows.append((lineno, row))
    if not rows:
        raise MapError(path, "holds no map rows; draw the map with '#' (obstacle) and '.' (free)")
    width = len(rows[0][1])
    legal = set(TEXT_CHARS)
    for lineno, row in rows:
        if len(row) != width:
            raise MapError(
                path,
                f"this row has {len(row)} characters but the first row (line "
                f"{rows[0][0]}) has {width}; make all rows equally long",
                line=lineno,
            )
        if not set(row) <= legal:
            col, ch = next((i, c) for i, c in enumerate(row) if c not in legal)
            hint = (
                " (header lines start with '# ', hash and space)"
                if col > 0 and row[0] == "#" and not set(row[1:]) <= legal
                else ""
            )
            raise MapError(
                path,
                f"column {col + 1} holds {ch!r}, which is not a map character "
                f"(one of {TEXT_CHARS!r}){hint}",
                line=lineno,
            )
    chars = np.frombuffer("".join(r for _, r in rows).encode("ascii"), np.uint8)
    chars = chars.reshape(len(rows), width)[::-1]
    # header values
    file_res = 1.0
    if "resolution" in header:
        ln, v = header["resolution"]
        try:
            file_res = float(v)
        except ValueError:
            file_res = math.nan
        if not (math.isfinite(file_res) and file_res > 0):
            raise MapError(
                path,
                f"resolution must be a number > 0 (metres per cell); got {v!r}",
                line=ln,
                field="resolution",
            )
    file_org: tuple[float, float] = (0.0, 0.0)
    if "origin" in header:
        ln, v = header["origin"]
        parts = v.replace(",", " ").split()
        try:
            vals = tuple(float(p) for p in parts)
        except ValueError:
            vals = ()
        if len(vals) != 2 or not all(math.isfinite(p) for p in vals):
            raise MapError(
                path,
                f"origin must be two numbers 'X Y' (metres); got {v!r}",
                line=ln,
                field="origin",
            )
        file_org = vals  # type: ignore[assignment]
    res, org = override(resolution, origin, file_res, file_org)
    c = chars
    occupied = (c == ord("#")) | (c == ord("@"))
    unk = c == ord("?")
    labels = np.zeros(c.shape, np.int32)
    labels[c == ord("G")] = 1
    for k in range(1, 10):
        labels[c == ord(str(k))] = k
    # starts in reading order: top line first
    srows, scols = np.nonzero((c == ord("S"))[::-1])
    H = c.shape[0]
    starts = tuple(
        (org[0] + float(cc) * res, org[1] + float(H - 1 - rr) * res)
        for rr, cc in zip(srows, scols, strict=True)
    )
    return MapData(
        apply_unknown(occupied, unk, unknown),
        resolution=res,
        origin=org,
        unknown=unk if unk.any() else None,
        goal_labels=labels if labels.any() else None,
        starts=starts,
        source=str(path),
        meta=dict(format="text"),
    )


def write_text(path: str | os.PathLike[str], map_: MapData, *, comment: str | None = None) -> None:
    """Write a map in the text format (``#`` obstacle, ``.`` free, ``?`` unknown, goals, ``S``).

    Goals come from ``map_.goal_labels`` (label 1 is written ``G``, 2–9 as digits; labels above 9
    cannot be written), starts from ``map_.starts`` (each must lie on a free cell). The header
    records ``resolution`` and ``origin`` exactly (``repr`` of the floats).
    """
    H, W = map_.shape
    c = np.full(map_.shape, ord("."), np.uint8)
    unk = map_.unknown if map_.unknown is not None else np.zeros(map_.shape, bool)
    c[unk] = ord("?")
    c[map_.obstacle & ~unk] = ord("#")
    if map_.goal_labels is not None:
        gl = map_.goal_labels
        if gl.max() > 9:
            raise ValueError(
                f"the text format holds goal labels 1..9; this map has label {int(gl.max())}"
            )
        c[gl == 1] = ord("G")
        for k in range(2, 10):
            c[gl == k] = ord(str(k))
    for i, s in enumerate(map_.starts):
        r, col = point_to_index(map_, s, name=f"start {i + 1}", require_free=True)
        if map_.goal_labels is not None and map_.goal_labels[r, col] > 0:
            raise ValueError(
                f"start {i + 1} {s} lies on a goal cell; the text format cannot hold both"
            )
        c[r, col] = ord("S")
    lines = []
    if comment:
        lines += [f"# {ln}" for ln in comment.splitlines()]
    lines.append(f"# resolution: {map_.resolution!r}")
    lines.append(f"# origin: {map_.origin[0]!r} {map_.origin[1]!r}")
    for r in range(H - 1, -1, -1):
        lines.append(c[r].tobytes().decode("ascii"))
    with atomic_write(path, "w") as f:
        f.write("\n".join(lines) + "\n")

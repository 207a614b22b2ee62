"""Map formats: read occupancy maps from files into :class:`MapData`, write them back.

Convention (as everywhere in hjbplan): ``obstacle[row, col]`` with **axis 0 = y, row 0 = the
smallest y** (the bottom of the picture), axis 1 = x. Node ``(row, col)`` is the centre of its
cell, at ``origin + (col, row) · resolution`` metres. Image-like files (Nav2, plain images, Moving
AI, text maps) store their top row first; every reader flips it to the last grid row.

* ``.yaml``/``.yml`` + its image — :func:`read_nav2`: ROS map_server / Nav2, exact Nav2 semantics;
* ``.map`` — :func:`read_movingai`: Moving AI grid (``.``, ``G``, ``S`` free; ``@ O T W`` blocked);
* ``.scen`` — :func:`read_map` reads the ``.map`` it names, with its starts and goals;
* ``.png``, ``.pgm``, ``.bmp``, ... — :func:`read_image`: dark pixels are obstacles;
* ``.npy`` / ``.npz`` — :func:`read_npy` / :func:`read_npz`: masks (+ goal, resolution, origin);
* ``.txt`` — :func:`read_text`: hand-made maps with goals and starts.

Every reader raises only :class:`MapError` for a bad file (naming the file and the line or field)
and refuses a map that would need more than ``max_bytes`` (default 2 GiB) before allocating it.
Unknown cells are obstacles unless ``unknown="free"``. Start and goal points in metres are placed
with :func:`point_to_index` and :func:`goal_mask` (errors: :class:`PointError`), and
:meth:`MapData.to_world` builds the :class:`~hjbplan.world.World` the solvers take.

Examples
--------
>>> from hjbplan.maps import read_map, sample_path
>>> m = read_map(sample_path("office.yaml"))
>>> w = m.to_world([(4.0, 2.5, 0.3)])          # a goal disc of radius 0.3 m at (4, 2.5)
>>> w.spacing == m.resolution
True
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from .base import DEFAULT_MAX_BYTES, MapData, regular_file_size
from .errors import MapError, PointError
from .goals import Goal, goal_mask, point_to_index
from .image import IMAGE_SUFFIXES, read_image, write_image
from .movingai import (
    Scenario,
    read_movingai,
    read_scen,
    read_scen_map,
    scenarios_to_points,  # noqa: F401 - public name
    write_movingai,
    write_scen,
)
from .nav2 import nav2_occupancy, read_nav2, read_nav2_yaml, write_nav2
from .npy import read_npy, read_npz, write_npy, write_npz
from .text import read_text, write_text

__all__ = [
    "MapData",
    "Goal",
    "Scenario",
    "MapError",
    "PointError",
    "DEFAULT_MAX_BYTES",
    "FORMATS",
    "read_map",
    "write_map",
    "map_format",
    "goal_mask",
    "point_to_index",
    "read_nav2",
    "read_nav2_yaml",
    "nav2_occupancy",
    "write_nav2",
    "read_movingai",
    "write_movingai",
    "read_scen",
    "write_scen",
    "read_image",
    "write_image",
    "read_npy",
    "read_npz",
    "write_npy",
    "write_npz",
    "read_text",
    "write_text",
    "sample_path",
    "sample_names",
]

MapFormat = Literal["nav2", "movingai", "scen", "image", "npy", "npz", "text"]

FORMATS: dict[str, str] = {
    ".yaml": "nav2",
    ".yml": "nav2",
    ".map": "movingai",
    ".scen": "scen",
    **{s: "image" for s in IMAGE_SUFFIXES},
    ".npy": "npy",
    ".npz": "npz",
    ".txt": "text",
}
"""File suffix (lower case) → format name used by :func:`read_map` and :func:`write_map`."""


def _read_scen_map(path: str | os.PathLike[str], **options: Any) -> MapData:
    """Read a ``.scen`` together with the ``.map`` it names: starts/goals from its lines."""
    return read_scen_map(path, **options)


_READERS: dict[str, Callable[..., MapData]] = {
    "nav2": read_nav2,
    "movingai": read_movingai,
    "scen": _read_scen_map,
    "image": read_image,
    "npy": read_npy,
    "npz": read_npz,
    "text": read_text,
}

_WRITERS: dict[str, Callable[..., Any]] = {
    "nav2": write_nav2,
    "movingai": write_movingai,
    "image": write_image,
    "npy": write_npy,
    "npz": write_npz,
    "text": write_text,
}


def map_format(path: str | os.PathLike[str], format: str | None = None) -> str:
    """The format name for ``path`` (from its suffix unless ``format`` is given)."""
    if format is not None:
        if format not in _READERS:
            raise ValueError(f"format must be one of {sorted(_READERS)}; got {format!r}")
        return format
    suffix = Path(os.fspath(path)).suffix.lower()
    fmt = FORMATS.get(suffix)
    if fmt is None:
        raise MapError(
            path,
            f"the file suffix {suffix or '(none)'!r} is not a known map format; use one of "
            f"{', '.join(sorted(FORMATS))}, or name the format (format='nav2', 'movingai', "
            "'image', 'npy', 'npz', 'text')",
        )
    return fmt


def _options_for(fn: Callable[..., Any], fmt: str, options: dict[str, Any]) -> None:
    target = read_movingai if fn is _read_scen_map else fn
    params = inspect.signature(target).parameters
    allowed = [n for n, p in params.items() if p.kind is p.KEYWORD_ONLY]
    bad = [k for k in options if k not in allowed]
    if bad:
        raise TypeError(f"option(s) {bad} do not apply to {fmt} maps; they take {allowed}")


def read_map(path: str | os.PathLike[str], *, format: str | None = None, **options: Any) -> MapData:
    """Read any supported map file, choosing the reader from the suffix.

    Parameters
    ----------
    path : str or os.PathLike
    format : {"nav2", "movingai", "scen", "image", "npy", "npz", "text"}, optional
        Override the suffix.
    **options
        Passed to the reader. Every reader takes ``unknown`` ("obstacle" default, or "free"),
        ``max_bytes`` (default 2 GiB), ``resolution`` and ``origin`` (metres; override the file).
        Nav2 also takes ``lethal_threshold`` and ``allow_yaw``; Moving AI (and ``.scen``)
        ``passable``; images ``threshold`` and ``negate``.

    Raises
    ------
    MapError
        The file is missing, unreadable or invalid (message names the file and line/field).
    TypeError
        An option that the format does not take.
    ValueError
        An invalid option value.
    """
    fmt = map_format(path, format)
    fn = _READERS[fmt]
    _options_for(fn, fmt, options)
    regular_file_size(Path(os.fspath(path)))
    return fn(path, **options)


def write_map(
    path: str | os.PathLike[str], map_: MapData, *, format: str | None = None, **options: Any
) -> None:
    """Write a map in the format of the suffix (``.yaml`` writes YAML + PGM). Atomic per file."""
    fmt = map_format(path, format) if format is None else format
    if fmt not in _WRITERS:
        raise ValueError(f"cannot write format {fmt!r}; writable: {sorted(_WRITERS)}")
    _WRITERS[fmt](path, map_, **options)


_SAMPLES = Path(__file__).resolve().parent.parent / "data" / "maps"


def sample_names() -> list[str]:
    """File names of the sample maps shipped in ``hjbplan/data/maps``."""
    return sorted(p.name for p in _SAMPLES.iterdir() if p.is_file() and p.suffix.lower() in FORMATS)


def sample_path(name: str) -> Path:
    """Path of a shipped sample map, e.g. ``sample_path("office.yaml")``."""
    p = _SAMPLES / name
    if Path(name).name != name or not p.is_file():
        raise FileNotFoundError(f"no sample map {name!r}; the samples are {sample_names()}")
    return p

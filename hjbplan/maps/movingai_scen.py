"""A ``.scen`` with its map: which ``.map`` a scenario file names (only its base name, next to
the .scen), and the scenarios' goals (shared goal cells share one goal, marked without a map
scan). Re-exported by :mod:`hjbplan.maps.movingai`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .base import MapData, regular_file_size
from .errors import MapError
from .goals import Goal

if TYPE_CHECKING:
    from . import movingai as _mai

__all__ = ["read_scen_map", "scen_map_path", "scenarios_to_points"]


def _movingai():
    from . import movingai  # imported here: movingai re-exports this module's names

    return movingai


def scenarios_to_points(
    scens: Sequence[_mai.Scenario],
) -> tuple[tuple[tuple[float, float], ...], tuple[Goal, ...]]:
    """Starts and goals of scenarios as MapData fields.

    ``starts[i]`` is scenario i's start. Scenarios that share a goal cell share one goal: the
    goals are the distinct goal cells in order of first appearance, labelled 1, 2, ..., so
    ``goals[label - 1]`` is the goal of every scenario with that cell. Linear in the number of
    lines (a dictionary of cells, no map scan).
    """
    starts = tuple(s.start for s in scens)
    seen: dict[tuple[int, int], Goal] = {}
    for s in scens:
        key = tuple(s.goal_cell)
        if key not in seen:
            seen[key] = Goal(s.goal[0], s.goal[1], label=len(seen) + 1)
    return starts, tuple(seen.values())


def _first_map_name(scen: Path) -> str:
    """The map column of the first scenario line (the rest of the file is not read here)."""
    _mai = _movingai()
    regular_file_size(scen)
    with _mai._open(scen) as f:
        for lineno in range(1, 1_000_000):
            raw = f.readline(_mai._MAX_SCEN_LINE + 1)
            if not raw:
                break
            line = _mai._text(scen, raw, lineno).strip()
            if not line or (lineno == 1 and line.split()[0].lower() == "version"):
                continue
            fields = line.split("\t") if "\t" in line else line.split()
            if len(fields) != 9:
                raise MapError(scen, f"a scenario line has 9 fields; this one has {len(fields)}",
                               line=lineno)
            return fields[1].strip()
    raise MapError(
        scen, "holds no scenario lines; add lines 'bucket map width height sx sy gx gy length'")


def scen_map_path(scen: str | os.PathLike[str], name: str | None = None) -> Path:
    """The ``.map`` a ``.scen`` names: **only its base name, next to the .scen**.

    The map column of a ``.scen`` is a path relative to the benchmark's root (or, in a hostile
    file, an absolute path or one with ``..``); it is never opened as given. Of the name only
    the last component (``/`` or ``\\`` separated) is used, in the .scen's folder; a
    ``NAME.map.scen`` also finds ``NAME.map`` beside it.

    Parameters
    ----------
    scen : path of the ``.scen``
    name : the map column (default: read from the file's first scenario line)

    Raises
    ------
    MapError
        No scenario line, or no such map file next to the .scen.
    """
    scen = Path(os.fspath(scen))
    if name is None:
        name = _first_map_name(scen)
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    candidates = []
    if base not in ("", ".", ".."):
        candidates.append(scen.parent / base)
    if scen.name.endswith(".map.scen"):
        candidates.append(scen.with_name(scen.name[: -len(".scen")]))
    for c in candidates:
        if c.is_file():
            return c
    raise MapError(
        scen,
        f"names the map {name[:80]!r}, which was not found next to it (only its base name is "
        f"looked for beside the .scen: {', '.join(repr(c.name) for c in candidates) or 'none'}); "
        "put the .map beside the .scen, or give it with --map",
    )


def read_scen_map(path: str | os.PathLike[str], map_path: str | os.PathLike[str] | None = None,
                  **options: Any) -> MapData:
    """Read a ``.scen`` and its map (:func:`scen_map_path`, or ``map_path``): the map with the
    scenarios' starts and (shared) goals, ``meta["scenarios"]`` the scenarios.

    A map file that fails to read is reported by its name and line only: nothing of its content
    is quoted (it may not be a map at all).
    """
    _mai = _movingai()
    path = Path(os.fspath(path))
    mp = scen_map_path(path) if map_path is None else Path(os.fspath(map_path))
    try:
        m = _mai.read_movingai(mp, **options)
    except MapError as e:
        where = f" (line {e.line})" if e.line else ""
        raise MapError(
            path, f"names the map {mp.name!r}, which is not a valid Moving AI map{where}; give the "
            "right map with --map") from None
    scens = _mai.read_scen(path, m)
    starts, goals = scenarios_to_points(scens)
    # the goal cells marked directly (one cell per distinct goal): no map scan per goal
    labels = np.zeros(m.shape, np.int32)
    first: dict[tuple[int, int], _mai.Scenario] = {}
    for s in scens:
        first.setdefault(tuple(s.goal_cell), s)
    for k, (cell, s) in enumerate(first.items(), start=1):
        rc = (m.height - 1 - cell[1], cell[0])
        if m.obstacle[rc]:
            raise MapError(path, f"the goal {cell} lies on an obstacle cell of {mp.name!r}",
                           line=s.line)
        labels[rc] = k
    meta = dict(m.meta)
    meta.update(scen=str(path), scenarios=scens)
    return m.replace(starts=starts, goals=goals, goal_labels=labels, meta=meta)

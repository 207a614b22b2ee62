"""Generate the sample maps shipped with hjbplan (all drawn by this script; no third-party maps).

Run from the repository root::

    python scripts/make_samples.py            # rewrites hjbplan/data/maps/
    python scripts/make_samples.py OUTDIR     # writes them into OUTDIR

Files (one office floor plan, 128 x 88 cells at 0.05 m = 6.4 m x 4.4 m, in every format):

* ``office.yaml`` + ``office.pgm`` — Nav2 / ROS map_server (trinary; a band of unknown cells
  around the outer walls, as a SLAM map has);
* ``office.map`` + ``office.map.scen`` — Moving AI grid (walls ``@``, the pillar ``T``, unknown
  as ``@``) and scenarios with their optimal octile lengths;
* ``office.png`` — a plain image (black walls, transparent unknown);
* ``office.npz`` — masks with goal labels, starts, resolution and origin;
* ``office.txt`` — the text format with a start ``S`` and goals ``G`` (1) and ``2``;
* ``corridor.txt`` — a tiny 24 x 10 hand-made map for quick tests and examples.

The output is deterministic: running the script twice gives the same files.
"""

from __future__ import annotations

import heapq
import math
import sys
from pathlib import Path

import numpy as np

from hjbplan.maps import (
    MapData,
    write_image,
    write_movingai,
    write_nav2,
    write_npz,
    write_scen,
    write_text,
)

RES = 0.05
H, W = 88, 128
BAND = 4  # unknown cells outside the outer walls
YAML_CORNER = (-0.2, -0.2)  # Nav2 origin: lower-left corner of the lower-left cell


def office() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Obstacle mask, unknown mask and pillar mask of the office (row 0 = smallest y)."""
    ob = np.zeros((H, W), bool)
    unk = np.zeros((H, W), bool)
    unk[:BAND, :] = unk[-BAND:, :] = True
    unk[:, :BAND] = unk[:, -BAND:] = True
    b = BAND
    # outer walls, 2 cells thick
    ob[b : b + 2, b : W - b] = ob[H - b - 2 : H - b, b : W - b] = True
    ob[b : H - b, b : b + 2] = ob[b : H - b, W - b - 2 : W - b] = True
    # the wall between the rooms (top) and the open area (bottom), with three doors
    ob[54:56, b : W - b] = True
    for x0 in (18, 58, 98):
        ob[54:56, x0 : x0 + 12] = False
    # walls between the three rooms
    for x0 in (44, 84):
        ob[54 : H - b, x0 : x0 + 2] = True
    # desks in the open area and a cupboard in the left room
    ob[18:28, 22:48] = True
    ob[18:28, 76:102] = True
    ob[68:78, 10:18] = True
    # a round pillar
    yy, xx = np.mgrid[0:H, 0:W]
    pillar = (yy - 38) ** 2 + (xx - 64) ** 2 <= 4.5**2
    ob |= pillar
    return ob, unk, pillar


# cells (row, col) of the start and the goals, row 0 = bottom
START = (12, 12)
GOAL1 = (72, 106)  # right room
GOAL2 = (72, 30)  # left room


def octile_lengths(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Moving AI optimal lengths (8-connected, diagonal √2, no corner cutting) from ``start``."""
    dist = np.full(free.shape, np.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    moves = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr, dc in moves:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < free.shape[0] and 0 <= cc < free.shape[1]) or not free[rr, cc]:
                continue
            if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                continue
            nd = d + (math.sqrt(2.0) if dr and dc else 1.0)
            if nd < dist[rr, cc]:
                dist[rr, cc] = nd
                heapq.heappush(heap, (nd, (rr, cc)))
    return dist


def corridor() -> MapData:
    """A tiny 24 x 10 map: a corridor with a wall stub; start left, goal right."""
    ob = np.zeros((10, 24), bool)
    ob[0, :] = ob[-1, :] = ob[:, 0] = ob[:, -1] = True
    ob[1:6, 11:13] = True
    labels = np.zeros_like(ob, dtype=np.int32)
    labels[4:6, 20:22] = 1
    return MapData(
        ob,
        resolution=0.25,
        origin=(0.125, 0.125),
        goal_labels=labels,
        starts=((0.125 + 3 * 0.25, 0.125 + 4 * 0.25),),
    )


def main(outdir: Path | None = None) -> list[Path]:
    out = (Path(__file__).resolve().parent.parent / "hjbplan" / "data" / "maps" if outdir is None
           else Path(outdir))
    out.mkdir(parents=True, exist_ok=True)
    ob, unk, pillar = office()
    origin = (YAML_CORNER[0] + RES / 2, YAML_CORNER[1] + RES / 2)
    labels = np.zeros((H, W), np.int32)
    labels[GOAL1] = 1
    labels[GOAL2] = 2
    start_xy = (origin[0] + START[1] * RES, origin[1] + START[0] * RES)
    full = MapData(
        ob | unk, resolution=RES, origin=origin, unknown=unk, goal_labels=labels, starts=(start_xy,)
    )
    written = []
    write_nav2(out / "office.yaml", full)
    written += [out / "office.yaml", out / "office.pgm"]
    write_image(out / "office.png", full)
    write_npz(out / "office.npz", full)
    # the text header shows the origin as a short decimal (1 ulp from the YAML's corner + r/2)
    write_text(
        out / "office.txt",
        full.replace(origin=(-0.175, -0.175)),
        comment=(
            "hjbplan sample: an office floor plan, 0.05 m per cell (made by make_samples.py)\n"
            "'#' wall, '?' unknown, '.' free, 'S' start,\n"
            "'G' goal 1 (right room), '2' goal 2 (left room)"
        ),
    )
    written += [out / "office.png", out / "office.npz", out / "office.txt"]
    # Moving AI: walls '@', the pillar as trees 'T', unknown '@'
    terrain = np.where(ob | unk, ord("@"), ord(".")).astype(np.uint8)
    terrain[pillar] = ord("T")
    mai = MapData(ob | unk, meta=dict(terrain=terrain, passable=".GS"))
    write_movingai(out / "office.map", mai)
    free = ~(ob | unk)

    def cell(rc: tuple[int, int]) -> tuple[int, int]:  # grid (row, col) -> Moving AI (x, y)
        return rc[1], H - 1 - rc[0]

    pairs, lengths = [], []
    for s, g in ((START, GOAL1), (START, GOAL2), (GOAL2, GOAL1), ((40, 40), (40, 90))):
        d = octile_lengths(free, s)[g]
        pairs.append((cell(s), cell(g)))
        lengths.append(float(d))
    write_scen(out / "office.map.scen", mai, pairs, map_name="office.map", optimal_lengths=lengths)
    written += [out / "office.map", out / "office.map.scen"]
    write_text(
        out / "corridor.txt",
        corridor(),
        comment=(
            "hjbplan sample: a corridor with a wall stub, 0.25 m per cell (made by make_samples.py)"
        ),
    )
    written.append(out / "corridor.txt")
    return written


if __name__ == "__main__":
    for p in main(Path(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(p)

"""Moving AI .map grids and .scen scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from hjbplan.maps import (
    MapData,
    MapError,
    point_to_index,
    read_map,
    read_movingai,
    read_scen,
    sample_path,
    write_movingai,
    write_scen,
)

SMALL = "type octile\nheight 3\nwidth 5\nmap\n@.GTS\nW.O..\n.....\n"


def test_characters_and_row_flip(tmp_path):
    p = tmp_path / "a.map"
    p.write_text(SMALL)
    m = read_map(p)
    assert m.shape == (3, 5)
    # the file's first row is the last grid row (largest y)
    assert m.obstacle[2].tolist() == [True, False, False, True, False]  # @ . G T S  (S free)
    assert m.obstacle[1].tolist() == [True, False, True, False, False]  # W blocked, O blocked
    assert not m.obstacle[0].any()
    assert m.meta["type"] == "octile" and m.meta["terrain"][2].tobytes() == b"@.GTS"
    # passable override: water becomes free, swamp blocked
    m2 = read_map(p, passable=".GW")
    assert m2.obstacle[2].tolist() == [True, False, False, True, True]
    assert m2.obstacle[1].tolist() == [False, False, True, False, False]


def test_header_variants_crlf_and_order(tmp_path):
    p = tmp_path / "a.map"
    p.write_bytes(b"type octile\r\nwidth 2\r\nheight 2\r\nmap\r\n.@\r\n..")  # no final newline
    m = read_map(p)
    assert m.obstacle.tolist() == [[False, False], [False, True]]


def test_world_coordinates_of_moving_ai_cells(tmp_path):
    p = tmp_path / "a.map"
    p.write_text(SMALL)
    m = read_movingai(p, resolution=0.5, origin=(10.0, 20.0))
    # Moving AI cell (x=3, y=0) is the T in the first line: grid (row 2, col 3)
    x, y = 10.0 + 3 * 0.5, 20.0 + (3 - 1 - 0) * 0.5
    assert point_to_index(m, (x, y)) == (2, 3) and m.obstacle[2, 3]


@pytest.mark.parametrize(
    "text, match, line",
    [
        ("type octile\nheight 3\nmap\n...\n", "no 'width'", None),
        ("type octile\nheight x\nwidth 3\nmap\n", "whole number", 2),
        ("type octile\nheight -3\nwidth 3\nmap\n", "at least 1", 2),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n", "the file holds only|ends after", None),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n..\n", "has 2 characters", 6),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n....\n", "more than 3", 6),
        ("type octile\nheight 1\nwidth 3\nmap\n...\n...\n", "more than the 1 rows", 6),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n", "column 2 holds 'x'", 6),
        ("type octile\nheight 2\nheight 2\nwidth 3\nmap\n", "twice", 3),
        ("hello\n", "unexpected header line", 1),
        ("type octile\nheight 2\nwidth 3\n", "ends before the 'map' line", 4),
        ("type octile\nheight 99999999\nwidth 99999999\nmap\n", "needs about .* budget", 2),
        ("t" * 1000 + "\n", "longer than 256", 1),
    ],
)
def test_bad_maps_name_the_line(tmp_path, text, match, line):
    p = tmp_path / "bad.map"
    p.write_text(text)
    with pytest.raises(MapError, match=match) as e:
        read_map(p)
    assert "bad.map" in str(e.value)
    if line is not None:
        assert e.value.line == line


def test_budget_is_checked_before_rows_are_read(tmp_path):
    p = tmp_path / "a.map"
    p.write_text("type octile\nheight 100\nwidth 100\nmap\n" + ("." * 100 + "\n") * 100)
    assert read_map(p).shape == (100, 100)
    with pytest.raises(MapError, match="needs about 39.1 KiB"):
        read_map(p, max_bytes=10_000)


def test_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    ob = rng.random((7, 11)) < 0.4
    write_movingai(tmp_path / "r.map", MapData(ob))
    lines = (tmp_path / "r.map").read_text().splitlines()
    assert lines[:4] == ["type octile", "height 7", "width 11", "map"]
    assert lines[4] == "".join("@" if b else "." for b in ob[-1])  # top line = last grid row
    np.testing.assert_array_equal(read_map(tmp_path / "r.map").obstacle, ob)
    # a map read from a file keeps its characters (T, S, W) when written back
    (tmp_path / "a.map").write_text(SMALL)
    write_movingai(tmp_path / "b.map", read_map(tmp_path / "a.map"))
    assert (tmp_path / "b.map").read_text() == SMALL


def test_scen_points_in_world_coordinates(tmp_path):
    (tmp_path / "a.map").write_text(SMALL)
    (tmp_path / "a.map.scen").write_text(
        "version 1\n0\ta.map\t5\t3\t1\t0\t4\t2\t3.41421356\n1\ta.map\t5\t3\t0\t2\t1\t1\t1.5\n"
    )
    m = read_movingai(tmp_path / "a.map", resolution=2.0, origin=(1.0, 1.0))
    s = read_scen(tmp_path / "a.map.scen", m)
    assert len(s) == 2
    assert s[0].start_cell == (1, 0) and s[0].goal_cell == (4, 2)
    assert s[0].start == (1.0 + 1 * 2.0, 1.0 + 2 * 2.0)  # y = 0 is the top row (grid row 2)
    assert s[0].goal == (1.0 + 4 * 2.0, 1.0 + 0 * 2.0)
    assert s[0].optimal_length == pytest.approx(3.41421356)
    assert s[0].optimal_length_m == pytest.approx(2 * 3.41421356)
    # read_map on the .scen: the map it names, with starts[i] paired with goals[i]
    mm = read_map(tmp_path / "a.map.scen")
    assert mm.starts == ((1.0, 2.0), (0.0, 0.0))
    assert [(g.x, g.y) for g in mm.goals] == [(4.0, 0.0), (1.0, 1.0)]
    assert mm.meta["scenarios"][1].bucket == 1


@pytest.mark.parametrize(
    "line, match",
    [
        ("0\ta.map\t5\t3\t1\t0\t4\t2", "9 fields"),
        ("0\ta.map\t5\t3\t1\t0\t5\t2\t1.0", r"goal \(5, 2\) lies outside"),
        ("0\ta.map\t5\t3\t-1\t0\t4\t2\t1.0", "start"),
        ("0\ta.map\t5\t3\t1\t0\t4\t2\tnan", "finite"),
        ("0\ta.map\t5\tx\t1\t0\t4\t2\t1.0", "whole numbers"),
        ("0\ta.map\t6\t3\t1\t0\t4\t2\t1.0", "6 x 3 map"),
    ],
)
def test_bad_scen_lines(tmp_path, line, match):
    (tmp_path / "a.map").write_text(SMALL)
    (tmp_path / "a.map.scen").write_text("version 1\n" + line + "\n")
    with pytest.raises(MapError, match=match) as e:
        read_map(tmp_path / "a.map.scen")
    assert e.value.line == 2 and "a.map.scen" in str(e.value)


def test_scen_without_its_map(tmp_path):
    (tmp_path / "x.scen").write_text("version 1\n0\tmaps/none.map\t5\t3\t1\t0\t4\t2\t1\n")
    with pytest.raises(MapError, match="not found next to it"):
        read_map(tmp_path / "x.scen")


def test_write_scen_round_trip(tmp_path):
    m = MapData(np.zeros((4, 6), bool))
    write_scen(
        tmp_path / "s.scen",
        m,
        [((0, 0), (5, 3)), ((2, 1), (3, 1))],
        map_name="m.map",
        optimal_lengths=[6.2, 1.0],
    )
    s = read_scen(tmp_path / "s.scen", m)
    assert [(x.start_cell, x.goal_cell, x.optimal_length, x.bucket) for x in s] == [
        ((0, 0), (5, 3), 6.2, 1),
        ((2, 1), (3, 1), 1.0, 0),
    ]


def octile_reference(free, start):
    """Optimal Moving AI lengths via scipy's Dijkstra on an explicit 8-neighbour graph."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == dc == 0:
                continue
            for r in range(h):
                for c in range(w):
                    rr, cc = r + dr, c + dc
                    if not (0 <= rr < h and 0 <= cc < w) or not (free[r, c] and free[rr, cc]):
                        continue
                    if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                        continue  # no corner cutting
                    rows.append(idx[r, c])
                    cols.append(idx[rr, cc])
                    vals.append(math.sqrt(2) if dr and dc else 1.0)
    g = coo_matrix((vals, (rows, cols)), shape=(h * w, h * w)).tocsr()
    return dijkstra(g, indices=idx[start]).reshape(h, w)


def test_sample_scenarios_hold_true_optimal_lengths():
    m = read_map(sample_path("office.map.scen"))
    free = ~m.obstacle
    for s in m.meta["scenarios"]:
        start = (m.height - 1 - s.start_cell[1], s.start_cell[0])
        goal = (m.height - 1 - s.goal_cell[1], s.goal_cell[0])
        d = octile_reference(free, start)[goal]
        assert s.optimal_length == pytest.approx(d, abs=1e-7)
        assert free[start] and free[goal]

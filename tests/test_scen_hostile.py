"""Hostile and large ``.scen`` files (issue 11 items 3, 8, 9), generated in tmp_path: a
200,000-line scenario file is read without a map scan per goal; a map column that is an
absolute path or climbs with ``..`` only ever reads its base name next to the .scen and never
prints another file's contents; scenarios that share a goal cell share one goal."""

from __future__ import annotations

import numpy as np
import pytest

import hjbplan.maps.base as maps_base
from hjbplan.cli import main
from hjbplan.maps import MapData, read_map, write_movingai
from hjbplan.maps.errors import MapError
from hjbplan.maps.movingai import read_scen, scen_map_path, scenarios_to_points

SECRET = "root:x:0:0:TOP-SECRET-LINE"


def _scen_lines(map_name, W, H, cells):
    return "version 1\n" + "".join(
        f"0\t{map_name}\t{W}\t{H}\t{sx}\t{sy}\t{gx}\t{gy}\t1.0\n" for sx, sy, gx, gy in cells)


def test_200000_line_scen_on_1024_map_needs_no_map_scan_per_goal(tmp_path, monkeypatch):
    n, lines = 1024, 200_000
    write_movingai(tmp_path / "big.map", MapData(np.zeros((n, n), bool)))
    rng = np.random.default_rng(0)
    c = rng.integers(0, n, size=(lines, 4))
    (tmp_path / "big.map.scen").write_text(_scen_lines("big.map", n, n, c.tolist()))

    def no_scan(*a, **k):  # the per-goal rasteriser scans the whole map: it must not run
        raise AssertionError("goal_mask called for a .scen")

    monkeypatch.setattr(maps_base, "goal_mask", no_scan)
    m = read_map(tmp_path / "big.map.scen")
    cells = {(int(gx), int(gy)) for _, _, gx, gy in c}
    assert len(m.goals) == len(cells) and len(m.starts) == lines
    lab = m.goal_labels
    assert int((lab > 0).sum()) == len(cells)
    # every scenario's goal cell carries the label of its goal (rows of MapData count from the bottom)
    g = m.goals
    k = [lab[n - 1 - gy, gx] for _, _, gx, gy in c[:1000]]
    for (_, _, gx, gy), label in zip(c[:1000], k, strict=True):
        assert (g[label - 1].x, g[label - 1].y) == (gx, n - 1 - gy)


@pytest.mark.parametrize(
    "column", ["ABS", "../secret/passwd", "..\\secret\\passwd", "sub/../../secret/passwd"])
def test_map_column_reads_only_the_base_name_next_to_the_scen(tmp_path, capsys, column):
    secret = tmp_path / "secret" / "passwd"
    secret.parent.mkdir()
    secret.write_text(SECRET + "\n")
    here = tmp_path / "scens"
    here.mkdir()
    name = str(secret) if column == "ABS" else column
    scen = here / "x.scen"
    scen.write_text(_scen_lines(name, 8, 8, [(1, 1, 5, 5)]))
    code = main(["plan", str(scen), "--start", "1,6", "--out", str(tmp_path / "p.csv")])
    err = capsys.readouterr().err
    assert code == 3
    assert "TOP-SECRET" not in err and "root:x" not in err
    assert "base name" in err and "'passwd'" in err
    with pytest.raises(MapError, match="base name"):
        scen_map_path(scen)
    # the base name next to the .scen is read — and if it is not a map, nothing of it is quoted
    (here / "passwd").write_text(SECRET + "\n")
    assert scen_map_path(scen) == here / "passwd"
    code = main(["plan", str(scen), "--start", "1,6", "--out", str(tmp_path / "p.csv")])
    err = capsys.readouterr().err
    assert code == 3 and "TOP-SECRET" not in err and "not a valid Moving AI map" in err
    assert not (tmp_path / "p.csv").exists()


def test_shared_goal_cells_share_one_goal(tmp_path):
    write_movingai(tmp_path / "m.map", MapData(np.zeros((6, 9), bool)))
    cells = [(0, 0, 8, 5), (1, 0, 2, 2), (3, 3, 8, 5), (4, 0, 8, 5), (0, 5, 2, 2)]
    (tmp_path / "m.map.scen").write_text(_scen_lines("m.map", 9, 6, cells))
    scens = read_scen(tmp_path / "m.map.scen")
    starts, goals = scenarios_to_points(scens)
    assert len(starts) == 5
    assert [(g.x, g.y, g.label) for g in goals] == [(8.0, 0.0, 1), (2.0, 3.0, 2)]
    w = read_map(tmp_path / "m.map.scen").to_world()
    assert int(w.goal.sum()) == 2


def test_shipped_office_scen_plans_without_goal(tmp_path, capsys):
    from importlib.resources import files

    scen = files("hjbplan") / "data" / "maps" / "office.map.scen"
    out = tmp_path / "p.csv"
    assert main(["plan", str(scen), "--start", "12,12", "--out", str(out)]) == 0
    assert "goal" in capsys.readouterr().err
    m = read_map(str(scen))
    assert len(m.goals) == 3 and len(m.starts) == 4  # lines 1 and 3 share the goal (106, 15)

"""``hjbplan scen`` (issue 10): the CSV contract, --limit selection, --resume after a kill, and a
2-worker local Dask cluster giving the same rows as the in-process run. Maps are generated here."""

from __future__ import annotations

import csv
import heapq
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from hjbplan.cli import main
from hjbplan.experiments import scen as S
from hjbplan.maps import MapData, write_movingai, write_scen

HEADER = ("index,bucket,map,start_x,start_y,goal_x,goal_y,optimal_length,length,outcome,solve_s,"
          "path_s")


def octile(free_rows_top: np.ndarray, start, goal) -> float:
    """Independent 8-connected octile distance (diagonal √2, no corner cutting); cells (x, y)
    with y from the top, ``free_rows_top[y, x]``."""
    H, W = free_rows_top.shape
    dist = {start: 0.0}
    pq = [(0.0, start)]
    while pq:
        d, (x, y) = heapq.heappop(pq)
        if (x, y) == goal:
            return d
        if d > dist[(x, y)]:
            continue
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                nx, ny = x + dx, y + dy
                if (dx, dy) == (0, 0) or not (0 <= nx < W and 0 <= ny < H) or not free_rows_top[ny, nx]:
                    continue
                if dx and dy and not (free_rows_top[y, nx] and free_rows_top[ny, x]):
                    continue
                nd = d + (math.sqrt(2.0) if dx and dy else 1.0)
                if nd < dist.get((nx, ny), math.inf):
                    dist[(nx, ny)] = nd
                    heapq.heappush(pq, (nd, (nx, ny)))
    return math.inf


def make_pair(folder, *, n=24, goals=4, per_goal=3, seed=0, walled=True, name="test.map"):
    """A .map with two walls (and a walled-off pocket) and a .scen whose problems share goals;
    returns (scen path, list of problems as (start, goal, optimal) with y from the top)."""
    rng = np.random.default_rng(seed)
    top = np.ones((n, n), bool)  # free, rows from the top
    top[n // 3, : 2 * n // 3] = False
    top[2 * n // 3, n // 3:] = False
    if walled:
        top[0:3, n - 3] = False
        top[2, n - 3:] = False  # cells (n-2.., 0..1) walled off
    free_cells = [(x, y) for y in range(n) for x in range(n) if top[y, x]
                  and not (walled and x >= n - 2 and y <= 1)]
    pairs, lengths = [], []
    for _ in range(goals):
        g = free_cells[rng.integers(len(free_cells))]
        for _ in range(per_goal):
            s = free_cells[rng.integers(len(free_cells))]
            pairs.append((s, g))
            lengths.append(octile(top, s, g))
    if walled:  # one problem that starts in the pocket: no path
        pairs.append(((n - 1, 0), pairs[0][1]))
        lengths.append(0.0)
    m = MapData(~top[::-1])  # obstacle mask, rows counted from the bottom
    write_movingai(folder / name, m)
    scen = folder / (name + ".scen")
    write_scen(scen, m, pairs, map_name="maps/somewhere/" + name, optimal_lengths=lengths)
    return scen, [(s, g, o) for (s, g), o in zip(pairs, lengths, strict=True)]


def _rows(path):
    with open(path, newline="") as f:
        r = list(csv.reader(f))
    assert ",".join(r[0]) == HEADER
    return r[1:]


def test_csv_contract(tmp_path, capsys):
    scen, probs = make_pair(tmp_path)
    out = tmp_path / "r.csv"
    assert main(["-q", "scen", str(scen), "--out", str(out), "--plot", str(tmp_path / "f.png")]) == 0
    rows = _rows(out)
    assert len(rows) == len(probs)
    by_index = {int(r[0]): r for r in rows}
    assert sorted(by_index) == list(range(len(probs)))
    solves = {}
    for i, (s, g, opt) in enumerate(probs):
        r = by_index[i]
        assert r[2] == "maps/somewhere/test.map"
        assert (int(r[3]), int(r[4]), int(r[5]), int(r[6])) == (*s, *g)
        assert float(r[7]) == pytest.approx(opt, abs=1e-7)
        assert r[9] in ("goal", "obstacle", "stalled", "flat", "max_length", "unreachable")
        solves.setdefault(g, set()).add(r[10])
        if i == len(probs) - 1:  # the walled-off start
            assert r[9] == "unreachable" and r[8] == ""
            continue
        assert r[9] == "goal", r
        if opt >= 5:  # any-angle paths are at most a few per cent shorter than octile ones
            assert 0.9 <= float(r[8]) / opt <= 1.05, r
        elif s == g:
            assert float(r[8]) == 0.0
        assert float(r[10]) > 0 and float(r[11]) >= 0
    # problems that share a goal share one solve (one solve time per goal)
    assert all(len(v) == 1 for v in solves.values())
    text = capsys.readouterr().out
    assert f"{len(probs)} problems: {len(probs) - 1} reached the goal" in text
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_limit_spreads_evenly(tmp_path):
    scen, probs = make_pair(tmp_path, goals=6, per_goal=3, walled=False)
    M = len(probs)
    out = tmp_path / "r.csv"
    assert main(["-q", "scen", str(scen), "--out", str(out), "--limit", "5"]) == 0
    got = sorted(int(r[0]) for r in _rows(out))
    assert got == sorted(i * M // 5 for i in range(5)) == [0, 3, 7, 10, 14]
    assert S.select(M, 100) == list(range(M))


def test_bad_options_and_files(tmp_path):
    scen, _ = make_pair(tmp_path, goals=1, per_goal=1, walled=False)
    out = tmp_path / "r.csv"
    assert main(["-q", "scen", str(scen), "--out", str(out), "--limit", "0"]) == 2
    assert main(["-q", "scen", str(scen), "--out", str(out), "--gamma", "1.5"]) == 2
    assert main(["-q", "scen", str(scen), "--out", str(tmp_path)]) == 2  # a folder
    assert main(["-q", "scen", str(tmp_path / "none.scen"), "--out", str(out)]) == 3
    assert not out.exists()  # nothing written by a refused run
    assert main(["-q", "scen", str(scen), "--out", str(out)]) == 0
    assert main(["-q", "scen", str(scen), "--out", str(out)]) == 2  # exists: --resume or remove


def test_resume_after_an_interrupted_run_loses_and_doubles_nothing(tmp_path):
    scen, probs = make_pair(tmp_path, goals=5, per_goal=2, walled=False)
    out = tmp_path / "r.csv"

    class Stop(Exception):
        pass

    def stop_after_two(done, total):
        if done == 2:
            raise Stop

    with pytest.raises(Stop):
        S.run_scen(scen, out, progress=stop_after_two)
    first = _rows(out)
    assert len(first) == 4  # two goals of two problems: each row written as its group finished
    with open(out, "a") as f:  # and a row cut short by a kill in mid-write
        f.write("9,1,maps/x.map,1,2")
    assert main(["-q", "scen", str(scen), "--out", str(out), "--resume"]) == 0
    rows = _rows(out)
    assert sorted(int(r[0]) for r in rows) == list(range(len(probs)))
    assert rows[:4] == first


def test_resume_after_sigkill(tmp_path):
    scen, probs = make_pair(tmp_path, n=64, goals=40, per_goal=1, walled=False, seed=3)
    out = tmp_path / "r.csv"
    cmd = [sys.executable, "-m", "hjbplan", "-q", "scen", str(scen), "--out", str(out)]
    env = dict(os.environ, HJBPLAN_NO_NUMBA="1")  # the slower NumPy descent: time to kill it
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < 120 and p.poll() is None:
            if out.exists() and out.read_bytes().count(b"\n") >= 4:
                break
            time.sleep(0.01)
        p.send_signal(signal.SIGKILL)
    finally:
        p.wait()
    before = out.read_bytes().count(b"\n") - 1
    if p.returncode == 0 or before >= len(probs):
        pytest.skip("the run finished before it could be killed")
    assert main(["-q", "scen", str(scen), "--out", str(out), "--resume"]) == 0
    idx = [int(r[0]) for r in _rows(out)]
    assert sorted(idx) == list(range(len(probs)))  # none lost, none doubled


def _strip_times(rows):
    return sorted((r.index, r.bucket, r.map, r.start_x, r.start_y, r.goal_x, r.goal_y,
                   r.optimal_length, r.length, r.outcome) for r in rows)


def test_dask_two_workers_give_the_same_rows(tmp_path):
    pytest.importorskip("dask.distributed")
    scen, _ = make_pair(tmp_path, goals=4, per_goal=2)
    a = S.run_scen(scen, tmp_path / "a.csv")
    b = S.run_scen(scen, tmp_path / "b.csv", workers=2)
    assert _strip_times(a) == _strip_times(b)
    assert _strip_times(S.read_rows(tmp_path / "b.csv")) == _strip_times(a)

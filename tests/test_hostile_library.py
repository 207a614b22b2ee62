"""Hostile input to the library's validators (issues 11 and 13): the World, the memory budget, the
one mask / cell / running-cost rules, the .npy header reader, the output set."""

from __future__ import annotations

import io
import os
import subprocess
import sys

import numpy as np
import pytest

from hjbplan import World
from hjbplan._validate import check_count, check_positive, check_probability, check_world, quote
from hjbplan.atomic import OutputError, OutputSet
from hjbplan.maps import MapData, MapError, point_to_index, read_npy, read_npz
from hjbplan.memory import memory_budget
from hjbplan.world import MAX_ABS_COST, as_mask, cell_index


def small():
    ob = np.zeros((4, 5), bool)
    ob[0, 0] = True
    goal = np.zeros((4, 5), bool)
    goal[3, 4] = True
    return ob, goal


# ---------------------------------------------------------------------- World validation (item 4)
@pytest.mark.parametrize("kw, needle", [
    ({"spacing": 1e300}, "spacing must be a number in"),
    ({"spacing": 1e-300}, "spacing must be a number in"),
    ({"spacing": "x"}, "spacing must be a number in"),
    ({"edge_cost": 1e308}, "edge_cost must be a finite number of magnitude"),
    ({"goal_cost": -1e200}, "goal_cost must be"),
    ({"obstacle_cost": float("nan")}, "obstacle_cost must be"),
])
def test_world_refuses_sizes_that_overflow_the_solvers(kw, needle):
    with pytest.raises(ValueError, match=needle):
        World(*small(), **kw)


def test_world_refuses_huge_or_nan_per_cell_costs_and_accepts_the_bound():
    ob, goal = small()
    for bad in (np.nan, np.inf, 1.0001 * MAX_ABS_COST):
        cost = np.where(ob, 1.0, 0.0)
        cost[3, 4] = bad
        with pytest.raises(ValueError, match=r"first at index \(3, 4\)"):
            World(ob, goal, cost=cost)
    cost = np.where(ob, MAX_ABS_COST, np.where(goal, -MAX_ABS_COST, np.nan))  # free cells ignored
    w = World(ob, goal, cost=cost)
    assert w.cost[3, 4] == -MAX_ABS_COST and w.cost[1, 1] == 0.0


def test_one_running_cost_validator():
    from hjbplan.problems.costs import validate_running_cost

    w = World(*small())
    c = np.ones(w.shape)
    c[0, 0] = -5  # an obstacle cell: ignored
    np.testing.assert_array_equal(w.check_running_cost(c), np.where(w.free, 1.0, 0.0))
    for bad, needle in ((-1.0, "must be >= 0"), (np.nan, "NaN, infinite"), (1e101, "larger than"),
                        (np.ones(3), "grid's shape"), ("abc", "must be numbers")):
        for fn in (w.check_running_cost, lambda c: validate_running_cost(w, c)):
            with pytest.raises(ValueError, match=needle):
                fn(bad)


def test_replace_changes_every_cell_of_a_kind_whose_default_changes():
    ob, goal = small()
    cost = np.where(ob, 3.0, np.where(goal, -2.0, 0.0))
    w = World(ob, goal, cost=cost)
    assert w.replace(spacing=2.0).cost[0, 0] == 3.0  # per-cell costs kept otherwise
    w5 = w.replace(obstacle_cost=5)
    assert w5.cost[0, 0] == 5.0 and w5.cost[3, 4] == -2.0 and w5.obstacle_cost == 5.0
    wg = w.replace(goal_cost=-4)
    assert wg.cost[3, 4] == -4.0 and wg.cost[0, 0] == 3.0
    with pytest.raises(TypeError, match="unknown field"):
        w.replace(obstacle_costs=5)


# ---------------------------------------------------------------------- one mask, one cell rule
def test_one_mask_rule_everywhere():
    from hjbplan.problems.costs import label_regions

    bad = np.array([[0, 2], [0, 0]])
    for fn in (lambda a: World(a, np.eye(2, dtype=bool)[::-1] & ~a.astype(bool)), lambda a: MapData(a),
               label_regions, lambda a: as_mask("m", a)):
        with pytest.raises(ValueError, match=r"holds 2 at index \(0, 1\)"):
            fn(bad)
    with pytest.raises(ValueError, match="dtype"):
        as_mask("m", np.array([["a"]]))
    np.testing.assert_array_equal(as_mask("m", [[0.0, 1.0]]), [[False, True]])


def test_cell_rule_is_symmetric_and_shared_with_the_maps():
    shape = (3, 4)
    # fractional (row, col): both outer faces inside, anything beyond outside; half-way goes up
    frac = np.array([[-0.5, -0.5], [2.5, 3.5], [0.5, 1.5], [2.5000001, 0], [0, -0.5000001], [np.nan, 0]])
    idx, inside = cell_index(frac, shape)
    assert inside.tolist() == [True, True, True, False, False, False]
    assert idx[:3].tolist() == [[0, 0], [2, 3], [1, 2]]
    m = MapData(np.zeros(shape, bool), resolution=0.5, origin=(1.0, 2.0))
    w = m.to_world([(1.0, 2.0)])
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(0.7, 2.8, 300), rng.uniform(1.7, 3.3, 300)]
    pts[:4] = [[0.75, 1.75], [2.75, 3.25], [1.25, 2.25], [2.76, 2.0]]
    widx, winside = w.locate(pts)
    for p, i, ok in zip(pts, widx, winside, strict=True):
        if ok:
            assert point_to_index(m, p) == tuple(i)
        else:
            with pytest.raises(ValueError, match="outside"):
                point_to_index(m, p)


# ---------------------------------------------------------------------- validators
def test_shared_validators_quote_bounded():
    assert check_count("max_iter", 3) == 3 and check_positive("tol", "1e-3") == 1e-3
    assert check_probability("gamma", 1) == 1.0
    for fn, v in ((check_count, -1), (check_count, 2.0), (check_count, True), (check_count, "x"),
                  (check_positive, 0), (check_positive, float("nan")), (check_probability, 0),
                  (check_probability, 1.5)):
        with pytest.raises(ValueError, match="must be"):
            fn("opt", v)
    with pytest.raises(TypeError, match="needs a World"):
        check_world("solve_harmonic", np.zeros((3, 3)))
    nested = ["lol"] * 9
    for _ in range(30):
        nested = [nested] * 9
    assert len(quote(nested)) <= 80 and len(quote("x" * 10**6)) <= 80


def test_the_solvers_validate_their_arguments_at_the_door():
    from hjbplan import World, solve_harmonic, solve_hjb

    with pytest.raises(TypeError, match="solve_harmonic needs a World"):
        solve_harmonic(np.zeros((3, 3)))
    with pytest.raises(TypeError, match="solve_hjb needs a World"):
        solve_hjb(np.zeros((3, 3)), sigma=0.0, gamma=0.9)
    ob = np.zeros((4, 4), bool)
    w = World(ob, np.eye(4, dtype=bool))
    for bad in ("x", -1, 2.5, True):
        with pytest.raises(ValueError, match="max_iter must be an integer"):
            solve_harmonic(w, max_iter=bad)
        with pytest.raises(ValueError, match="max_iter must be an integer"):
            solve_hjb(w, sigma=0.5, gamma=0.9, max_iter=bad)
    with pytest.raises(ValueError, match="tol must be a finite number > 0"):
        solve_harmonic(w, tol=0)


def test_save_figure_takes_the_format_from_the_suffix_only(tmp_path):
    from hjbplan import World, solve_harmonic
    from hjbplan.plotting import plot_solution, save_figure

    d = tmp_path / "d.v2"
    d.mkdir()
    out = d / "pf"  # no suffix: PNG, not the format "v2/pf"
    save_figure(plot_solution(solve_harmonic(World(np.zeros((4, 4), bool), np.eye(4, dtype=bool)))), out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------- memory budget (item 2)
def test_memory_budget_respects_cap_env_and_rlimit(monkeypatch):
    assert memory_budget(12345) == 12345 or memory_budget(12345) < 12345
    monkeypatch.setenv("HJBPLAN_MAX_BYTES", "1000")
    assert memory_budget() <= 1000
    monkeypatch.setenv("HJBPLAN_MAX_BYTES", "lots")
    with pytest.raises(ValueError, match="HJBPLAN_MAX_BYTES must be a byte count"):
        memory_budget()
    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (2**30, 2**30)); "
            "from hjbplan.memory import memory_budget; print(memory_budget())")
    env = {k: v for k, v in os.environ.items() if k != "HJBPLAN_MAX_BYTES"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert 0 < int(out.stdout) < 2**30  # the headroom under the limit, less what is mapped already


def test_readers_refuse_against_the_cap(tmp_path, monkeypatch):
    np.save(tmp_path / "m.npy", np.zeros((300, 300), bool))
    np.savez(tmp_path / "m.npz", obstacle=np.zeros((300, 300), bool))
    monkeypatch.setenv("HJBPLAN_MAX_BYTES", "100000")
    for fn, name in ((read_npy, "m.npy"), (read_npz, "m.npz")):
        with pytest.raises(MapError, match="HJBPLAN_MAX_BYTES"):
            fn(tmp_path / name)


# ---------------------------------------------------------------------- .npy headers (item 11)
@pytest.mark.parametrize("version", [(1, 0), (2, 0), (3, 0)])
def test_npy_every_format_version_reads(tmp_path, version):
    a = np.zeros((3, 4), bool)
    a[1, 2] = True
    buf = io.BytesIO()
    np.lib.format.write_array(buf, a, version=version)
    (tmp_path / "m.npy").write_bytes(buf.getvalue())
    m = read_npy(tmp_path / "m.npy")
    np.testing.assert_array_equal(m.obstacle, a)


def _npy(header: bytes, version=(1, 0), data=b"") -> bytes:
    n = len(header).to_bytes(2 if version[0] == 1 else 4, "little")
    return b"\x93NUMPY" + bytes(version) + n + header + data


@pytest.mark.parametrize("raw, needle", [
    (b"", "no .npy magic"),
    (_npy(b"", (4, 0)), "format version 4.0"),
    (b"\x93NUMPY\x01\x00\xff\xff", "truncated header"),
    (_npy(b"{'descr': '|b1', 'fortran_order': False, 'shape': (2, 2), 'x': 1}"), "exactly descr"),
    (_npy(b"__import__('os')"), "not a Python literal"),
    (_npy(b"{'descr': [('a', '<i4')], 'fortran_order': False, 'shape': (2, 2)}"), "has dtype"),
    (_npy(b"{'descr': '|O', 'fortran_order': False, 'shape': (2, 2)}"), "has dtype"),
    (_npy(b"{'descr': '|b1', 'fortran_order': 0, 'shape': (2, 2)}"), "fortran_order"),
    (_npy(b"{'descr': '|b1', 'fortran_order': False, 'shape': (2, -2)}"), "negative"),
    (_npy(b"{'descr': '|b1', 'fortran_order': False, 'shape': (1000000, 1000000)}"), "budget"),
    (_npy(b"{'descr': '|b1', 'fortran_order': False, 'shape': (2, 2)}", data=b"\x00"), "truncated"),
    (_npy(b"{'descr': '<f8', 'fortran_order': False, 'shape': (1, 1)}", data=np.array(0.5).tobytes()),
     "holds 0.5 at index (0, 0)"),
])
def test_npy_lying_or_hostile_headers_are_map_errors(tmp_path, raw, needle):
    p = tmp_path / "m.npy"
    p.write_bytes(raw)
    with pytest.raises(MapError, match=None) as e:
        read_npy(p)
    assert needle in str(e.value) and "m.npy" in str(e.value)


# ---------------------------------------------------------------------- the output set
def test_output_set_commits_all_or_nothing(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_text("old a")
    with OutputSet() as outs:
        outs.add(a)
        outs.add(b)
        outs.write(a, b"new a")
        # leaving without commit: nothing changes, nothing is left
    assert a.read_text() == "old a" and sorted(os.listdir(tmp_path)) == ["a"]
    with OutputSet() as outs:
        outs.add(a)
        outs.add(b)
        outs.write(a, b"new a")
        outs.write(b, b"new b")
        outs.commit()
    assert a.read_text() == "new a" and b.read_text() == "new b"
    assert sorted(os.listdir(tmp_path)) == ["a", "b"]
    with OutputSet(inputs=[a]) as outs, pytest.raises(OutputError, match="is an input"):
        outs.add(a)
    with OutputSet() as outs, pytest.raises(OutputError, match="same file"):
        outs.add(a)
        outs.add(tmp_path / "." / "a")

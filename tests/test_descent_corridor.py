"""Descent arrives in 1-cell corridors of any length (issue 10): the travel-time transform at
σ = 0, −log of the goals' harmonic measure for the harmonic planner, continued where the value
underflows. The maps are generated here (a serpentine corridor one cell wide)."""

from __future__ import annotations

import numpy as np
import pytest

from hjbplan.paths import Outcome, descend
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def serpentine(rows: int, width: int):
    """A 1-cell corridor snaking through ``rows`` rows of ``width − 2`` cells.

    Returns (world, start node, number of corridor cells). The goal is the corridor's first cell
    (row 1, column 1), the start its last; rows of the array count from the bottom.
    """
    H = 2 * rows + 1
    ob = np.ones((H, width), bool)
    for k in range(rows):
        r = 2 * k + 1
        ob[r, 1:width - 1] = False
        if k < rows - 1:
            ob[r + 1, width - 2 if k % 2 == 0 else 1] = False
    goal = np.zeros_like(ob)
    goal[1, 1] = True
    last = 2 * rows - 1
    start = (last, 1 if rows % 2 == 0 else width - 2)
    cells = rows * (width - 2) + rows - 1
    assert int((~ob).sum()) == cells
    return World(ob, goal), start, cells


def _check_arrives(world, sol_or_field, start, cells, **kw):
    tr = descend(sol_or_field, world.to_world(np.array([start], float)), **kw)
    assert tr.outcome[0] is Outcome.GOAL, tr.labels
    # slides along the corridor's centre line (the valley of the interpolant), turning on the
    # corner nodes: cells − 1 node steps less the half cell of the goal
    assert tr.length[0] == pytest.approx(cells - 1.5, abs=1e-9)
    return tr


def test_hjb_sigma0_arrives_down_a_2000_cell_corridor():
    w, start, cells = serpentine(20, 102)
    assert cells >= 2000
    sol = solve_hjb(w, sigma=0.0, gamma=0.9)
    assert -sol.value[start] == pytest.approx(0.9 ** (cells - 1), rel=1e-9)  # γ^T, T = cells − 1
    tr = _check_arrives(w, sol, start, cells)
    assert tr.fields == ("travel_time",)
    # J itself is flat to round-off against the walls' +1 this deep: the old rule did not arrive
    raw = descend(sol, w.to_world(np.array([start], float)), field="value", direction="gradient")
    assert raw.outcome[0] is not Outcome.GOAL


def test_hjb_arrives_where_the_value_underflows():
    # γ = 0.5: γ^T is below the smallest subnormal (5e-324) beyond ~1,075 cells; the value at the
    # start has underflowed (0, or the last subnormal bit) and carries no information
    w, start, cells = serpentine(12, 102)
    sol = solve_hjb(w, sigma=0.0, gamma=0.5)
    assert abs(sol.value[start]) <= 5e-324
    _check_arrives(w, sol, start, cells)


def test_harmonic_arrives_down_a_2000_cell_corridor():
    # h falls by 2 + √3 per cell: it underflows after ~540 cells and Φ is +1 to the last bit
    w, start, cells = serpentine(20, 102)
    sol = solve_harmonic(w)
    assert sol.value[start] == 1.0
    tr = _check_arrives(w, sol, start, cells)
    assert tr.fields == ("log_goal_measure",)


def test_numpy_engine_arrives_the_same_way():
    w, start, cells = serpentine(6, 102)
    sol = solve_hjb(w, sigma=0.0, gamma=0.9)
    a = _check_arrives(w, sol, start, cells, engine="numpy")
    pytest.importorskip("numba")
    b = _check_arrives(w, sol, start, cells, engine="numba")
    assert a.length[0] == pytest.approx(b.length[0], abs=1e-9)
    np.testing.assert_allclose(a.points[0], b.points[0], atol=1e-9)

"""Costs: per-region terminal costs, running costs, validation and the defaults = core."""

import numpy as np
import pytest

from hjbplan.paths.trajectory import descend
from hjbplan.problems.costs import (
    label_regions,
    obstacle_distance,
    region_costs,
    running_cost_from_costmap,
    running_cost_from_distance,
    validate_running_cost,
    with_region_costs,
)
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def _two_goals(n=21):
    ob = np.zeros((n, n), bool)
    ob[3:6, n // 2] = True
    go = np.zeros((n, n), bool)
    go[n // 2, 1] = True           # goal 1 (raster order: same row, lower column)
    go[n // 2, n - 2] = True       # goal 2
    return World(ob, go)


def test_region_costs_scalar_sequence_mapping_and_labels():
    ob = np.zeros((3, 6), bool)
    ob[0, 0] = ob[2, 5] = True
    go = np.zeros((3, 6), bool)
    go[1, 2] = go[1, 4] = True
    C = region_costs(ob, go, obstacle_costs={2: 5.0}, goal_costs=[-1.0, -3.0])
    assert C[0, 0] == 1.0 and C[2, 5] == 5.0
    assert C[1, 2] == -1.0 and C[1, 4] == -3.0
    assert np.all(C[~(ob | go)] == 0)
    C2 = region_costs(ob, go, goal_costs=-2.0)
    assert C2[1, 2] == C2[1, 4] == -2.0
    user = np.where(go, 7, 0)
    C3 = region_costs(ob, go, goal_labels=user, goal_costs={7: -4.0})
    assert C3[1, 2] == C3[1, 4] == -4.0
    labels, k = label_regions(go)
    assert k == 2 and labels[1, 2] == 1 and labels[1, 4] == 2


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(goal_costs=[-1.0]), "one per region"),
        (dict(goal_costs={3: -1.0}), "does not exist"),
        (dict(goal_costs=[np.nan, -1.0]), "finite"),
        (dict(goal_labels=np.zeros((3, 6), int)), "unlabelled"),
        (dict(goal_labels=np.zeros((2, 2), int)), "shape"),
        (dict(obstacle_labels=-np.ones((3, 6), int)), ">= 0"),
    ],
)
def test_region_costs_errors(kw, msg):
    ob = np.zeros((3, 6), bool)
    ob[0, 0] = True
    go = np.zeros((3, 6), bool)
    go[1, 2] = go[1, 4] = True
    with pytest.raises(ValueError, match=msg):
        region_costs(ob, go, **kw)


def _goal_counts(sol, starts):
    tr = descend(sol, starts)
    return np.array([np.sum(tr.goal == 1), np.sum(tr.goal == 2)])


@pytest.mark.parametrize("planner", ["hjb", "harmonic"])
def test_cheaper_goal_attracts_more_starts(planner):
    w = _two_goals()
    ys, xs = np.mgrid[2:19:2, 1:20:2]
    starts = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(float)
    starts = starts[~w.boundary[starts[:, 1].astype(int), starts[:, 0].astype(int)]]

    def solve(world):
        if planner == "hjb":
            return solve_hjb(world, sigma=0.5, gamma=0.95)
        return solve_harmonic(world)

    base = _goal_counts(solve(w), starts)
    cheap2 = _goal_counts(solve(with_region_costs(w, goal_costs={2: -3.0})), starts)
    assert cheap2[1] > base[1] and cheap2[0] < base[0]
    assert cheap2.sum() == base.sum() == len(starts)


def test_high_running_cost_cell_is_avoided():
    n = 21
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    go[10, 19] = True
    w = World(ob, go)
    block = np.zeros((n, n), bool)
    block[8:13, 9:12] = True
    start = np.array([[2.0, 10.0]])

    def visits(c):
        sol = solve_hjb(w, sigma=0.3, gamma=0.95, running_cost=c)
        tr = descend(sol, start)
        assert tr.reached.all()
        idx = np.round(w.to_index(tr.points[0])).astype(int)
        return int(block[idx[:, 0], idx[:, 1]].sum())

    assert visits(None) > 0                       # straight through without a cost
    assert visits(np.where(block, 5.0, 0.0)) == 0  # around it with one


def test_zero_running_cost_and_default_costs_equal_the_core_exactly():
    w = _two_goals()
    w2 = with_region_costs(w)
    np.testing.assert_array_equal(w2.cost, w.cost)
    w3 = with_region_costs(w, goal_costs=[-1.0, -1.0], obstacle_costs=1.0)
    np.testing.assert_array_equal(w3.cost, w.cost)
    ref = solve_hjb(w, sigma=0.5, gamma=0.95)
    for c in (validate_running_cost(w, None), running_cost_from_distance(w, weight=0.0, radius=3.0),
              running_cost_from_costmap(w, np.zeros(w.shape), scale=1.0)):
        got = solve_hjb(w3, sigma=0.5, gamma=0.95, running_cost=c)
        np.testing.assert_array_equal(got.value, ref.value)
    np.testing.assert_array_equal(solve_harmonic(w3).value, solve_harmonic(w).value)


def test_validate_running_cost_errors():
    w = _two_goals()
    with pytest.raises(ValueError, match=">= 0"):
        validate_running_cost(w, -np.ones(w.shape))
    with pytest.raises(ValueError, match="infinite"):
        validate_running_cost(w, np.full(w.shape, np.inf))
    with pytest.raises(ValueError, match="shape"):
        validate_running_cost(w, np.zeros((3, 3)))
    c = validate_running_cost(w, 2.0)
    assert np.all(c[w.free] == 2.0) and np.all(c[w.boundary] == 0.0)


def test_costmap_mapping_and_lethal_cells():
    w = _two_goals()
    cm = np.zeros(w.shape)
    cm[5, 5] = 126.0
    cm[6, 6] = 252.0
    c = running_cost_from_costmap(w, cm, scale=2.0)
    assert c[5, 5] == pytest.approx(1.0) and c[6, 6] == pytest.approx(2.0) and c[0, 0] == 0
    cm[7, 7] = 254.0
    with pytest.raises(ValueError, match="lethal"):
        running_cost_from_costmap(w, cm)


def test_obstacle_distance_matches_brute_force():
    rng = np.random.default_rng(3)
    ob = rng.random((9, 11)) < 0.15
    go = np.zeros_like(ob)
    go[4, 5] = True
    ob[4, 5] = False
    w = World(ob, go, spacing=0.5)
    D = obstacle_distance(w)
    pts = [(i, j) for i in range(-1, 10) for j in range(-1, 12)
           if not (0 <= i < 9 and 0 <= j < 11) or ob[i, j]]
    pts = np.array(pts, float)
    for i in range(9):
        for j in range(11):
            ref = np.min(np.hypot(pts[:, 0] - i, pts[:, 1] - j)) * 0.5
            assert D[i, j] == pytest.approx(ref)
    c = running_cost_from_distance(w, weight=3.0, radius=1.0, power=1.0)
    np.testing.assert_allclose(c[w.free], (3.0 * np.maximum(0, 1 - D / 1.0))[w.free])

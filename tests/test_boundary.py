"""Boundary variants: Neumann walls hug obstacles, well-posedness, naive references, mixing."""

import numpy as np
import pytest
from scipy import ndimage

from hjbplan.paths.trajectory import descend
from hjbplan.problems.boundary import (
    check_boundary,
    mixed_harmonic,
    neumann,
    reflecting_mask,
    with_reflecting,
)
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def _room(n=40):
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    ob[10:30, 12:15] = True
    ob[20:23, 20:35] = True
    ob[5:8, 25:38] = True
    go[34:37, 3:6] = True
    return World(ob, go)


def _starts(world, k=30, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < k:
        p = rng.uniform(2, world.shape[1] - 3, 2)
        if world.free[tuple(np.round(p[::-1]).astype(int))]:
            out.append(p)
    return np.array(out)


def _mean_wall_distance(world, tr):
    """The measure: arc-length weighted mean, over each path, of the Euclidean distance (metres)
    to the nearest obstacle cell or the array edge; then the mean over paths. Distances by
    scipy's exact EDT on the padded mask, bilinear between nodes (written here)."""
    pad = np.pad(world.obstacle, 1, constant_values=True)
    D = ndimage.distance_transform_edt(~pad)[1:-1, 1:-1] * world.spacing
    out = []
    for pts in tr.points:
        idx = world.to_index(pts)
        d = ndimage.map_coordinates(D, idx.T, order=1, mode="nearest")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        out.append(np.sum(0.5 * (d[1:] + d[:-1]) * seg) / seg.sum())
    return float(np.mean(out))


@pytest.mark.parametrize("planner", ["harmonic", "hjb"])
def test_neumann_paths_pass_closer_to_walls(planner):
    w = _room()
    wn = neumann(w)
    starts = _starts(w)
    if planner == "harmonic":
        sd, sn = solve_harmonic(w), solve_harmonic(wn)
    else:
        sd, sn = solve_hjb(w, sigma=0.5, gamma=0.95), solve_hjb(wn, sigma=0.5, gamma=0.95)
    td, tn = descend(sd, starts), descend(sn, starts)
    assert td.reached.all() and tn.reached.all()
    dd, dn = _mean_wall_distance(w, td), _mean_wall_distance(w, tn)
    # measured: harmonic 5.36 m vs 3.95 m; sigma = 0.5: 4.99 m vs 4.60 m
    assert dn < dd - 0.25
    # and the Neumann paths are shorter (flow tangent to walls instead of away from them)
    assert tn.length.mean() < td.length.mean()


def test_neumann_harmonic_satisfies_reflecting_average_naively():
    w = with_reflecting(_room(), "all")
    phi = solve_harmonic(w).value
    # naive: every free node equals the mean of its non-reflecting neighbours (edge = +1)
    ny, nx = w.shape
    worst = 0.0
    for i in range(ny):
        for j in range(nx):
            if not w.free[i, j]:
                continue
            vals = []
            for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
                if not (0 <= a < ny and 0 <= b < nx):
                    vals.append(w.edge_cost)
                elif w.reflecting[a, b]:
                    continue
                else:
                    vals.append(phi[a, b])
            worst = max(worst, abs(phi[i, j] - np.mean(vals)))
    assert worst < 1e-10


def test_kushner_dupuis_reflection_matches_naive_chain():
    # 1 x 7 corridor: reflecting wall at column 0, goal at column 6, reflecting array edge.
    ob = np.zeros((1, 7), bool)
    ob[0, 0] = True
    go = np.zeros((1, 7), bool)
    go[0, 6] = True
    w = World(ob, go, reflecting=ob, edge_reflecting=True)
    sigma, gamma, d = 0.7, 0.9, 1.0
    sol = solve_hjb(w, sigma=sigma, gamma=gamma, tol=1e-13)
    # naive value iteration of eq. (8) with u = +e_x; reflected moves stay in place
    J = np.zeros(7)
    J[6] = -1.0
    half = sigma**2 / 2
    N = d + 2 * sigma**2
    tau = d * d / N
    for _ in range(20000):
        new = J.copy()
        for k in range(1, 6):
            left = J[k] if k == 1 else J[k - 1]
            right = J[k + 1]
            new[k] = gamma**tau * (half * left + (half + d) * right + 2 * half * J[k]) / N
        J = new
    np.testing.assert_allclose(sol.value[0, 1:6], J[1:6], atol=1e-10)


def test_neumann_needs_a_dirichlet_goal_in_every_region():
    ob = np.zeros((12, 12), bool)
    ob[:, 6] = True               # splits the map in two
    go = np.zeros((12, 12), bool)
    go[5, 2] = True               # goal only on the left
    w = World(ob, go, edge_reflecting=True)
    with pytest.raises(ValueError, match="Dirichlet goal"):
        neumann(w, edge=True)
    # the absorbing version is fine, and the core refuses the ill-posed world too
    solve_harmonic(w)
    bad = w.replace(reflecting=ob)
    with pytest.raises(ValueError, match="reflecting walls only"):
        solve_harmonic(bad)
    with pytest.raises(ValueError, match="reflecting walls only"):
        solve_hjb(bad, sigma=0.5, gamma=0.9)


def test_harmonic_with_every_wall_reflecting_is_rejected_as_constant():
    w = _room()
    with pytest.raises(ValueError, match="constant"):
        neumann(w, edge=True, planner="harmonic")
    # the optimal-control planner is not degenerate: the discount prices time
    wn = neumann(w, edge=True)
    J = solve_hjb(wn, sigma=0.5, gamma=0.95).value
    assert np.ptp(J[wn.free]) > 0.1
    tr = descend(solve_hjb(wn, sigma=0.5, gamma=0.95), _starts(w, 10))
    assert tr.reached.all()


def test_reflecting_mask_per_region_and_errors():
    w = _room()
    m1 = reflecting_mask(w, [1])
    labels, k = ndimage.label(w.obstacle)
    assert k == 3
    assert np.array_equal(m1, labels == 1)
    w2 = with_reflecting(w, [2, 3])
    assert np.array_equal(w2.reflecting, (labels == 2) | (labels == 3))
    assert not w2.edge_reflecting
    check_boundary(w2)
    with pytest.raises(ValueError, match="do not exist"):
        reflecting_mask(w, [4])
    with pytest.raises(ValueError, match="not obstacles"):
        reflecting_mask(w, ~w.obstacle)
    with pytest.raises(ValueError, match="'all'"):
        reflecting_mask(w, "some")


def test_mixed_weighting_interpolates_between_dirichlet_and_neumann():
    w = _room()
    phi_d = solve_harmonic(w).value
    phi_n = solve_harmonic(neumann(w)).value
    np.testing.assert_array_equal(mixed_harmonic(w, 1.0).value[w.free], phi_d[w.free])
    np.testing.assert_allclose(mixed_harmonic(w, 0.0).value[w.free], phi_n[w.free], atol=0)
    starts = _starts(w, 20)
    dist = []
    for a in (0.0, 0.5, 1.0):
        tr = descend(mixed_harmonic(w, a), starts)
        assert tr.reached.all()
        dist.append(_mean_wall_distance(w, tr))
    assert dist[0] < dist[1] < dist[2]
    with pytest.raises(ValueError, match="alpha"):
        mixed_harmonic(w, 1.5)

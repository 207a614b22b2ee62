"""Completeness, measured: for harmonic control and for σ = 0 every free start that is
4-connected to a goal reaches a goal by descent (section IV), on random maps."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from hjbplan.trajectory import Outcome, descend
from hjbplan.world import World

hjb = pytest.importorskip("hjbplan.hjb")
harmonic = pytest.importorskip("hjbplan.harmonic")


@st.composite
def random_maps(draw):
    ny = draw(st.integers(12, 20))
    nx = draw(st.integers(12, 20))
    density = draw(st.floats(0.05, 0.35))
    n_goals = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    obstacle = rng.random((ny, nx)) < density
    # a few wall segments as well as scattered cells
    for _ in range(draw(st.integers(0, 3))):
        r, c = rng.integers(0, ny), rng.integers(0, nx)
        if rng.random() < 0.5:
            obstacle[r, c : c + rng.integers(3, nx)] = True
        else:
            obstacle[r : r + rng.integers(3, ny), c] = True
    goal = np.zeros_like(obstacle)
    cells = rng.choice(ny * nx, size=n_goals, replace=False)
    goal.ravel()[cells] = True
    obstacle &= ~goal
    if not (~obstacle & ~goal).any():
        obstacle[0, 0] = goal[0, 0] = False
    return World(obstacle, goal)


def _connected_starts(world):
    """Free nodes 4-connected (through free or goal cells) to some goal; others excluded."""
    lab, _ = ndimage.label(~world.obstacle)           # default structure: 4-connectivity
    reach = np.unique(lab[world.goal])
    ok = world.free & np.isin(lab, reach[reach > 0])
    return np.argwhere(ok)


def _check(world, sol):
    nodes = _connected_starts(world)
    if len(nodes) == 0:
        return
    tr = descend(sol, world.to_world(nodes.astype(float)))
    bad = [(tuple(nodes[i]), o.value) for i, o in enumerate(tr.outcome) if o is not Outcome.GOAL]
    assert not bad, f"{sol.planner} σ={sol.sigma}: {len(bad)} starts failed, first {bad[:5]}"
    # the goal reached is one of those in the start's component
    lab, _ = ndimage.label(~world.obstacle)
    glab = world.goal_labels()[0]
    for node, end, k in zip(nodes, tr.end, tr.goal, strict=True):
        comp = lab[tuple(node)]
        assert k in set(glab[(lab == comp) & world.goal])


def _log_harmonic_measure(world):
    """−log h, h = P(the walk hits a goal before an obstacle) = (C_obs − Φ)/2 for costs ±1,
    solved here with componentwise relative precision: the (2n+1)-point system is a symmetric
    M-matrix, whose Cholesky factor keeps the sign pattern, so the solves never cancel. Φ itself
    equals 1.0 to the last bit behind narrow passages (h < 1e-16); −log h stays resolved and
    descends along the same node ordering (an increasing transform of Φ)."""
    from scipy.linalg import cho_factor, cho_solve

    free = world.free
    idx = -np.ones(world.shape, int)
    idx[free] = np.arange(int(free.sum()))
    m = int(free.sum())
    A = 4.0 * np.eye(m)
    b = np.zeros(m)
    for node in np.argwhere(free):
        k = idx[tuple(node)]
        for ax in range(2):
            for sgn in (-1, 1):
                nb = node.copy()
                nb[ax] += sgn
                if not (0 <= nb[ax] < world.shape[ax]):
                    continue                     # the edge: an obstacle, h = 0
                if world.goal[tuple(nb)]:
                    b[k] += 1.0
                elif free[tuple(nb)]:
                    A[k, idx[tuple(nb)]] = -1.0
    lab, _ = ndimage.label(~world.obstacle)
    reach = np.isin(lab, np.unique(lab[world.goal]))
    h = np.zeros(world.shape)
    keep = reach[free]                          # unreachable free regions: h = 0 (singular
    sub = np.flatnonzero(keep)                  # only if enclosed; solve the reachable part)
    h_free = np.zeros(m)
    h_free[sub] = cho_solve(cho_factor(A[np.ix_(sub, sub)]), b[sub])
    h[free] = h_free
    h[world.goal] = 1.0
    assert np.all(h[free & reach] > 0)
    top = 800.0                                 # obstacles and edge: above every free value
    psi = np.where(h > 0, -np.log(np.where(h > 0, h, 1.0)), top)
    return psi, top


@settings(derandomize=True, max_examples=25, deadline=None)
@given(random_maps())
def test_harmonic_descent_is_complete(world):
    """Harmonic control is complete: in log space (relative precision) every start reaches a
    goal; with the solver's Φ every start reaches a goal or reports FLAT exactly where Φ is
    flat to round-off (the field, not the integrator)."""
    nodes = _connected_starts(world)
    if len(nodes) == 0:
        return
    psi, top = _log_harmonic_measure(world)
    tr = descend(psi, world.to_world(nodes.astype(float)), world=world, edge_value=top)
    bad = [(tuple(nodes[i]), o.value) for i, o in enumerate(tr.outcome) if o is not Outcome.GOAL]
    assert not bad, f"log-harmonic: {len(bad)} starts failed, first {bad[:5]}"

    sol = harmonic.solve_harmonic(world)
    tr = descend(sol, world.to_world(nodes.astype(float)))
    for node, o, end in zip(nodes, tr.outcome, tr.end, strict=True):
        if o is Outcome.GOAL:
            continue
        assert o is Outcome.FLAT, (tuple(node), o)
        # every node within two cells of where it stopped holds Φ = C_obstacle to ~1e-12
        c = np.round(world.to_index(end)).astype(int)
        lo = np.maximum(c - 2, 0)
        win = sol.value[lo[0] : c[0] + 3, lo[1] : c[1] + 3]
        assert np.all(np.abs(win - 1.0) <= 1e-12), (tuple(node), win.min())


@settings(derandomize=True, max_examples=25, deadline=None)
@given(random_maps())
def test_shortest_path_descent_is_complete(world):
    _check(world, hjb.solve_hjb(world, sigma=0.0, gamma=0.95))

"""Completeness, measured: for harmonic control and for σ = 0 every free start that is
4-connected to a goal reaches a goal by descent (section IV), on random maps."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from hjbplan.paths.trajectory import Outcome, descend
from hjbplan.solvers import harmonic, hjb
from hjbplan.world import World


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
    for node, k in zip(nodes, tr.goal, strict=True):
        comp = lab[tuple(node)]
        assert k in set(glab[(lab == comp) & world.goal])


def _log_harmonic_measure(world):
    """−log h, h = P(the walk hits a goal before an obstacle) = (C_obs − Φ)/2 for costs ±1,
    solved here with componentwise relative precision: the (2n+1)-point system is a symmetric
    M-matrix, whose LU factors (natural order, no pivoting) are M-matrices, so the solves never
    cancel. Φ itself equals 1.0 to the last bit behind narrow passages (h < 1e-16); −log h stays
    resolved and descends along the same node ordering (an increasing transform of Φ)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import splu

    free = world.free
    lab, _ = ndimage.label(~world.obstacle)
    reach = free & np.isin(lab, np.unique(lab[world.goal]))   # enclosed free regions: h = 0
    idx = -np.ones(world.shape, int)
    idx[reach] = np.arange(int(reach.sum()))
    m = int(reach.sum())
    rows, cols, b = [np.arange(m)], [np.arange(m)], np.zeros(m)
    vals = [4.0 * np.ones(m)]
    pad_free = np.pad(reach, 1)
    pad_goal = np.pad(world.goal, 1)
    pad_idx = np.pad(idx, 1, constant_values=-1)
    me = idx[reach]
    for shift in [(1, 0), (-1, 0), (0, 1), (0, -1)]:
        sl = tuple(slice(1 + s, 1 + s + n) for s, n in zip(shift, world.shape, strict=True))
        nb_free, nb_goal, nb_idx = pad_free[sl][reach], pad_goal[sl][reach], pad_idx[sl][reach]
        b[me[nb_goal]] += 1.0                   # goal neighbour: h = 1; edge/obstacle: h = 0
        rows.append(me[nb_free])
        cols.append(nb_idx[nb_free])
        vals.append(-np.ones(int(nb_free.sum())))
    A = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(m, m)).tocsc()
    # natural order, no pivoting: the LU factors of an M-matrix are M-matrices, no cancellation
    lu = splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.0)
    h = np.zeros(world.shape)
    h[reach] = lu.solve(b)
    h[world.goal] = 1.0
    assert np.all(h[reach] > 0)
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

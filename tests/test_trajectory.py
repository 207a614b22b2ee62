"""Descent trajectories on analytic fields and solved value functions."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix, csgraph

from hjbplan.paths.trajectory import Outcome, Trajectories, descend
from hjbplan.solvers import harmonic, hjb
from hjbplan.world import World


def _empty(shape):
    return np.zeros(shape, bool), np.zeros(shape, bool)


def _geodesic_field(world, gamma=0.9):
    """Reference field J = −γ^d, d the 8-connected geodesic distance to the goal (Dijkstra written
    here, independent of the solvers); +1 on obstacles, −1 on goals."""
    shape = world.shape
    ok = ~world.obstacle
    idx = np.arange(ok.size).reshape(shape)
    rows, cols, wts = [], [], []
    for di, dj in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        for i in range(shape[0]):
            for j in range(shape[1]):
                a, b = i + di, j + dj
                if not (0 <= a < shape[0] and 0 <= b < shape[1]) or not (ok[i, j] and ok[a, b]):
                    continue
                if di and dj and not (ok[i, b] and ok[a, j]):
                    continue
                rows.append(idx[i, j])
                cols.append(idx[a, b])
                wts.append(np.hypot(di, dj) * world.spacing)
    g = coo_matrix((wts, (rows, cols)), shape=(ok.size, ok.size)).tocsr()
    d = csgraph.dijkstra(g, directed=False, indices=np.flatnonzero(world.goal.ravel()))
    d = d.min(axis=0).reshape(shape)
    J = np.where(world.obstacle, 1.0, -(gamma ** d))
    return np.where(np.isfinite(J), J, 1.0)


def _inside_obstacle(world, pts):
    """Whether points (world coords) have an obstacle (or off-map) nearest node."""
    idx = np.floor(world.to_index(pts) + 0.5).astype(int)
    inside = np.all((idx >= 0) & (idx < world.shape), axis=-1)
    safe = np.where(inside[..., None], idx, 0)
    return ~inside | world.obstacle[tuple(np.moveaxis(safe, -1, 0))]


def _dense(points, k=20):
    """Points on every segment of a path (k per segment), to check segments, not only nodes."""
    t = np.linspace(0, 1, k)[:, None, None]
    return (points[:-1] * (1 - t) + points[1:] * t).reshape(-1, points.shape[1])


# --------------------------------------------------------------------------- analytic fields
def test_radial_field_straight_paths_to_the_goal_cell():
    n = 41
    ob, go = _empty((n, n))
    go[20, 20] = True
    w = World(ob, go, spacing=0.5)
    yy, xx = np.mgrid[0:n, 0:n] * 0.5
    J = -(0.9 ** np.hypot(xx - 10, yy - 10))
    rng = np.random.default_rng(0)
    starts = rng.uniform(3, 17, size=(100, 2))
    tr = descend(J, starts, world=w)
    assert isinstance(tr, Trajectories) and len(tr) == 100
    assert tr.outcome == (Outcome.GOAL,) * 100 and np.all(tr.goal == 1)
    g = np.array([10.0, 10.0])
    for s, pts, L, vals in zip(starts, tr.points, tr.length, tr.values, strict=True):
        u = (g - s) / np.linalg.norm(g - s)
        r = pts - s
        perp = np.linalg.norm(r - np.outer(r @ u, u), axis=1)
        assert perp.max() < 0.25 * w.spacing          # straight to half a cell
        # unit speed: length = sum of segment lengths; nearly the chord (straight path)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
        assert L == pytest.approx(seg, rel=1e-12)
        assert L <= np.linalg.norm(pts[-1] - s) * 1.03
        # ends on the goal cell's boundary, values decrease along the path
        assert np.max(np.abs(pts[-1] - g)) == pytest.approx(0.5 * w.spacing, abs=1e-9)
        assert np.all(np.diff(vals) < 1e-12)


def _ellipse_paths(n, method="rk2", step_frac=0.25):
    """J = x² + 4y² on [-1, 1]², goal at the origin; exact gradient flow: y = y0 (x/x0)^4."""
    sp = 2.0 / (n - 1)
    ob, go = _empty((n, n))
    c = (n - 1) // 2
    go[c, c] = True
    w = World(ob, go, spacing=sp, origin=(-1.0, -1.0))
    yy, xx = np.mgrid[0:n, 0:n] * sp - 1.0
    J = xx**2 + 4 * yy**2
    x0, y0 = 0.8, 0.3
    tr = descend(J, [[x0, y0]], world=w, integrator=method, step=step_frac * sp, edge_value=10.0)
    pts = tr.points[0]
    keep = pts[:, 0] > 0.25               # away from the goal, where the cell size dominates
    err = np.abs(pts[keep, 1] - y0 * (pts[keep, 0] / x0) ** 4).max()
    return tr, err


def test_accuracy_against_the_exact_gradient_flow():
    """Error vs the exact flow of the continuous field: O(spacing) or better, order fitted."""
    ns = [21, 41, 81, 161]
    errs = []
    for n in ns:
        tr, e = _ellipse_paths(n)
        assert tr.outcome == (Outcome.GOAL,)
        errs.append(e)
    h = 2.0 / (np.array(ns) - 1)
    slope = np.polyfit(np.log(h), np.log(errs), 1)[0]
    assert slope > 0.9, (errs, slope)
    assert errs[-1] < 0.01


def test_integrators_agree_and_rk2_beats_euler_on_a_fixed_field():
    # on one interpolated field, refine the step: RK2 and RK4 converge to the same path
    n = 41
    ref, _ = _ellipse_paths(n, method="rk4", step_frac=1 / 64)
    ends = {}
    for method in ("euler", "rk2", "rk4"):
        tr, _ = _ellipse_paths(n, method=method, step_frac=1 / 4)
        ends[method] = tr
    # compare the path's y where it crosses x = 0.4 (interpolated)
    def y_at(tr, x=0.4):
        p = tr.points[0]
        k = np.flatnonzero(p[:-1, 0] >= x)[-1]
        t = (p[k, 0] - x) / (p[k, 0] - p[k + 1, 0])
        return p[k, 1] + t * (p[k + 1, 1] - p[k, 1])

    y_ref = y_at(ref)
    e = {m: abs(y_at(t) - y_ref) for m, t in ends.items()}
    assert e["rk2"] < 1e-3 and e["rk4"] < 1e-3
    assert e["rk2"] <= e["euler"]


def _bowl_world():
    n = 21
    ob, go = _empty((n, n))
    go[0, 0] = True
    w = World(ob, go)
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    # a ramp down towards the goal corner plus a deep well at (14, 12) (a local minimum)
    J = 0.02 * (xx + yy) - 0.9 * np.exp(-((xx - 14) ** 2 + (yy - 12) ** 2) / 8.0)
    J[go] = -1.0
    return w, J


def test_stalls_at_a_local_minimum():
    w, J = _bowl_world()
    tr = descend(J, [[16.0, 15.0], [12.3, 9.1], [2.0, 3.0]], world=w)
    assert tr.outcome[:2] == (Outcome.STALLED, Outcome.STALLED)
    assert tr.labels[:2] == ("stalled", "stalled")
    for end in tr.end[:2]:
        assert np.linalg.norm(end - [14.0, 12.0]) < 1.0      # stopped at the minimum
    # detected quickly, not by a length cap: a few stall windows, far below max_length
    assert np.all(tr.length[:2] < 25.0)
    assert tr.outcome[2] is Outcome.GOAL and tr.goal[2] == 1
    assert tr.counts() == {"goal 1": 1, "obstacle": 0, "stalled": 2, "flat": 0, "max_length": 0}


def test_max_length_outcome():
    w, J = _bowl_world()
    tr = descend(J, [[16.0, 15.0]], world=w, max_length=0.9)
    assert tr.outcome == (Outcome.MAX_LENGTH,)
    assert tr.length[0] == pytest.approx(1.0)     # stops at the first step past the cap


def test_flat_field_is_reported_not_wandered():
    ob, go = _empty((9, 9))
    go[0, 0] = True
    w = World(ob, go)
    J = np.ones((9, 9))
    J[go] = -1.0
    tr = descend(J, [[6.0, 6.0]], world=w)
    assert tr.outcome == (Outcome.FLAT,) and tr.length[0] == 0.0
    # a policy makes it go: "auto" falls back to it where |∇J| underflows
    pol = np.zeros((9, 9, 2))
    pol[..., 0] = -1.0                             # towards row 0 (smaller y)
    tr2 = descend(J, [[0.0, 6.0]], world=w, policy=pol)
    assert tr2.outcome == (Outcome.GOAL,) and tr2.policy_steps[0] > 0
    assert tr2.length[0] == pytest.approx(5.5, abs=0.05)   # bends a little near the goal
    with pytest.raises(ValueError, match="needs a policy"):
        descend(J, [[6.0, 6.0]], world=w, direction="policy")


def _corridor_harmonic_measure(length):
    """h = P(hit the goal first) for the 3-wide corridor, solved here (M-matrix LU: relative
    precision), goal = column 0, edge = obstacle. Φ = 1 − 2h for costs +1 / −1."""
    from scipy.sparse import diags, identity, kron
    from scipy.sparse.linalg import splu

    ny, nx = 3, length - 1       # unknowns: columns 1..length-1

    def t(k):
        return diags([-np.ones(k - 1), 2 * np.ones(k), -np.ones(k - 1)], [-1, 0, 1])

    A = kron(identity(ny), t(nx)) + kron(t(ny), identity(nx))
    b = np.zeros((ny, nx))
    b[:, 0] = 1.0                  # goal column 0 holds h = 1
    # natural order, no pivoting: the LU factors of this M-matrix never cancel
    lu = splu(A.tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0)
    h = lu.solve(b.ravel()).reshape(ny, nx)
    full = np.ones((ny, length))
    full[:, 1:] = h
    return full


def test_long_corridor_flat_potential_and_log_space():
    L = 400
    ob, go = _empty((3, L))
    go[:, 0] = True
    w = World(ob, go)
    h = _corridor_harmonic_measure(L)
    assert h[1, -1] > 0 and h[1, -1] < 1e-100       # relative precision kept by the solve
    phi = 1.0 - 2.0 * h
    starts = w.to_world(np.array([[1.0, 10.0], [1.0, 200.0], [1.0, 399.0]]))
    tr = descend(phi, starts, world=w)
    # near the goal Φ is resolved and descent works; far away Φ == 1.0 to the last bit: flat
    assert tr.outcome[0] is Outcome.GOAL
    assert tr.outcome[1:] == (Outcome.FLAT, Outcome.FLAT)
    # log space keeps relative precision: −log h is an increasing transform of Φ
    psi = -np.log(np.maximum(h, 1e-300))
    psi[~w.free] = np.where(w.goal, 0.0, 800.0)[~w.free]
    tr2 = descend(psi, starts, world=w, edge_value=800.0)
    assert tr2.outcome == (Outcome.GOAL,) * 3
    # straight down the middle row (sliding on the valley, no zig-zag): length = distance
    np.testing.assert_allclose(tr2.length, [9.5, 199.5, 398.5], rtol=1e-9)
    assert np.all(np.abs(tr2.points[2][:, 1] - 1.0) < 1e-12)


# --------------------------------------------------------------------------- obstacles
def _maze_world():
    n = 24
    ob, go = _empty((n, n))
    ob[8, 0:18] = True          # wall with a gap at the right
    ob[16, 6:24] = True         # wall with a gap at the left
    ob[0:6, 12] = True          # a thin spur
    go[21, 20] = True
    return World(ob, go)


def test_paths_avoid_obstacles_through_a_maze():
    w = _maze_world()
    J = _geodesic_field(w)
    free = np.argwhere(w.free)
    starts = w.to_world(free[::3].astype(float))
    tr = descend(J, starts, world=w)
    assert all(o is Outcome.GOAL for o in tr.outcome), tr.counts()
    for pts in tr.points:
        assert not _inside_obstacle(w, _dense(pts)).any()
    # U-turns around the wall ends are not mistaken for stalls, and paths are not much longer
    # than the geodesic distance
    d = np.log(-J[tuple(free[::3].T)]) / np.log(0.9)
    assert np.all(tr.length <= d + 2.0)


def test_attractive_obstacle_is_hit():
    ob, go = _empty((9, 9))
    ob[4, 4] = True
    go[0, 0] = True
    w = World(ob, go, cost=np.where(ob, -5.0, np.where(go, -1.0, 0.0)))
    yy, xx = np.mgrid[0:9, 0:9].astype(float)
    J = -5.0 * 0.8 ** np.hypot(xx - 4, yy - 4)
    tr = descend(J, [[7.0, 6.0]], world=w)
    assert tr.outcome == (Outcome.OBSTACLE,)
    assert np.max(np.abs(tr.end[0] - [4.0, 4.0])) == pytest.approx(0.5, abs=1e-9)


def test_starts_validation():
    w = _maze_world()
    J = _geodesic_field(w)
    with pytest.raises(ValueError, match="obstacle cell"):
        descend(J, [[3.0, 8.0]], world=w)
    with pytest.raises(ValueError, match="off the map"):
        descend(J, [[-3.0, 8.0]], world=w)
    with pytest.raises(ValueError, match="shape"):
        descend(J, [[1.0, 2.0, 3.0]], world=w)
    with pytest.raises(ValueError, match="needs world"):
        descend(J, [[1.0, 2.0]])
    with pytest.raises(ValueError, match="step"):
        descend(J, [[1.0, 2.0]], world=w, step=2.0)
    tr = descend(J, [[20.2, 20.9]], world=w)       # inside the goal cell already
    assert tr.outcome == (Outcome.GOAL,) and tr.length[0] == 0 and len(tr.points[0]) == 1


def test_two_goals_numbered_in_raster_order():
    ob, go = _empty((15, 30))
    go[7, 0] = True          # goal 1 (first in raster order: row 7, col 0)
    go[12:14, 28] = True     # goal 2
    w = World(ob, go)
    lab, k = w.goal_labels()
    assert k == 2 and lab[7, 0] == 1
    J = _geodesic_field(w)
    tr = descend(J, [[3.0, 7.0], [26.0, 12.0], [14.0, 2.0]], world=w)
    assert tr.labels == ("goal 1", "goal 2", "goal 1")
    assert list(tr.goal) == [1, 2, 1]


def test_periodic_axis_crosses_the_seam():
    ob, go = _empty((5, 20))
    go[2, 1] = True
    w = World(ob, go, periodic=(False, True))
    yy, xx = np.mgrid[0:5, 0:20].astype(float)
    dx = np.minimum(np.abs(xx - 1), 20 - np.abs(xx - 1))
    J = -(0.9 ** np.hypot(dx, yy - 2))
    tr = descend(J, [[17.0, 2.0]], world=w)
    assert tr.outcome == (Outcome.GOAL,)
    assert tr.length[0] == pytest.approx(3.5, abs=1e-9)      # 17 → 19.5 ≡ −0.5 → 0.5
    assert np.all((tr.points[0][:, 0] >= -0.5) & (tr.points[0][:, 0] < 19.5))


def test_three_dimensional_descent():
    n = 9
    ob, go = _empty((n, n, n))
    go[4, 4, 4] = True
    ob[2, :, :] = True
    ob[2, 4, 4] = False       # a hole in the plane z = 2
    w = World(ob, go)
    zz, yy, xx = np.mgrid[0:n, 0:n, 0:n].astype(float)
    J = -(0.9 ** np.sqrt((xx - 4) ** 2 + (yy - 4) ** 2 + (zz - 4) ** 2))
    J[ob] = 1.0
    tr = descend(J, [[4.0, 4.0, 7.0], [6.0, 3.0, 6.0]], world=w)
    assert tr.outcome == (Outcome.GOAL, Outcome.GOAL)
    assert tr.length[0] == pytest.approx(2.5, abs=1e-9)
    for pts in tr.points:
        assert not _inside_obstacle(w, _dense(pts)).any()


# --------------------------------------------------------------------------- solved fields


@pytest.mark.parametrize("sigma", [0.0, 0.5])
def test_solved_value_descends_around_walls(sigma):
    w = _maze_world()
    sol = hjb.solve_hjb(w, sigma=sigma, gamma=0.95)
    free = np.argwhere(w.free)[::5]
    tr = descend(sol, w.to_world(free.astype(float)))
    for pts in tr.points:
        assert not _inside_obstacle(w, _dense(pts)).any()
    # discrete local minima of J (free nodes below all 4 neighbours; beyond the edge = +1)
    V = np.pad(sol.value, 1, constant_values=w.edge_cost)
    nb = np.minimum.reduce([V[:-2, 1:-1], V[2:, 1:-1], V[1:-1, :-2], V[1:-1, 2:]])
    minima = w.to_world(np.argwhere(w.free & (sol.value < nb)).astype(float))
    assert all(o is Outcome.GOAL for o in tr.outcome), tr.counts()
    if sigma == 0.0:
        assert len(minima) == 0
    else:
        # σ = 0.5: the dead end under the first wall holds a local minimum of J ("staying away
        # from walls is safer than moving"); J itself stalls right there, −log G (the default
        # field at σ > 0, tests/test_descent_goal_measure.py) arrives from everywhere
        assert len(minima) >= 1 and set(tr.fields) == {"log_goal_measure"}
        raw = descend(sol, w.to_world(free.astype(float)), field="value")
        stalled = [e for o, e in zip(raw.outcome, raw.end, strict=True) if o is Outcome.STALLED]
        assert set(raw.outcome) <= {Outcome.GOAL, Outcome.STALLED} and stalled
        for e in stalled:
            assert np.min(np.linalg.norm(minima - e, axis=1)) < 1.0


def test_solved_sigma0_long_corridor():
    ob, go = _empty((3, 400))
    go[:, 0] = True
    w = World(ob, go)
    sol = hjb.solve_hjb(w, sigma=0.0, gamma=0.95)
    tr = descend(sol, w.to_world(np.array([[1.0, 399.0], [0.0, 250.0]])))
    assert tr.outcome == (Outcome.GOAL, Outcome.GOAL)
    assert tr.length[0] == pytest.approx(398.5, rel=1e-6)
    assert tr.length[1] < 250.0


def test_harmonic_far_down_a_corridor_is_flat_on_phi_and_arrives_by_default():
    ob, go = _empty((3, 400))
    go[:, 0] = True
    w = World(ob, go)
    sol = harmonic.solve_harmonic(w)
    starts = w.to_world(np.array([[1.0, 20.0], [1.0, 300.0]]))
    raw = descend(sol, starts, field="value")  # Φ itself: equal to +1 to the last bit at x = 300
    assert raw.outcome[0] is Outcome.GOAL
    assert raw.outcome[1] is Outcome.FLAT
    tr = descend(sol, starts)  # the library's rule: −log h where Φ did not arrive
    assert tr.outcome == (Outcome.GOAL, Outcome.GOAL)
    assert tr.fields == ("value", "log_goal_measure")
    # straight down the middle row to the goal cell's face at x = 0.5
    assert tr.length == pytest.approx([19.5, 299.5], rel=1e-9)


# regression maps found by tests/test_completeness.py (printed top row first): a saddle of the
# bilinear interpolant next to a start node, and a valley floor level between two equal nodes
_SADDLE_MAP = """
#...........
#.##.....#.#
..#.#.#....#
..........#.
#....#..G...
.......#...#
.#..##......
............
.....#.....#
....#......#
..........##
#.......##.#
...........#
.....##....#
..#.#......#
#...#....#..
"""
_TIE_MAP = """
#.#..#.#....#.
#.#...#...#.#.
#.#.........#.
#.##.....#.##.
#.#.#.#.#...##
#.#.........#.
###..##....##.
###.........#.
#.#........#..
..#..#........
#.#...#.......
###...........
..#...#....G..
.##...........
#.#...........
#...#....#.G..
"""


def _text_world(text):
    rows = [r for r in text.strip().splitlines()][::-1]      # row 0 = smallest y
    grid = np.array([list(r) for r in rows])
    return World(grid == "#", grid == "G")


@pytest.mark.parametrize("text,start", [(_SADDLE_MAP, (9, 6)), (_TIE_MAP, (0, 5))])
def test_saddles_and_level_valleys_do_not_stop_descent(text, start):
    w = _text_world(text)
    sol = hjb.solve_hjb(w, sigma=0.0, gamma=0.95)
    tr = descend(sol, w.to_world(np.array([start], float)))
    assert tr.outcome == (Outcome.GOAL,)
    assert tr.length[0] < 20.0

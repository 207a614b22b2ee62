"""Dynamics: the corollary controller, the car on open maps and a maze, stuck cases, labels."""

import numpy as np
import pytest

from hjbplan.paths.dynamics import (
    CustomDynamics,
    HolonomicPoint,
    UnicycleCar,
    best_controls,
    simulate,
)
from hjbplan.paths.trajectory import Outcome, descend
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def maze(n=40):
    """A two-goal maze in the spirit of the paper's Figure 2: G1 top left behind a corridor, G2
    in an open area at the bottom right; walls are 2 cells thick."""
    s = n / 40
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)

    def r(y0, y1, x0, x1):
        ob[round(y0 * s) : round(y1 * s), round(x0 * s) : round(x1 * s)] = True

    r(28, 30, 0, 30)
    r(30, 37, 8, 10)
    r(18, 20, 10, 40)
    r(8, 10, 0, 28)
    go[round(32 * s) : round(35 * s), round(2 * s) : round(5 * s)] = True
    go[round(2 * s) : round(5 * s), round(33 * s) : round(36 * s)] = True
    return World(ob, go)


MAZE_STARTS = np.array([
    [5, 5, np.pi], [15, 25, np.pi], [35, 25, np.pi / 2], [35, 14, -np.pi / 2], [25, 35, 0.0],
    [5, 14, np.pi], [15, 3, np.pi / 2], [20, 38, np.pi], [37, 37, 0.0],
])


def test_unicycle_flow_is_the_exact_arc():
    car = UnicycleCar()
    s = np.array([[1.0, 2.0, 0.3], [0.0, 0.0, -2.0]])
    u = np.array([[0.8, 1.2], [0.5, 0.0]])
    got = car.flow(s, u, 0.7)
    # reference: the circle x = x0 + (v/w)(sin(th0 + w t) - sin th0), y = y0 - (v/w)(cos(...) - cos th0)
    x0, y0, th0 = s[0]
    v, om = u[0]
    t = 0.7
    ref0 = [x0 + v / om * (np.sin(th0 + om * t) - np.sin(th0)),
            y0 - v / om * (np.cos(th0 + om * t) - np.cos(th0)), th0 + om * t]
    ref1 = [0.5 * t * np.cos(-2.0), 0.5 * t * np.sin(-2.0), -2.0]   # straight line
    np.testing.assert_allclose(got, [ref0, ref1], atol=1e-12)


def test_corollary_argmin_against_naive_for_a_point_with_cost():
    # J linear: J = a.x, gradient exact for the bilinear interpolant; c(u) = c0 |u|
    n = 12
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    go[0, 0] = True
    w = World(ob, go, spacing=0.5)
    yy, xx = np.mgrid[0:n, 0:n] * 0.5
    a = np.array([-0.3, 0.1])
    J = a[0] * xx + a[1] * yy
    for c0 in (0.0, 0.2, 0.5):
        pt = HolonomicPoint(directions=16, cost_per_distance=c0)
        k = best_controls(pt, J, [[2.2, 3.1]], world=w, horizon=0.0)
        scores = [c0 * np.linalg.norm(u) + a @ u for u in pt.controls]
        assert k[0] == int(np.argmin(scores))
    # |grad J| = 0.316 < 0.5: stopping is optimal; > 0.2: moving is
    assert np.all(pt.controls[k[0]] == 0)


def test_custom_dynamics_equals_builtin_point():
    w = maze(20)
    sol = solve_harmonic(w)
    dirs = HolonomicPoint(directions=32).controls
    custom = CustomDynamics(lambda s, u: u, dirs, position_dim=2, max_speed=1.0)
    starts = np.array([[3.0, 3.0], [17.0, 12.0]])
    a = simulate(custom, sol, starts)
    b = simulate(HolonomicPoint(directions=32), sol, starts)
    assert a.labels == b.labels
    for pa, pb in zip(a.points, b.points, strict=True):
        np.testing.assert_allclose(pa, pb)


@pytest.mark.parametrize("field", ["harmonic", "sigma0.5"])
def test_car_reaches_a_goal_on_an_open_map_from_every_heading(field):
    n = 24
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    go[18:21, 18:21] = True
    w = World(ob, go)
    sol = solve_harmonic(w) if field == "harmonic" else solve_hjb(w, sigma=0.5, gamma=0.95)
    starts = np.array([[x, y, th] for x, y in ((4, 4), (4, 18), (15, 5))
                       for th in np.linspace(-np.pi, np.pi, 4, endpoint=False)])
    tr = simulate(UnicycleCar(speed=(0.2, 1.0), max_turn_rate=1.5), sol, starts)
    assert tr.labels == ("goal 1",) * len(starts)
    # headings actually turn: every start, those facing away from the goal included, ends facing
    # roughly towards it (cos of the angle to the bearing start → goal centre ≥ 0.8 measured)
    bearing = np.arctan2(19.0 - starts[:, 1], 19.0 - starts[:, 0])
    end_heading = np.array([s[-1, 2] for s in tr.states])
    assert np.any(np.cos(starts[:, 2] - bearing) < -0.9)        # some start faces away ...
    assert np.all(np.cos(end_heading - bearing) > 0.75), np.cos(end_heading - bearing)
    assert np.all(tr.time > 0)


@pytest.mark.parametrize("field", ["harmonic", "sigma0.5"])
def test_car_solves_the_maze_and_matches_the_points_labels(field):
    w = maze()
    sol = solve_harmonic(w) if field == "harmonic" else solve_hjb(w, sigma=0.5, gamma=0.95)
    car = simulate(UnicycleCar(speed=(0.2, 1.0), max_turn_rate=1.5), sol, MAZE_STARTS)
    assert car.reached.all()
    # the same goal as gradient descent of the same field from the same positions
    pts = descend(sol, MAZE_STARTS[:, :2])
    assert car.labels == pts.labels
    # the car never entered an obstacle cell on the way
    for p in car.points:
        idx = np.round(w.to_index(p)).astype(int)
        assert not w.obstacle[idx[:, 0], idx[:, 1]].any()


def test_running_cost_can_block_the_vehicle():
    """The paper's footnote: with c != 0 the minimiser can be 'stop' where |grad J| is small."""
    w = maze()
    sol = solve_harmonic(w)
    free_run = simulate(HolonomicPoint(), sol, MAZE_STARTS[:, :2])
    assert free_run.reached.all()
    costly = simulate(HolonomicPoint(cost_per_distance=0.01), sol, MAZE_STARTS[:, :2])
    assert Outcome.STALLED in costly.outcome
    assert costly.counts()["stalled"] >= 1
    stuck = [i for i, o in enumerate(costly.outcome) if o is Outcome.STALLED]
    # where it stopped, every moving control costs more than it gains: c > -grad J . u
    car = simulate(UnicycleCar(speed=(0.0, 1.0), cost_per_distance=0.01), sol, MAZE_STARTS)
    assert "stalled" in car.labels
    for i in stuck:
        end = costly.points[i][-1]
        k = best_controls(HolonomicPoint(cost_per_distance=0.01), sol, [end])
        assert np.all(HolonomicPoint().controls[k[0]] == 0)


def test_outcome_labels_obstacle_and_errors():
    n = 16
    ob = np.zeros((n, n), bool)
    ob[8, :] = True
    go = np.zeros((n, n), bool)
    go[14, 8] = True
    w = World(ob, go)
    # a field that pulls straight down into the wall: the point hits the obstacle
    yy, _ = np.mgrid[0:n, 0:n]
    J = (yy - 0.0) * 0.05
    tr = simulate(HolonomicPoint(), J, [[8.0, 12.0]], world=w)
    assert tr.labels == ("obstacle",)
    with pytest.raises(ValueError, match="obstacle"):
        simulate(HolonomicPoint(), J, [[8.0, 8.0]], world=w)
    with pytest.raises(ValueError, match="3-D|coordinates"):
        simulate(HolonomicPoint(3), J, [[8.0, 12.0, 0.0]], world=w)
    with pytest.raises(ValueError, match="world"):
        simulate(HolonomicPoint(), J, [[8.0, 12.0]])
    with pytest.raises(ValueError, match="speed"):
        UnicycleCar(speed=(1.0, 0.5))

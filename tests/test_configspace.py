"""Configuration spaces: the 2-link arm (periodic torus) and the 3-D building, both planners."""

import numpy as np
import pytest

from hjbplan.paths.trajectory import descend
from hjbplan.problems.configspace import (
    TwoLinkArm,
    arm_collision,
    arm_world,
    building_world,
    segment_distance,
)
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb

ARM = TwoLinkArm(1.0, 0.8, link_radius=0.05)
DISCS = [(1.4, 0.8, 0.3)]
POLYS = [np.array([[-1.5, -0.4], [-0.9, -0.4], [-0.9, 0.3], [-1.5, 0.3]])]


def test_forward_inverse_kinematics_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        _, tip = ARM.forward(q)
        sols = ARM.inverse(tip)
        for s in sols:
            np.testing.assert_allclose(ARM.forward(s)[1], tip, atol=1e-9)
        d = np.abs(np.mod(sols - q + np.pi, 2 * np.pi) - np.pi).max(axis=1)
        assert d.min() < 1e-7
    with pytest.raises(ValueError, match="out of reach"):
        ARM.inverse([3.0, 0.0])


def test_collision_matches_dense_sampling_of_the_links():
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, (400, 2))
    got = arm_collision(ARM, q, discs=DISCS, polygons=POLYS)
    elbow, tip = ARM.forward(q)
    t = np.linspace(0, 1, 400)[None, :, None]
    pts = np.concatenate([t * elbow[:, None], elbow[:, None] + t * (tip - elbow)[:, None]], axis=1)
    cx, cy, r = DISCS[0]
    d_disc = np.hypot(pts[..., 0] - cx, pts[..., 1] - cy).min(axis=1) - r
    (x0, y0), (x1, y1) = POLYS[0][0], POLYS[0][2]
    dx = np.maximum.reduce([x0 - pts[..., 0], pts[..., 0] - x1, np.zeros(pts.shape[:2])])
    dy = np.maximum.reduce([y0 - pts[..., 1], pts[..., 1] - y1, np.zeros(pts.shape[:2])])
    d_box = np.hypot(dx, dy).min(axis=1)
    ref_dist = np.minimum(d_disc, d_box)
    clear = np.abs(ref_dist - ARM.link_radius) > 0.01     # away from the sampling tolerance
    assert clear.sum() > 350
    np.testing.assert_array_equal(got[clear], (ref_dist <= ARM.link_radius)[clear])


def test_segment_distance_cases():
    assert segment_distance([0, 0], [2, 0], [1, -1], [1, 1]) == 0.0          # crossing
    assert segment_distance([0, 0], [1, 0], [0, 1], [1, 1]) == pytest.approx(1.0)  # parallel
    assert segment_distance([0, 0], [1, 0], [2, 1], [3, 1]) == pytest.approx(np.sqrt(2))


def test_configuration_space_is_periodic_and_paths_wrap():
    # one small disc below the base (arm pointing down collides); the goal and start are folded
    # configurations either side of the seam q2 = ±π
    w = arm_world(TwoLinkArm(1.0, 0.8), n=32, discs=[(0.0, -1.6, 0.15)], goal=[(0.0, 3.0)])
    assert w.periodic == (True, True) and w.shape == (32, 32)
    assert w.obstacle.any()
    for sol in (solve_harmonic(w), solve_hjb(w, sigma=0.0, gamma=0.95),
                solve_hjb(w, sigma=0.1, gamma=0.95)):
        tr = descend(sol, [[0.0, -3.0]])
        assert tr.labels == ("goal 1",)
        # through the seam: the short way (2π − 6 ≈ 0.28 rad), not 6 rad across the middle
        assert tr.length[0] < 0.5


@pytest.mark.parametrize("planner", ["harmonic", "hjb"])
def test_arm_planned_with_both_planners(planner):
    w = arm_world(ARM, n=48, discs=DISCS, polygons=POLYS, goal_tip=(-0.2, 1.5), goal_radius=0.2)
    assert 0.1 < w.obstacle.mean() < 0.5
    starts = np.array([[-0.3, 0.2], [0.0, -1.0], [-0.5, 1.5], [2.5, -2.5]])
    assert not arm_collision(ARM, starts, discs=DISCS, polygons=POLYS).any()
    sol = solve_harmonic(w) if planner == "harmonic" else solve_hjb(w, sigma=0.1, gamma=0.95)
    tr = descend(sol, starts)
    assert tr.reached.all()
    # every configuration along every path is collision-free in the workspace (checked exactly)
    for pts in tr.points:
        inner = pts[:-1]
        assert not arm_collision(ARM, inner, discs=DISCS, polygons=POLYS).any()
    # and the final configuration puts the tip near the target
    for pts in tr.points:
        _, tip = ARM.forward(pts[-1])
        assert np.linalg.norm(tip - [-0.2, 1.5]) < 0.5


@pytest.mark.parametrize("planner", ["harmonic", "hjb"])
def test_building_planned_through_the_stairwell(planner):
    b = building_world()
    w = b.world
    assert w.ndim == 3
    sol = solve_harmonic(w) if planner == "harmonic" else solve_hjb(w, sigma=0.5, gamma=0.95)
    tr = descend(sol, [b.start])
    assert tr.reached.all()
    pts = tr.points[0]
    idx = w.to_index(pts)                     # (z, y, x)
    slab = b.floor_height - 1
    crossing = np.abs(idx[:, 0] - slab) < 0.5
    assert crossing.any()
    sy, sx = b.stairwell
    yi, xi = np.round(idx[crossing, 1]).astype(int), np.round(idx[crossing, 2]).astype(int)
    assert np.all((yi >= sy.start) & (yi < sy.stop) & (xi >= sx.start) & (xi < sx.stop))
    assert pts[-1, 2] >= slab * w.spacing     # ends on the upper floor
    with pytest.raises(ValueError, match="floors"):
        building_world(floors=1)

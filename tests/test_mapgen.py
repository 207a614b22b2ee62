"""Procedural maps: determinism, connectivity (naive BFS), the perfect-maze tree property, scaling."""

from collections import deque

import numpy as np
import pytest

from hjbplan.problems.mapgen import connect_to_goal, long_maze, open_room, random_map, scaled
from hjbplan.world import World


def _reachable(obstacle, goal):
    """Naive breadth-first search from every goal cell over free cells (4-neighbours)."""
    ny, nx = obstacle.shape
    seen = goal.copy()
    q = deque(map(tuple, np.argwhere(goal)))
    while q:
        r, c = q.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < ny and 0 <= cc < nx and not obstacle[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                q.append((rr, cc))
    return seen


GENERATORS = [
    lambda: open_room(48, walls=4, seed=3),
    lambda: random_map(48, 0.35, seed=5),
    lambda: long_maze(49, 3, seed=2),
    lambda: long_maze(40, 2, seed=1, wall_width=2),
]


@pytest.mark.parametrize("make", GENERATORS)
def test_every_free_cell_reaches_a_goal(make):
    w = make()
    assert isinstance(w, World)
    reach = _reachable(w.obstacle, w.goal)
    assert np.all(reach[w.free]), "a free cell cannot reach any goal"
    assert w.goal.any() and w.free.sum() > 0.2 * w.free.size


@pytest.mark.parametrize("make", GENERATORS)
def test_same_arguments_same_map(make):
    a, b = make(), make()
    assert np.array_equal(a.obstacle, b.obstacle) and np.array_equal(a.goal, b.goal)


def test_seeds_change_the_map():
    assert not np.array_equal(random_map(40, 0.3, 0).obstacle, random_map(40, 0.3, 1).obstacle)
    assert not np.array_equal(long_maze(41, 3, 0).obstacle, long_maze(41, 3, 1).obstacle)
    assert not np.array_equal(open_room(64, seed=0).obstacle, open_room(64, seed=1).obstacle)


def test_long_maze_is_a_perfect_maze():
    # corridors and walls 1 cell wide: the free cells (goal included) form a tree under
    # 4-adjacency: connected, and #edges = #nodes - 1 (no loops)
    w = long_maze(41, 1, seed=7)
    passable = ~w.obstacle
    nodes = int(passable.sum())
    edges = int((passable[1:, :] & passable[:-1, :]).sum() + (passable[:, 1:] & passable[:, :-1]).sum())
    assert edges == nodes - 1
    assert np.all(_reachable(w.obstacle, w.goal)[passable])
    # 20 x 20 rooms: every room interior is free
    assert nodes == 20 * 20 + 20 * 20 - 1


def test_long_maze_has_long_paths():
    # a perfect maze from a depth-first search: the path from the far corner to the goal is
    # much longer than the straight-line distance
    w = long_maze(81, 1, seed=0)
    ny, nx = w.shape
    dist = np.full(w.shape, -1)
    q = deque(map(tuple, np.argwhere(w.goal)))
    for r, c in q:
        dist[r, c] = 0
    while q:
        r, c = q.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < ny and 0 <= cc < nx and not w.obstacle[rr, cc] and dist[rr, cc] < 0:
                dist[rr, cc] = dist[r, c] + 1
                q.append((rr, cc))
    assert dist.max() > 4 * (ny + nx)


def test_random_map_density():
    n, p = 200, 0.3
    w = random_map(n, p, seed=0)
    frac = w.obstacle.mean()
    # filling cut-off pockets only adds obstacles; the goal's free ring removes a few
    assert p - 0.01 < frac < p + 0.08
    assert random_map(40, 0.0, seed=0).obstacle.sum() == 0


def test_random_map_blocks():
    w = random_map(64, 0.3, seed=4, block=4)
    ob = w.obstacle
    # away from the goal's free ring every 4x4 tile is uniform: free components are unions of
    # whole free tiles, so filling cut-off pockets fills whole tiles too
    q = ob[:32, :32].reshape(8, 4, 8, 4)
    uniform = q.all(axis=(1, 3)) | ~q.any(axis=(1, 3))
    assert uniform.all()
    assert 0.2 < ob[:32, :32].mean() < 0.8


def test_open_room_walls_and_goal():
    empty = open_room(32, walls=0)
    assert empty.obstacle.sum() == 0
    w = open_room(64, walls=3, seed=0)
    rows = np.flatnonzero(w.obstacle.any(axis=1))
    assert 1 <= rows.size <= 3  # three 1-cell-thick horizontal baffles (may coincide)
    assert w.goal.sum() == 4 and not (w.goal & w.obstacle).any()


def test_connect_to_goal_fills_pockets():
    ob = np.zeros((7, 7), bool)
    ob[2:5, 2:5] = True
    ob[3, 3] = False  # an enclosed pocket
    goal = np.zeros((7, 7), bool)
    goal[0, 0] = True
    out = connect_to_goal(ob, goal)
    assert out[3, 3] and out.sum() == ob.sum() + 1


def test_scaled_kron_blocks_and_spacing():
    base = open_room(16, walls=2, seed=1, spacing=0.5)
    w = scaled(base, 3)
    assert w.shape == (48, 48) and w.spacing == 0.5
    assert np.array_equal(w.obstacle[::3, ::3], base.obstacle)
    assert np.array_equal(w.obstacle[2::3, 1::3], base.obstacle)
    assert np.array_equal(w.goal[1::3, 2::3], base.goal)
    assert scaled(base, 2, keep_spacing=False).spacing == 0.25
    cost = np.where(base.goal, -2.0, np.where(base.obstacle, 1.0, 0.0))
    w2 = scaled(base.replace(cost=cost), 2)
    assert np.all(w2.cost[w2.goal] == -2.0)
    assert scaled(base, 1).shape == base.shape


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: open_room(4), "at least 8"),
        (lambda: open_room(16, walls=-1), "walls"),
        (lambda: random_map(16, 0.9), "density"),
        (lambda: random_map(16, 0.3, block=0), "block"),
        (lambda: long_maze(16, 0), "corridor_width"),
        (lambda: long_maze(9, 4), "too small"),
        (lambda: scaled(open_room(16), 0), "positive integer"),
    ],
)
def test_bad_arguments_say_what_is_wrong(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_non_integer_size_is_a_type_error():
    with pytest.raises(TypeError, match="integer"):
        open_room(16.5)
    with pytest.raises(TypeError, match="World"):
        scaled(np.zeros((3, 3)), 2)

"""MapData, point placement, goal rasterisation and the hand-off to World."""

from __future__ import annotations

import numpy as np
import pytest

from hjbplan.maps import Goal, MapData, PointError, goal_mask, point_to_index
from hjbplan.world import World


@pytest.fixture
def room():
    ob = np.zeros((6, 8), bool)
    ob[2, 2:6] = True  # a wall at y = origin_y + 2 * 0.5
    return MapData(ob, resolution=0.5, origin=(1.0, -1.0), source="room.txt")


def test_point_to_index_nearest_node_and_faces(room):
    assert point_to_index(room, (1.0, -1.0)) == (0, 0)
    assert point_to_index(room, (1.0 + 3 * 0.5 + 0.2, -1.0 + 4 * 0.5 - 0.2)) == (4, 3)
    # the outer faces of the edge cells belong to the map; a hair beyond does not
    assert point_to_index(room, (1.0 - 0.25, -1.0 - 0.25)) == (0, 0)
    assert point_to_index(room, (1.0 + 7.5 * 0.5, -1.0 + 5.5 * 0.5)) == (5, 7)
    for p in [(1.0 - 0.2500001, 0.0), (0.0 + 5.0, 0.0), (2.0, -1.26), (2.0, 1.76)]:
        with pytest.raises(
            PointError, match=r"outside the map 'room\.txt'.*x in \[0\.75, 4\.75\]"
        ) as e:
            point_to_index(room, p, name="start")
        assert e.value.reason == "outside" and str(e.value).startswith("start")


def test_point_to_index_require_free_and_invalid(room):
    wall = (1.0 + 3 * 0.5, -1.0 + 2 * 0.5)
    assert point_to_index(room, wall) == (2, 3)
    with pytest.raises(PointError, match="obstacle") as e:
        point_to_index(room, wall, require_free=True)
    assert e.value.reason == "obstacle"
    for bad in [(np.nan, 0.0), (0.0,), ("a", 1.0)]:
        with pytest.raises(PointError) as e:
            point_to_index(room, bad)
        assert e.value.reason == "invalid"


def naive_disc(m, x, y, r):
    out = np.zeros(m.shape, bool)
    for row in range(m.height):
        for col in range(m.width):
            px, py = m.origin[0] + col * m.resolution, m.origin[1] + row * m.resolution
            out[row, col] = (px - x) ** 2 + (py - y) ** 2 <= r * r and not m.obstacle[row, col]
    return out


@pytest.mark.parametrize(
    "x, y, r", [(2.3, 0.4, 0.8), (1.0, -1.0, 1.3), (4.6, 1.6, 0.51), (3.0, 0.0, 2.0)]
)
def test_goal_discs_match_a_naive_raster(room, x, y, r):
    mask, labels = goal_mask(room, [(x, y, r)])
    np.testing.assert_array_equal(mask, naive_disc(room, x, y, r))
    np.testing.assert_array_equal(labels, mask.astype(np.int32))


def test_goal_radius_zero_and_tiny_disc_select_the_nearest_node(room):
    for spec in [(2.6, 0.6), (2.6, 0.6, 0.0), (2.6, 0.6, 0.1)]:
        mask, _ = goal_mask(room, [spec])
        assert mask.sum() == 1 and mask[point_to_index(room, (2.6, 0.6))]


def test_goal_labels_overlap_and_costs(room):
    goals = [Goal(1.5, 1.5, 0.6), (3.0, 1.5, 1.0, -2.0), Goal(4.5, -1.0, label=7, cost=-0.5)]
    mask, labels = goal_mask(room, goals)
    assert set(np.unique(labels)) == {0, 1, 2, 7}
    # where discs 1 and 2 overlap, the earlier goal keeps the node
    overlap = naive_disc(room, 1.5, 1.5, 0.6) & naive_disc(room, 3.0, 1.5, 1.0)
    assert overlap.any() and (labels[overlap] == 1).all()
    w = room.to_world(goals)
    assert isinstance(w, World)
    assert np.all(w.cost[labels == 1] == -1.0)
    assert np.all(w.cost[labels == 2] == -2.0)
    assert np.all(w.cost[labels == 7] == -0.5)
    assert np.all(w.cost[room.obstacle] == 1.0)


def test_goal_errors(room):
    with pytest.raises(PointError, match="lies on an obstacle") as e:
        goal_mask(room, [(1.0 + 3 * 0.5, 0.0)])
    assert e.value.reason == "obstacle"
    with pytest.raises(PointError, match="already cover"):
        goal_mask(room, [(2.0, 1.0, 1.0), (2.0, 1.0, 0.2)])
    with pytest.raises(PointError, match="outside"):
        goal_mask(room, [(100.0, 0.0, 1.0)])
    with pytest.raises(PointError, match="radius"):
        goal_mask(room, [(2.0, 1.0, -1.0)])
    with pytest.raises(PointError, match="no goal given"):
        goal_mask(room, [])


def test_to_world_geometry_matches_the_map(room):
    w = room.to_world([(2.0, 1.0)])
    assert w.spacing == room.resolution and w.origin == room.origin
    np.testing.assert_array_equal(w.obstacle, room.obstacle)
    # World and MapData place every node at the same world point
    rows, cols = np.mgrid[0 : room.height, 0 : room.width]
    np.testing.assert_allclose(w.to_world(np.stack([rows, cols], -1)), room.node_xy(rows, cols))
    assert room.extent == w.extent


def test_to_world_with_arrays_and_file_goals(room):
    g = np.zeros(room.shape, bool)
    g[5, 7] = True
    assert room.to_world(g).goal[5, 7]
    lab = np.zeros(room.shape, np.int32)
    lab[5, 0] = 3
    assert room.to_world(lab).goal.sum() == 1
    with pytest.raises(ValueError, match="marks no goal"):
        room.to_world()
    with pytest.raises(ValueError, match="shape"):
        room.to_world(np.zeros((2, 2), bool))
    m = room.replace(goal_labels=lab)
    assert m.to_world().goal[5, 0]
    m = room.replace(goals=(Goal(4.5, 1.5),))
    assert m.to_world().goal[5, 7]


def test_mapdata_validation():
    ob = np.zeros((2, 3), bool)
    with pytest.raises(ValueError, match="2-D"):
        MapData(np.zeros(3, bool))
    with pytest.raises(ValueError, match="resolution"):
        MapData(ob, resolution=float("nan"))
    with pytest.raises(ValueError, match="origin"):
        MapData(ob, origin=(0.0,))
    with pytest.raises(ValueError, match=r"boolean mask of 0/1 values; it holds 2 at index \(0, 1\)"):
        MapData(np.array([[0, 2, 0], [0, 0, 0]]))
    # the one mask rule (hjbplan.world.as_mask): a 0/1 array reads as the same mask as in World
    ob = MapData(np.array([[0, 1, 0], [0, 0, 0]])).obstacle
    assert ob.tolist() == [[False, True, False], [False] * 3]
    bad = np.zeros((2, 3), np.int32)
    bad[0, 0] = 1
    with pytest.raises(ValueError, match="obstacle cells"):
        MapData(~ob, goal_labels=bad)
    m = MapData(ob, meta={"a": 1})
    assert not m.obstacle.flags.writeable
    with pytest.raises(TypeError):
        m.meta["b"] = 2  # read-only view


def test_to_world_accepts_a_float_array_of_goal_rows(room):
    w = room.to_world(np.array([[4.5, 1.5, 0.0, -3.0], [1.0, -1.0, 0.0, -1.0]]))
    assert w.goal[5, 7] and w.goal[0, 0] and w.goal.sum() == 2
    assert w.cost[5, 7] == -3.0 and w.cost[0, 0] == -1.0

import numpy as np
import pytest

from hjbplan import World


def masks(shape=(4, 5)):
    return np.zeros(shape, bool), np.zeros(shape, bool)


def test_shapes_must_match():
    ob, _ = masks()
    with pytest.raises(ValueError, match="same shape"):
        World(ob, np.zeros((4, 4), bool))


def test_no_free_cell():
    ob, goal = masks()
    ob[:] = True
    ob[0, 0] = False
    goal[0, 0] = True
    with pytest.raises(ValueError, match="no free cell"):
        World(ob, goal)


def test_goal_inside_obstacle():
    ob, goal = masks()
    ob[1, 1] = goal[1, 1] = True
    with pytest.raises(ValueError, match=r"both goal and obstacle \(first at index \(1, 1\)\)"):
        World(ob, goal)


def test_no_goal():
    ob, goal = masks()
    with pytest.raises(ValueError, match="no goal"):
        World(ob, goal)


def test_nan_cost_on_boundary():
    ob, goal = masks()
    goal[0, 0] = True
    ob[2, 2] = True
    cost = np.zeros(ob.shape)
    cost[2, 2] = np.nan
    with pytest.raises(ValueError, match="NaN, infinite"):
        World(ob, goal, cost=cost)
    cost[2, 2] = 1.0
    cost[3, 3] = np.nan  # free cells are ignored
    w = World(ob, goal, cost=cost)
    assert w.cost[3, 3] == 0 and w.cost[2, 2] == 1.0


@pytest.mark.parametrize("spacing", [0.0, -1.0, np.nan, np.inf])
def test_bad_spacing(spacing):
    ob, goal = masks()
    goal[0, 0] = True
    with pytest.raises(ValueError, match="spacing"):
        World(ob, goal, spacing=spacing)


def test_non_boolean_mask():
    ob, goal = masks()
    goal[0, 0] = True
    with pytest.raises(ValueError, match="boolean mask"):
        World(ob.astype(float) + 0.5, goal)


def test_reflecting_must_be_obstacle():
    ob, goal = masks()
    goal[0, 0] = True
    refl = np.zeros_like(ob)
    refl[2, 2] = True
    with pytest.raises(ValueError, match="only obstacle cells can reflect"):
        World(ob, goal, reflecting=refl)


def test_default_costs_and_coordinates():
    ob, goal = masks((3, 4))
    ob[0, 0] = True
    goal[2, 3] = True
    w = World(ob, goal, spacing=0.5, origin=(10.0, 20.0))
    assert w.cost[0, 0] == 1.0 and w.cost[2, 3] == -1.0
    # row = y, column = x, row 0 at the smallest y
    np.testing.assert_allclose(w.to_world([2, 3]), [11.5, 21.0])
    np.testing.assert_allclose(w.to_index([11.5, 21.0]), [2, 3])
    assert w.extent == (9.75, 11.75, 19.75, 21.25)


def test_goal_labels_in_raster_order():
    ob, goal = masks((5, 5))
    goal[4, 0] = True      # second in raster order
    goal[0, 3:5] = True    # first (lowest row)
    labels, k = World(ob, goal).goal_labels()
    assert k == 2 and labels[0, 3] == 1 and labels[4, 0] == 2


def test_arrays_are_read_only():
    ob, goal = masks()
    goal[0, 0] = True
    w = World(ob, goal)
    with pytest.raises(ValueError):
        w.obstacle[1, 1] = True
    ob[1, 1] = True  # the caller's array is not aliased
    assert not w.obstacle[1, 1]


def test_goal_reachable_marks_exactly_the_regions_that_touch_a_goal():
    ob = np.zeros((5, 7), bool)
    ob[:, 3] = True                      # a wall splits the map in two
    goal = np.zeros_like(ob)
    goal[2, 6] = True                    # the goal is on the right
    r = World(ob, goal).goal_reachable
    assert r[:, 4:].all() and not r[:, :4].any()   # left half walled off, the wall itself not

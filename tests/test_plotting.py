"""Plot orientation: on an asymmetric map the rendered pixels put every cell where its world
coordinates say (``origin="lower"``: row 0 at the bottom, x to the right, metres on the axes)."""

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from hjbplan.plotting import plot_solution, plot_world
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.world import World

OBSTACLE_RGB = np.array([0.1, 0.1, 0.1]) * 255
GOAL_RGB = np.array([0.95, 0.75, 0.1]) * 255
SPACING, ORIGIN = 0.5, (-2.0, 5.0)


def corner_world():
    """20 rows × 30 columns (not square, so a transposed image cannot pass): a 6×8 obstacle block
    in the top-right corner (largest x and y) and a 4×4 goal in the bottom-left (smallest x, y)."""
    ob = np.zeros((20, 30), bool)
    ob[13:19, 21:29] = True
    goal = np.zeros_like(ob)
    goal[1:5, 1:5] = True
    return World(ob, goal, spacing=SPACING, origin=ORIGIN)


def render(fig):
    """RGB pixels of ``fig`` (row 0 = top of the picture) drawn on an Agg canvas."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].astype(float)


def pixel_at(img, ax, xy):
    """The pixel where the world point ``xy`` (metres) is drawn on ``ax``."""
    x, y = ax.transData.transform(np.asarray(xy, float))
    return img[int(img.shape[0] - y), int(x)]


def world_point(world, row, col):
    return world.to_world(np.array([row, col], float))


def assert_corners(img, ax, world):
    # obstacle centre (row 15.5, col 24.5): top right; goal centre (row 2.5, col 2.5): bottom left
    ob_xy, goal_xy = world_point(world, 15.5, 24.5), world_point(world, 2.5, 2.5)
    np.testing.assert_allclose(ob_xy, [10.25, 12.75])
    np.testing.assert_allclose(pixel_at(img, ax, ob_xy), OBSTACLE_RGB, atol=2)
    np.testing.assert_allclose(pixel_at(img, ax, goal_xy), GOAL_RGB, atol=2)
    # ... and not mirrored: the opposite corners hold neither colour
    for row, col in ((2.5, 24.5), (15.5, 2.5)):
        p = pixel_at(img, ax, world_point(world, row, col))
        assert np.abs(p - OBSTACLE_RGB).max() > 30 and np.abs(p - GOAL_RGB).max() > 30, (row, col, p)
    # the picture as a whole: dark pixels only in the top-right quadrant, gold only bottom-left
    x0, y0 = ax.transData.transform([world.extent[0], world.extent[2]])
    x1, y1 = ax.transData.transform([world.extent[1], world.extent[3]])
    H = img.shape[0]
    box = img[int(H - y1) + 1 : int(H - y0) - 1, int(x0) + 1 : int(x1) - 1]
    dark = np.all(np.abs(box - OBSTACLE_RGB) < 3, axis=-1)
    gold = np.all(np.abs(box - GOAL_RGB) < 3, axis=-1)
    r, c = np.nonzero(dark)
    assert dark.sum() > 100 and r.max() < box.shape[0] / 2 and c.min() > box.shape[1] / 2
    r, c = np.nonzero(gold)
    assert gold.sum() > 50 and r.min() > box.shape[0] / 2 and c.max() < box.shape[1] / 2


def test_plot_world_puts_the_obstacle_top_right_and_the_value_increasing_upwards():
    w = corner_world()
    value = np.repeat(np.arange(20, dtype=float)[:, None], 30, axis=1)     # y grows upwards
    fig = Figure(figsize=(6, 4), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    plot_world(ax, w, value=value)
    assert ax.get_xlim() == pytest.approx((-2.25, 12.75)) and ax.get_ylim() == pytest.approx((4.75, 14.75))
    img = render(fig)
    assert_corners(img, ax, w)
    # the value image: row 0 (bottom) in the colormap's low colour, row 19 (top) in its high one
    cmap = colormaps["viridis"]
    for row, frac in ((0, 0.0), (19, 1.0), (10, 10 / 19)):
        want = np.array(cmap(frac)[:3]) * 255
        np.testing.assert_allclose(pixel_at(img, ax, world_point(w, row, 10)), want, atol=3)


def test_plot_solution_draws_the_same_orientation():
    w = corner_world()
    fig = plot_solution(solve_harmonic(w), streamlines=False)
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx(w.extent[:2]) and ax.get_ylim() == pytest.approx(w.extent[2:])
    img = render(fig)
    plt.close(fig)
    assert_corners(img, ax, w)


def test_plotting_refuses_a_three_dimensional_world():
    w = World(np.zeros((3, 4, 5), bool), np.eye(1, 60, 7, dtype=bool).reshape(3, 4, 5))
    with pytest.raises(ValueError, match="plotting supports 2-D worlds"):
        plot_world(Figure().add_subplot(), w)

"""Seeded procedural maps for tests and benchmarks: open rooms, random clutter, long mazes.

Every generator returns a :class:`~hjbplan.world.World` of shape ``(n, n)`` (2-D, axis 0 = y with
row 0 at the smallest y, axis 1 = x — the convention of :mod:`hjbplan.world`), with grid step
``spacing`` (δ, metres; default 1). The same arguments (and seed) always give the same map.
Obstacle cells carry the default terminal cost +1, goal cells −1; beyond the array edge is an
absorbing obstacle of cost +1.

Generators that can leave free cells cut off from the goal (``random_map``) turn those cells into
obstacles, so that every free cell of a generated map can reach a goal (the shortest-path value is
finite everywhere and scikit-fmm and hjbplan see the same domain). ``open_room`` and
``long_maze`` are connected by construction (asserted in the tests).

Examples
--------
>>> from hjbplan.problems.mapgen import open_room, random_map, long_maze, scaled
>>> w = open_room(32)
>>> w.shape
(32, 32)
>>> scaled(w, 2).shape
(64, 64)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ..world import World

__all__ = ["open_room", "random_map", "long_maze", "scaled", "connect_to_goal"]


def _check_n(n: int, minimum: int = 8) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        raise TypeError(f"n (the side length in cells) must be an integer; got {n!r}")
    if n < minimum:
        raise ValueError(f"n must be at least {minimum} cells; got {n}")
    return int(n)


def _goal_square(n: int, side: int | None = None) -> NDArray[np.bool_]:
    """A square goal of ``side`` cells (default max(2, n // 32)) near the top-right corner."""
    s = max(2, n // 32) if side is None else int(side)
    goal = np.zeros((n, n), bool)
    lo = n - 1 - max(1, n // 16) - s
    goal[lo : lo + s, lo : lo + s] = True
    return goal


def connect_to_goal(obstacle: NDArray[np.bool_], goal: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Obstacle mask with every free cell that cannot reach a goal (4-connectivity) made obstacle.

    Parameters
    ----------
    obstacle, goal : ndarray of bool, same shape (any dimension)

    Returns
    -------
    ndarray of bool
        ``obstacle`` plus the free cells in components of ``~obstacle`` that hold no goal cell.
    """
    passable = ~obstacle
    labels, _ = ndimage.label(passable)  # face connectivity (the stencil's neighbours)
    keep = np.unique(labels[goal & passable])
    keep = keep[keep > 0]
    reach = np.isin(labels, keep)
    return obstacle | (passable & ~reach)


def open_room(n: int, walls: int = 3, *, seed: int = 0, spacing: float = 1.0) -> World:
    """An ``n × n`` room with a few straight walls (baffles) sticking out of alternate sides.

    Parameters
    ----------
    n : int
        Side length in cells (≥ 8).
    walls : int
        Number of interior walls (0 = an empty room). Each is horizontal, ``max(1, n // 128)``
        cells thick, attached to the left or right side (alternating, the first to the left) and
        covers a seeded 60–80 % of the width, so the free space stays one connected region.
        Walls sit at roughly even heights, jittered by the seed.
    seed : int
        Seed of the wall heights and lengths.
    spacing : float
        Grid step δ in metres.

    Returns
    -------
    World
        Goal: a square of ``max(2, n // 32)`` cells near the top-right corner.
    """
    n = _check_n(n)
    if isinstance(walls, bool) or not isinstance(walls, int | np.integer) or walls < 0:
        raise ValueError(f"walls must be a non-negative integer; got {walls!r}")
    rng = np.random.default_rng(seed)
    ob = np.zeros((n, n), bool)
    thick = max(1, n // 128)
    goal = _goal_square(n)
    for k in range(int(walls)):
        frac = (k + 1) / (int(walls) + 1) + rng.uniform(-0.25, 0.25) / (int(walls) + 1)
        pos = int(np.clip(round(frac * n), 1, n - 1 - thick))
        length = int(round(rng.uniform(0.6, 0.8) * n))
        if k % 2 == 0:
            ob[pos : pos + thick, :length] = True
        else:
            ob[pos : pos + thick, n - length :] = True
    ob &= ~goal
    ob = connect_to_goal(ob, goal)
    return World(ob, goal, spacing=spacing)


def random_map(n: int, density: float = 0.3, seed: int = 0, *, block: int = 1,
               spacing: float = 1.0) -> World:
    """A dense random map: independent obstacle blocks, kept connected to the goal.

    Parameters
    ----------
    n : int
        Side length in cells (≥ 8).
    density : float
        Probability in ``[0, 0.55]`` that a ``block × block`` tile is an obstacle (above ≈ 0.4 for
        ``block = 1`` the free space breaks into islands, most of which are then filled).
    seed : int
        Seed of the random tiles.
    block : int
        Tile size in cells (1 = cell-level clutter).
    spacing : float
        Grid step δ in metres.

    Returns
    -------
    World
        Goal: a square near the top-right corner (kept free, with a free ring around it); free
        cells that cannot reach it are made obstacles.
    """
    n = _check_n(n)
    density = float(density)
    if not (0.0 <= density <= 0.55):
        raise ValueError(f"density must lie in [0, 0.55] (fraction of obstacle tiles); got {density}")
    if isinstance(block, bool) or not isinstance(block, int | np.integer) or block < 1:
        raise ValueError(f"block must be a positive integer; got {block!r}")
    rng = np.random.default_rng(seed)
    nt = -(-n // block)
    tiles = rng.random((nt, nt)) < density
    ob = np.kron(tiles, np.ones((block, block), bool))[:n, :n]
    goal = _goal_square(n)
    ob &= ~ndimage.binary_dilation(goal, iterations=2)
    ob = connect_to_goal(ob, goal)
    return World(ob, goal, spacing=spacing)


def _perfect_maze(cells: int, rng: np.random.Generator) -> tuple[NDArray, NDArray]:
    """Randomised depth-first search (a 'recursive backtracker') on ``cells × cells`` rooms.

    Returns ``(open_east, open_north)``, bool ``(cells, cells)``: whether the wall to the east
    (+column) / north (+row) of a room is removed. The backtracker gives a perfect maze (a
    spanning tree: one path between any two rooms) with long winding corridors.
    """
    open_e = np.zeros((cells, cells), bool)
    open_n = np.zeros((cells, cells), bool)
    seen = np.zeros((cells, cells), bool)
    seen[0, 0] = True
    stack = [(0, 0)]
    moves = ((0, 1), (0, -1), (1, 0), (-1, 0))
    rand = rng.random  # draws in chunks for speed
    buf = rand(4096)
    k = 0
    while stack:
        r, c = stack[-1]
        opts = [(dr, dc) for dr, dc in moves
                if 0 <= r + dr < cells and 0 <= c + dc < cells and not seen[r + dr, c + dc]]
        if not opts:
            stack.pop()
            continue
        if k == buf.size:
            buf, k = rand(4096), 0
        dr, dc = opts[int(buf[k] * len(opts))]
        k += 1
        nr, nc = r + dr, c + dc
        if dc == 1:
            open_e[r, c] = True
        elif dc == -1:
            open_e[r, nc] = True
        elif dr == 1:
            open_n[r, c] = True
        else:
            open_n[nr, c] = True
        seen[nr, nc] = True
        stack.append((nr, nc))
    return open_e, open_n


def long_maze(n: int, corridor_width: int = 3, seed: int = 0, *, wall_width: int = 1,
              spacing: float = 1.0) -> World:
    """A long thin perfect maze (randomised depth-first search) filling an ``n × n`` grid.

    Parameters
    ----------
    n : int
        Side length in cells (≥ 8).
    corridor_width : int
        Corridor width in cells (≥ 1).
    seed : int
        Seed of the maze.
    wall_width : int
        Wall thickness in cells (≥ 1).
    spacing : float
        Grid step δ in metres.

    Returns
    -------
    World
        ``(n − wall) // (corridor + wall)`` rooms per side; cells left over at the top and right
        are obstacle. The goal is the room farthest (in raster order) from the maze's start room,
        i.e. the top-right room; there is exactly one corridor path between any two rooms.
    """
    n = _check_n(n)
    for name, v in (("corridor_width", corridor_width), ("wall_width", wall_width)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    pitch = corridor_width + wall_width
    cells = (n - wall_width) // pitch
    if cells < 2:
        raise ValueError(
            f"n = {n} is too small for corridors of {corridor_width} and walls of {wall_width} "
            f"cells (fewer than 2 rooms per side); use n >= {2 * pitch + wall_width}"
        )
    rng = np.random.default_rng(seed)
    open_e, open_n = _perfect_maze(cells, rng)
    w, cw = wall_width, corridor_width
    core = np.ones((cells * pitch, cells * pitch), bool)
    view = core.reshape(cells, pitch, cells, pitch)  # (room row, row in room, room col, col)
    # room interiors
    view[:, w:, :, w:] = False
    # openings: east wall of room (r, c) lies in the first w columns of room (r, c+1)
    east = np.zeros((cells, cells), bool)
    east[:, 1:] = open_e[:, :-1]
    north = np.zeros((cells, cells), bool)
    north[1:, :] = open_n[:-1, :]
    v_e = view[:, w:, :, :w]
    v_e[np.broadcast_to(east[:, None, :, None], v_e.shape)] = False
    v_n = view[:, :w, :, w:]
    v_n[np.broadcast_to(north[:, None, :, None], v_n.shape)] = False
    ob = np.ones((n, n), bool)
    ob[: cells * pitch, : cells * pitch] = core
    goal = np.zeros((n, n), bool)
    r0 = (cells - 1) * pitch + w
    goal[r0 : r0 + cw, r0 : r0 + cw] = True
    ob &= ~goal
    return World(ob, goal, spacing=spacing)


def scaled(world: World, k: int, *, keep_spacing: bool = True) -> World:
    """The world refined by an integer factor ``k``: every cell becomes a ``k × ... × k`` block.

    Parameters
    ----------
    world : World
    k : int
        Refinement factor (≥ 1).
    keep_spacing : bool
        True (default): keep δ, so the map is ``k`` times larger in metres (the same maze,
        ``k`` times longer corridors). False: δ / k, the same map in metres on a finer grid.

    Returns
    -------
    World
        Masks, terminal costs and reflecting walls expanded with ``np.kron``; periodic axes,
        edge cost and the default costs kept; origin kept.
    """
    if not isinstance(world, World):
        raise TypeError(f"world must be a hjbplan.World; got {type(world).__name__}")
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ValueError(f"k must be a positive integer (the refinement factor); got {k!r}")
    k = int(k)
    block = np.ones((k,) * world.ndim)

    def up(a):
        return np.kron(a, block.astype(a.dtype))

    return World(
        up(world.obstacle), up(world.goal),
        spacing=world.spacing if keep_spacing else world.spacing / k,
        origin=world.origin, cost=up(world.cost), obstacle_cost=world.obstacle_cost,
        goal_cost=world.goal_cost, edge_cost=world.edge_cost, periodic=world.periodic,
        reflecting=up(world.reflecting), edge_reflecting=world.edge_reflecting,
    )

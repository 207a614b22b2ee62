"""``paper-maze``: the built-in 60×60 map of the paper's Figure 2 (δ = 1).

Layout (x = column, y = row, row 0 at the bottom; ``#`` walls one cell thick, border walls all round)::

    y 51..58  solid, except the G1 pocket (x 1..6, y 52..58; G1 = x 2..4, y 55..57) and the narrow
              corridor that reaches it: rows 53..54 from x 7 to x 24, entered from below at x 23..24
    y 31..50  the upper area; a wall at x = 44 closes off a right-side room (x 45..58), whose only way
              out is a 2-cell door in its floor at x 50..51
    y = 30    a wall across the map with a 6-cell door at x 14..19 (and the room's door)
    y 1..29   the lower area, fairly open (walls x = 20, y 8..21 and y = 10, x 30..39), with
              G2 = x 48..50, y 16..18 just below the room's door

With γ = 0.95 it shows the paper's phases: at σ = 0 most starts of the upper area take the corridor to
G1; from σ ≈ 0.4 the corridor is too hazardous and starts go to G2; at σ = 1 starts in the right-side
room stay where they are (leaving through its narrow door is riskier than waiting); at σ = 50 waiting
spreads to the whole upper-left area (56 of 187 starts stall, against 20 at σ = 1); at σ = 500 the noise
makes waiting pointless and every start moves to a goal again; σ = 10⁶ ≈ harmonic.
"""

from __future__ import annotations

import numpy as np

from ..world import World

__all__ = ["paper_maze", "goal_names", "G1_CELLS", "G2_CELLS"]

G1_CELLS = (slice(55, 58), slice(2, 5))
G2_CELLS = (slice(16, 19), slice(48, 51))


def paper_maze() -> World:
    """The Figure 2 maze: a 60×60 :class:`~hjbplan.world.World`, δ = 1, goals G1 (top left) and G2.

    Goal labels follow :meth:`World.goal_labels` (raster order, lowest row first): **G2 is label 1,
    G1 is label 2**. Use :func:`goal_names` for the paper's names.
    """
    n = 60
    ob = np.zeros((n, n), bool)
    ob[0, :] = ob[-1, :] = ob[:, 0] = ob[:, -1] = True
    ob[51:59, 1:59] = True
    ob[52:59, 1:7] = False        # G1 pocket
    ob[53:55, 7:25] = False       # the narrow corridor
    ob[51:53, 23:25] = False      # its entrance from the upper area
    ob[30, 1:59] = True           # wall across the map
    ob[30, 14:20] = False         # its door
    ob[31:51, 44] = True          # the right-side room's wall
    ob[30, 50:52] = False         # the room's door, towards G2
    ob[8:22, 20] = True
    ob[10, 30:40] = True
    goal = np.zeros_like(ob)
    goal[G1_CELLS] = True
    goal[G2_CELLS] = True
    return World(ob, goal, spacing=1.0)


def goal_names(world: World) -> dict[int, str]:
    """Map goal labels of :func:`paper_maze` to the paper's names ``{1: "G2", 2: "G1"}``."""
    labels, _ = world.goal_labels()
    return {int(labels[55, 2]): "G1", int(labels[16, 48]): "G2"}

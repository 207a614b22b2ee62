"""``hjbplan scen``'s solve group descends the library's field (−log G at σ > 0, where J has
local minima in dead ends) unless a study asks for the value's own gradient (field="monotone")."""

from __future__ import annotations

import numpy as np
import pytest

from hjbplan.experiments.scen import ScenOptions, solve_group


def test_solve_group_arrives_where_the_value_stalls():
    # main room (goal on its left wall) and a side room through a 1-cell door; row 0 at the
    # bottom as MapData stores it, Moving AI cells (x, y from the top)
    side = 7
    H, W = side + 2, 2 * side + 3
    ob = np.ones((H, W), bool)
    ob[1:-1, 1:side + 1] = False
    ob[1:-1, side + 2:-1] = False
    ob[H // 2, side + 1] = False
    goal = (1, H - 1 - H // 2)
    starts = [(c, H - 1 - r) for r in range(1, H - 1) for c in range(side + 2, W - 1)]
    probs = [(i, 0, "rooms.map", s, goal, 10.0) for i, s in enumerate(starts)]
    rows = solve_group(ob, goal, probs, ScenOptions(sigma=2.0, gamma=0.9))
    assert {r.outcome for r in rows} == {"goal"}
    old = solve_group(ob, goal, probs, ScenOptions(sigma=2.0, gamma=0.9, field="monotone"))
    assert sum(r.outcome == "stalled" for r in old) >= len(old) // 2
    assert all(r.length is None for r in old if r.outcome == "stalled")


def test_field_option_is_checked():
    with pytest.raises(ValueError, match="field must be"):
        ScenOptions(field="travel")

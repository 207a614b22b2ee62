"""Incremental planning: add an obstacle and a goal, re-solve warm, compare with a cold solve."""

import numpy as np

from hjbplan.problems.incremental import IncrementalPlanner
from hjbplan.world import World


def main(n: int = 64) -> dict:
    ob = np.zeros((n, n), bool)
    ob[n // 2, 4:n - 10] = True
    go = np.zeros((n, n), bool)
    go[n - 4, n - 4] = True
    out = {}
    for kw in (dict(planner="harmonic"), dict(planner="hjb", sigma=0.5, gamma=0.95)):
        p = IncrementalPlanner(World(ob, go), **kw)
        p.solve()
        block = np.zeros((n, n), bool)
        block[n // 4:n // 4 + 3, n // 3:n // 3 + 3] = True
        p.add_obstacle(block)
        p.solve()
        extra = np.zeros((n, n), bool)
        extra[3, 3] = True
        p.add_goal(extra, cost=-0.5)
        warm = p.solve()
        cold = p.cold_solve()
        diff = float(np.max(np.abs(warm.value - cold.value)))
        out[kw["planner"]] = dict(history=p.history, max_diff=diff)
        its = [r.iterations for r in p.history]
        print(f"{kw['planner']}: iterations per solve {its}, cold {cold.iterations}, "
              f"max|warm - cold| = {diff:.1e}")
    return out


if __name__ == "__main__":
    main()

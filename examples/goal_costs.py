"""Per-goal terminal costs: a cheaper goal attracts more starts."""

import numpy as np

from hjbplan.paths.trajectory import descend
from hjbplan.problems.costs import with_region_costs
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def main(n: int = 21) -> dict:
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    go[n // 2, 1] = go[n // 2, n - 2] = True       # goal 1 left, goal 2 right
    w = World(ob, go)
    ys, xs = np.mgrid[1:n - 1:2, 1:n - 1:2]
    starts = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    starts = starts[w.free[ys.ravel(), xs.ravel()]]
    out = {}
    for c2 in (-1.0, -1.5, -3.0):
        sol = solve_hjb(with_region_costs(w, goal_costs={2: c2}), sigma=0.5, gamma=0.95)
        out[c2] = descend(sol, starts).counts()
        print(f"C(goal 2) = {c2:+.1f}: {out[c2]}")
    return out


if __name__ == "__main__":
    main()

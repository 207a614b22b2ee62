"""Running cost c(x): an inflation layer around obstacles and a costly patch are avoided."""

import numpy as np

from hjbplan.paths.trajectory import descend
from hjbplan.problems.costs import running_cost_from_distance
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def main(n: int = 30) -> dict:
    ob = np.zeros((n, n), bool)
    ob[n // 2 - 1:n // 2 + 1, 4:n - 8] = True
    go = np.zeros((n, n), bool)
    go[n - 3, n - 3] = True
    w = World(ob, go)
    patch = np.zeros((n, n), bool)
    patch[n // 2 - 3:n // 2 + 3, n - 8:n - 4] = True   # the gap at the end of the wall
    start = np.array([[2.0, 3.0]])
    out = {}
    for name, c in [("c = 0", None),
                    ("inflation", running_cost_from_distance(w, weight=0.5, radius=3.0)),
                    ("costly patch", np.where(patch, 5.0, 0.0))]:
        tr = descend(solve_hjb(w, sigma=0.3, gamma=0.95, running_cost=c), start)
        idx = np.round(w.to_index(tr.points[0])).astype(int)
        out[name] = dict(label=tr.labels[0], length=float(tr.length[0]),
                         in_patch=int(patch[idx[:, 0], idx[:, 1]].sum()))
        print(f"{name:>12}: {out[name]}")
    return out


if __name__ == "__main__":
    main()

"""Dirichlet vs Neumann vs mixed walls: mean wall distance and length of descent paths."""

import numpy as np

from hjbplan.paths.interpolate import sample_field
from hjbplan.paths.trajectory import descend
from hjbplan.problems.boundary import mixed_harmonic, neumann
from hjbplan.problems.costs import obstacle_distance
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def room(n: int) -> World:
    s = n / 40
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    ob[int(10 * s):int(30 * s), int(12 * s):int(15 * s)] = True
    ob[int(20 * s):int(23 * s), int(20 * s):int(35 * s)] = True
    go[int(34 * s):int(37 * s), int(3 * s):int(6 * s)] = True
    return World(ob, go)


def wall_distance(world, tr) -> float:
    """Arc-length weighted mean distance (m) to the nearest obstacle, averaged over paths."""
    D = obstacle_distance(world)
    out = []
    for pts in tr.points:
        d = sample_field(world, D, pts)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        out.append(float(np.sum(0.5 * (d[1:] + d[:-1]) * seg) / seg.sum()))
    return float(np.mean(out))


def main(n: int = 40) -> dict:
    w = room(n)
    ys, xs = np.mgrid[2:n - 2:4, 2:n - 2:4]
    starts = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    starts = starts[w.free[ys.ravel(), xs.ravel()]]
    fields = {
        "harmonic Dirichlet": solve_harmonic(w),
        "harmonic Neumann": solve_harmonic(neumann(w)),
        "harmonic mixed a=0.5": mixed_harmonic(w, 0.5),
        "sigma=0.5 Dirichlet": solve_hjb(w, sigma=0.5, gamma=0.95),
        "sigma=0.5 Neumann": solve_hjb(neumann(w), sigma=0.5, gamma=0.95),
    }
    out = {}
    for name, sol in fields.items():
        tr = descend(sol, starts)
        out[name] = (wall_distance(w, tr), float(tr.length.mean()), int(tr.reached.sum()))
        print(f"{name:>22}: wall distance {out[name][0]:.2f} m, length {out[name][1]:.1f} m, "
              f"reached {out[name][2]}/{len(starts)}")
    return out


if __name__ == "__main__":
    main()

"""A unicycle car steered by u* = argmin {c + grad J . f} through a two-goal maze."""

import numpy as np

from hjbplan.paths.dynamics import HolonomicPoint, UnicycleCar, simulate
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def maze(n: int = 40) -> World:
    s = n / 40
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    for y0, y1, x0, x1 in ((28, 30, 0, 30), (30, 37, 8, 10), (18, 20, 10, 40), (8, 10, 0, 28)):
        ob[round(y0 * s):round(y1 * s), round(x0 * s):round(x1 * s)] = True
    go[round(32 * s):round(35 * s), round(2 * s):round(5 * s)] = True
    go[round(2 * s):round(5 * s), round(33 * s):round(36 * s)] = True
    return World(ob, go)


def main(n: int = 40) -> dict:
    w = maze(n)
    s = n / 40
    starts = np.array([[5 * s, 5 * s, np.pi], [15 * s, 25 * s, np.pi], [35 * s, 25 * s, 1.6],
                       [25 * s, 35 * s, 0.0], [37 * s, 37 * s, 0.0]])
    car = UnicycleCar(speed=(0.2, 1.0), max_turn_rate=1.5)
    out = {}
    for name, sol in (("harmonic", solve_harmonic(w)),
                      ("sigma=0.5", solve_hjb(w, sigma=0.5, gamma=0.95))):
        out[name] = simulate(car, sol, starts).labels
        print(f"car, {name}: {out[name]}")
    stuck = simulate(HolonomicPoint(cost_per_distance=0.01), solve_harmonic(w), starts[:, :2])
    out["point with c > 0"] = stuck.labels
    print(f"point with c = 0.01 per metre on the harmonic field: {stuck.labels}")
    return out


if __name__ == "__main__":
    main()

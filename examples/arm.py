"""A 2-link arm: configuration space (periodic joint angles) from workspace obstacles."""

import numpy as np

from hjbplan.paths.trajectory import descend
from hjbplan.problems.configspace import TwoLinkArm, arm_world
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb


def main(n: int = 48) -> dict:
    arm = TwoLinkArm(1.0, 0.8, link_radius=0.05)
    w = arm_world(arm, n=n, discs=[(1.4, 0.8, 0.3)],
                  polygons=[np.array([[-1.5, -0.4], [-0.9, -0.4], [-0.9, 0.3], [-1.5, 0.3]])],
                  goal_tip=(-0.2, 1.5), goal_radius=0.2)
    starts = np.array([[-0.3, 0.2], [0.0, -1.0], [2.5, -2.5]])
    out = {"obstacle fraction": float(w.obstacle.mean())}
    for name, sol in (("harmonic", solve_harmonic(w)),
                      ("sigma=0.1", solve_hjb(w, sigma=0.1, gamma=0.95))):
        tr = descend(sol, starts)
        tips = [arm.forward(p[-1])[1].round(2).tolist() for p in tr.points]
        out[name] = tr.labels
        print(f"{name}: {tr.labels}, joint-space lengths {tr.length.round(2)}, final tips {tips}")
    return out


if __name__ == "__main__":
    main()

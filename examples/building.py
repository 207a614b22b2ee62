"""A 3-D voxel building: from the ground floor up the stairwell to a room on the top floor."""

from hjbplan.paths.trajectory import descend
from hjbplan.problems.configspace import building_world
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb


def main(floors: int = 2) -> dict:
    b = building_world(floors=floors)
    out = {}
    for name, sol in (("harmonic", solve_harmonic(b.world)),
                      ("sigma=0.5", solve_hjb(b.world, sigma=0.5, gamma=0.95))):
        tr = descend(sol, [b.start])
        out[name] = (tr.labels[0], float(tr.length[0]), float(tr.points[0][:, 2].max()))
        print(f"{name}: {out[name][0]}, path {out[name][1]:.1f} m, highest z {out[name][2]:.1f} m")
    return out


if __name__ == "__main__":
    main()

"""Multilevel vs single-level policy iteration on the scaled paper maze (docs/architecture.md).

    python -m benchmarks.multilevel_pi K RULES SIGMAS
    python -m benchmarks.multilevel_pi 9 paper,exact 0.5,1,50,1e6     (for example)

K is the refinement factor of the 60×60 paper maze (9: 540², 17: 1020²). Prints one Markdown row
per (rule, σ): fine evaluations and seconds before (``multilevel=False``) and after
(``multilevel=True``), each also over ``solve_harmonic(tol=1e-10)`` timed in the same process
(best of 2), the status and residual of the multilevel solve and max|ΔJ| between the two.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from hjbplan import solve_harmonic, solve_hjb
from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems import mapgen


def main(argv: list[str]) -> None:
    k, controls, sigmas = int(argv[0]), argv[1].split(","), [float(x) for x in argv[2].split(",")]
    w = mapgen.scaled(paper_maze(), k)
    solve_hjb(paper_maze(), sigma=0.5, gamma=0.99)  # numba warm-up
    th = []
    for _ in range(2):
        t = time.perf_counter()
        h = solve_harmonic(w, tol=1e-10)
        th.append(time.perf_counter() - t)
    harm = min(th)
    print(f"# {w.shape} harmonic {harm:.2f}s ({h.iterations} it, {h.linear_solver})", flush=True)
    for ctl in controls:
        for sig in sigmas:
            r = {}
            for ml in (True, False):
                t = time.perf_counter()
                s = solve_hjb(w, sigma=sig, gamma=0.99, control=ctl, multilevel=ml, throw=False)
                r[ml] = (s, time.perf_counter() - t)
            (a, ta), (b, tb) = r[False], r[True]
            d = float(np.max(np.abs(a.value - b.value)))
            print(f"| {w.shape[0]}² | {ctl} | {sig:g} | {a.iterations} | {ta:.1f} | {ta / harm:.1f} | "
                  f"{b.iterations} | {tb:.1f} | {tb / harm:.1f} | {b.status.name} {b.residual:.1e} | "
                  f"{d:.1e} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

"""The plain install (no numba) converges to the same answer as the numba path, on a map large
enough for the iterative linear solvers and the multilevel start (240², γ = 0.99).

numba is hidden from a subprocess (``sys.modules["numba"] = None`` before hjbplan is imported),
so every kernel takes its NumPy path and the linear solves take pyamg; the parent solves the same
problems with numba (when installed) and compares.
"""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hjbplan import bellman_residual, solve_hjb
from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems.mapgen import scaled

SIGMAS = (0.0, 0.5, 50.0)
TOL = 1e-11

CHILD = textwrap.dedent("""
    import json, sys
    sys.modules["numba"] = None          # the plain install: numba cannot be imported
    import numpy as np
    from hjbplan.chain import _sweep
    from hjbplan.solvers import multigrid
    from hjbplan import solve_hjb
    from hjbplan.experiments.paper_maze import paper_maze
    from hjbplan.problems.mapgen import scaled
    assert not _sweep.AVAILABLE and not multigrid.numba_available()
    out, sigmas, tol = sys.argv[1], json.loads(sys.argv[2]), float(sys.argv[3])
    w = scaled(paper_maze(), 4)
    res = {}
    for s in sigmas:
        sol = solve_hjb(w, sigma=s, gamma=0.99, tol=tol)   # raises if it does not converge
        np.save(f"{out}/J_{s:g}.npy", sol.value)
        res[f"{s:g}"] = [sol.iterations, sol.linear_solver, sol.residual]
    print(json.dumps(res))
""")


@pytest.fixture(scope="module")
def plain_install(tmp_path_factory):
    out = tmp_path_factory.mktemp("nonumba")
    proc = subprocess.run([sys.executable, "-c", CHILD, str(out), json.dumps(SIGMAS), str(TOL)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("sigma", SIGMAS)
def test_plain_install_converges_to_the_numba_answer(plain_install, sigma):
    out, info = plain_install
    iterations, linear, residual = info[f"{sigma:g}"]
    # the NumPy path really ran, and converged: σ = 0 by the heapq ordered pass (no linear solve),
    # σ > 0 by policy iteration with the pyamg evaluations
    assert residual <= TOL
    assert (linear is None) if sigma == 0 else ("pyamg" in linear)
    w = scaled(paper_maze(), 4)
    J = np.load(out / f"J_{sigma:g}.npy")
    ref = solve_hjb(w, sigma=sigma, gamma=0.99, tol=TOL)
    # the NumPy answer is a fixed point of the Bellman operator to the tolerance ...
    from hjbplan.result import Solution, Status

    as_sol = Solution(world=w, planner="hjb", value=J, policy=ref.policy, iterations=0, residuals=(),
                      status=Status.CONVERGED, iteration="policy", sigma=sigma, gamma=0.99,
                      control="paper")
    assert bellman_residual(as_sol) <= TOL
    # ... and the same one as the numba path's: a scaled residual r bounds the value error by
    # about r × the horizon (~1e2 steps here)
    np.testing.assert_allclose(J, ref.value, rtol=0, atol=1e-9)

"""Multilevel policy iteration at low σ: the per-level noise floor, the sweep schedule and the
transport-regime formulation keep the fixed point (against the direct solver and the plain install)."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hjbplan import World, bellman_residual, solve_hjb
from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems import mapgen
from hjbplan.solvers import multilevel as ml


def maze180():
    # 25,830 free nodes: above the direct-solve limit (20,000), so the evaluations take the
    # multigrid path (pyamg without numba), and two coarse levels are kept
    return mapgen.scaled(paper_maze(), 3)


@pytest.mark.parametrize("sigma", [0.3, 0.5])
def test_no_coarse_level_loses_all_its_noise(sigma):
    # β(δ_ℓ − δ) ≥ σ² on every coarse level here: without the floor each would run at σ_ℓ = 0
    w = mapgen.scaled(paper_maze(), 8)
    levels = ml.hierarchy(w, None, sigma, 0.99)
    assert len(levels) >= 3
    for world, _, sig in levels:
        assert sigma * sigma - ml.BETA * (world.spacing - w.spacing) <= 0.0
        assert sig == pytest.approx(ml.SIGMA_FLOOR * sigma, rel=1e-15)


def test_the_beta_correction_still_acts_above_the_floor():
    w = mapgen.scaled(paper_maze(), 8)
    sig = [s for _, _, s in ml.hierarchy(w, None, 1.0, 0.99)]
    assert sig[0] == pytest.approx(np.sqrt(1.0 - ml.BETA), rel=1e-15)    # δ_1 = 2: 0.8
    assert sig[1:] == pytest.approx([ml.SIGMA_FLOOR] * (len(sig) - 1), rel=1e-15)


@pytest.mark.parametrize("control", ["paper", "exact"])
def test_low_sigma_multilevel_agrees_with_the_direct_solver(control):
    w = maze180()
    ref = solve_hjb(w, sigma=0.5, gamma=0.99, control=control, multilevel=False,
                    linear_solver="direct", tol=1e-11)
    got = solve_hjb(w, sigma=0.5, gamma=0.99, control=control, multilevel=True, tol=1e-11)
    assert got.converged and got.residual <= 1e-11
    assert bellman_residual(got) <= 1e-11
    # a scaled residual r bounds the value error by about r × the horizon in steps (~1e2 here)
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)


def test_with_a_coarse_start_the_transport_regime_solves_for_J():
    # σ² ≤ 25δ: the multilevel start replaces Φ (standard formulation); single-level keeps the
    # deviation form from σ² ≥ δ on. Both are the same fixed point.
    w = maze180()
    for s in (1.0, 3.0):
        ml_sol = solve_hjb(w, sigma=s, gamma=0.99, multilevel=True, tol=1e-11)
        single = solve_hjb(w, sigma=s, gamma=0.99, multilevel=False, tol=1e-11)
        assert ml_sol.deviation is None and single.deviation is not None
        assert bellman_residual(ml_sol) <= 1e-11
        np.testing.assert_allclose(ml_sol.value, single.value, rtol=0, atol=1e-9)


def test_a_region_enclosed_by_reflecting_walls_is_still_refused():
    # the well-posedness check is skipped only where it cannot fail (no reflecting, no periodic)
    ob = np.zeros((7, 7), bool)
    ob[2:5, 2] = ob[2:5, 4] = ob[2, 2:5] = ob[4, 2:5] = True
    goal = np.zeros_like(ob)
    goal[0, 0] = True
    with pytest.raises(ValueError, match="enclosed by reflecting walls"):
        solve_hjb(World(ob, goal, reflecting=ob), sigma=0.5, gamma=0.99)


CHILD = textwrap.dedent("""
    import json, sys
    sys.modules["numba"] = None          # the plain install: numba cannot be imported
    import numpy as np
    from hjbplan import solve_hjb
    from hjbplan.chain import _sweep
    from hjbplan.experiments.paper_maze import paper_maze
    from hjbplan.problems.mapgen import scaled
    from hjbplan.solvers import hjb
    assert not _sweep.AVAILABLE
    shapes, orig = [], hjb._policy_iteration          # every level's policy iteration, coarsest first
    hjb._policy_iteration = lambda prob, U, **kw: shapes.append(prob.world.shape) or orig(prob, U, **kw)
    sol = solve_hjb(scaled(paper_maze(), 3), sigma=0.5, gamma=0.99, multilevel=True, tol=1e-11)
    np.save(sys.argv[1], sol.value)
    print(json.dumps([shapes, sol.linear_solver, sol.residual]))
""")


def test_plain_install_multilevel_at_low_sigma_agrees_with_the_direct_solver(tmp_path):
    out = tmp_path / "J.npy"
    proc = subprocess.run([sys.executable, "-c", CHILD, str(out)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    shapes, linear, residual = json.loads(proc.stdout.strip().splitlines()[-1])
    # the coarse levels ran (the fine level last), and the evaluations took pyamg
    assert len(shapes) >= 2 and shapes[-1] == [180, 180] and shapes[0] != shapes[-1]
    assert "pyamg" in linear and residual <= 1e-11
    ref = solve_hjb(maze180(), sigma=0.5, gamma=0.99, multilevel=False, linear_solver="direct",
                    tol=1e-11)
    np.testing.assert_allclose(np.load(out), ref.value, rtol=0, atol=1e-9)

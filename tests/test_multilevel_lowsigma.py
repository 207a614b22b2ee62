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
from hjbplan.solvers import hjb
from hjbplan.solvers import multilevel as ml

from .conftest import wall_world


def maze180():
    # 25,830 free nodes: above the direct-solve limit (20,000), so the evaluations take the
    # multigrid path (pyamg without numba), and two coarse levels are kept
    return mapgen.scaled(paper_maze(), 3)


@pytest.mark.parametrize("sigma", [0.3, 0.5])
def test_no_coarse_level_loses_all_its_noise(sigma):
    # β(δ_ℓ − δ) ≥ σ² on every coarse level here: without the floor each would run at σ_ℓ = 0
    w = mapgen.scaled(paper_maze(), 8)
    prob = hjb._prepare(w, sigma, 0.99, "paper", None, "auto", None)
    levels = ml._hierarchy(prob)
    assert len(levels) >= 3
    for world, _, sig in levels:
        assert sigma * sigma - ml.BETA * (world.spacing - w.spacing) <= 0.0
        assert sig == pytest.approx(ml.SIGMA_FLOOR * sigma, rel=1e-15)


def test_the_beta_correction_still_acts_above_the_floor():
    w = mapgen.scaled(paper_maze(), 8)
    prob = hjb._prepare(w, 1.0, 0.99, "paper", None, "auto", None)
    sig = [s for _, _, s in ml._hierarchy(prob)]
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


def test_the_transport_regime_solves_for_J_and_agrees_with_the_deviation_form():
    w = wall_world((24, 24))
    for s in (1.0, 2.0, 5.0):                       # σ² ≤ 25δ: the standard formulation
        auto = solve_hjb(w, sigma=s, gamma=0.95, tol=1e-12)
        dev = solve_hjb(w, sigma=s, gamma=0.95, formulation="deviation", tol=1e-12)
        assert auto.deviation is None and dev.deviation is not None
        np.testing.assert_allclose(auto.value, dev.value, rtol=0, atol=1e-11)
    assert solve_hjb(w, sigma=5.1, gamma=0.95).deviation is not None   # σ² > 25δ: U = J − Φ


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
    from hjbplan.solvers import multilevel as ml
    assert not _sweep.AVAILABLE
    used = []
    orig = ml.coarse_start
    def spy(prob, **kw):
        U = orig(prob, **kw)
        used.append(getattr(prob, "coarse_levels", 0) if U is not None else 0)
        return U
    ml.coarse_start = spy
    sol = solve_hjb(scaled(paper_maze(), 3), sigma=0.5, gamma=0.99, multilevel=True, tol=1e-11)
    np.save(sys.argv[1], sol.value)
    print(json.dumps([used, sol.linear_solver, sol.residual]))
""")


def test_plain_install_multilevel_at_low_sigma_agrees_with_the_direct_solver(tmp_path):
    out = tmp_path / "J.npy"
    proc = subprocess.run([sys.executable, "-c", CHILD, str(out)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    used, linear, residual = json.loads(proc.stdout.strip().splitlines()[-1])
    assert used and used[0] >= 1 and "pyamg" in linear and residual <= 1e-11
    ref = solve_hjb(maze180(), sigma=0.5, gamma=0.99, multilevel=False, linear_solver="direct",
                    tol=1e-11)
    np.testing.assert_allclose(np.load(out), ref.value, rtol=0, atol=1e-9)

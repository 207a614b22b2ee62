"""The package layout: old flat module paths still import (with a DeprecationWarning) and resolve
to the very module at the new path; the CLI lists user commands only."""

import importlib
import subprocess
import sys

import pytest

from hjbplan._compat import MOVED


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_module_path_warns_and_is_the_new_module(old):
    code = (
        "import importlib, warnings, sys\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        f"    old = importlib.import_module({old!r})\n"
        f"new = importlib.import_module({MOVED[old]!r})\n"
        "assert old is new, (old, new)\n"
        f"assert new.__spec__.name == {MOVED[old]!r}, new.__spec__.name\n"
        "assert any(issubclass(x.category, DeprecationWarning) for x in w), [str(x.message) for x in w]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_new_paths_import_without_warning():
    with __import__("warnings").catch_warnings():
        __import__("warnings").simplefilter("error")
        for new in MOVED.values():
            importlib.import_module(new)


def test_help_lists_user_commands_only():
    from hjbplan.cli import build_parser

    text = build_parser().format_help()
    assert "bench" not in text
    for cmd in ("plan", "solve", "plot", "figure2", "convergence"):
        assert cmd in text


def _warns_and_agrees(new_call, old_call):
    import warnings

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        old = old_call()
    assert any(issubclass(x.category, DeprecationWarning) for x in w), [str(x.message) for x in w]
    return new_call(), old


def test_renamed_keywords_are_deprecated_aliases():
    import numpy as np

    from hjbplan import World, descend, simulate_sde, solve_harmonic, solve_hjb

    ob = np.zeros((6, 9), bool)
    goal = np.zeros_like(ob)
    goal[3, 8] = True
    w = World(ob, goal)
    a, b = _warns_and_agrees(lambda: solve_hjb(w, sigma=0.3, gamma=0.9, iteration="gauss-seidel"),
                             lambda: solve_hjb(w, sigma=0.3, gamma=0.9, method="gauss-seidel"))
    assert a.iteration == b.iteration == "gauss-seidel"
    np.testing.assert_array_equal(a.value, b.value)
    a, b = _warns_and_agrees(lambda: solve_harmonic(w, iteration="jacobi", tol=1e-12),
                             lambda: solve_harmonic(w, method="jacobi", tol=1e-12))
    np.testing.assert_array_equal(a.value, b.value)
    a, b = _warns_and_agrees(lambda: solve_harmonic(w, linear_solver="amg"),
                             lambda: solve_harmonic(w, method="amg"))
    assert a.linear_solver == b.linear_solver == "pyamg-rs+cg"
    sol = solve_hjb(w, sigma=0.0, gamma=0.9)
    a, b = _warns_and_agrees(lambda: descend(sol, [[1.0, 3.0]], integrator="rk4"),
                             lambda: descend(sol, [[1.0, 3.0]], method="rk4"))
    np.testing.assert_array_equal(a.points[0], b.points[0])
    s = solve_hjb(w, sigma=0.5, gamma=0.9)
    a, b = _warns_and_agrees(lambda: simulate_sde(s, [[1.0, 3.0]], 20, 0.1, direction="gradient"),
                             lambda: simulate_sde(s, [[1.0, 3.0]], 20, 0.1, control="gradient"))
    assert a.estimate == b.estimate
    with pytest.raises(TypeError, match="got both"):
        solve_hjb(w, sigma=0.3, gamma=0.9, iteration="policy", method="jacobi")
    _, old = _warns_and_agrees(lambda: None, lambda: s.method)
    assert old == s.iteration == "policy"


def test_solution_records_the_solver_actually_used():
    import numpy as np

    from hjbplan import World, solve_harmonic, solve_hjb

    ob = np.zeros((6, 9), bool)
    goal = np.zeros_like(ob)
    goal[3, 8] = True
    w = World(ob, goal)
    h = solve_harmonic(w)
    assert (h.iteration, h.linear_solver) == ("linear", "direct")
    s = solve_hjb(w, sigma=0.5, gamma=0.9)
    assert s.iteration == "policy" and s.linear_solver == "direct"
    assert "auto" not in s.message


def test_plotting_leaves_the_matplotlib_backend_alone():
    code = (
        "import matplotlib; matplotlib.use('svg')\n"
        "import numpy as np, hjbplan\n"
        "from hjbplan.plotting import plot_solution\n"
        "ob = np.zeros((5, 5), bool); g = np.zeros_like(ob); g[2, 4] = True\n"
        "plot_solution(hjbplan.solve_harmonic(hjbplan.World(ob, g)))\n"
        "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)

import numpy as np
import pytest

import hjbplan


def wall_world(shape=(12, 12), **kw):
    """A small room with a wall and two goals (used across tests)."""
    ob = np.zeros(shape, bool)
    ny, nx = shape
    ob[ny // 2 - 1, 2 : nx - 3] = True
    goal = np.zeros(shape, bool)
    goal[ny - 2, nx - 2] = True
    goal[1, 1] = True
    return hjbplan.World(ob, goal, **kw)


@pytest.fixture
def small_world():
    return wall_world()


def _spy_evaluations(monkeypatch, record):
    """Every policy evaluation of the solves that follow appends ``record(prob, system, tol)``
    to the list returned, in order."""
    from hjbplan.solvers import hjb

    seen: list = []
    evaluate = hjb._Problem.evaluate

    def spy(self, U, system, linear_solver, tol, *args, **kw):
        seen.append(record(self, system, tol))
        return evaluate(self, U, system, linear_solver, tol, *args, **kw)

    monkeypatch.setattr(hjb._Problem, "evaluate", spy)
    return seen


@pytest.fixture
def evaluation_tolerances(monkeypatch):
    """The linear tolerance of every policy evaluation of the solves that follow, in order."""
    return _spy_evaluations(monkeypatch, lambda prob, system, tol: tol)


@pytest.fixture
def evaluation_records(monkeypatch):
    """(unknowns, tolerance, ‖rhs‖₂) of every policy evaluation of the solves that follow."""
    import numpy as np

    return _spy_evaluations(monkeypatch, lambda prob, system, tol: (
        prob.st.m, tol, float(np.linalg.norm(system[2]))))

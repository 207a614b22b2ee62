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


@pytest.fixture
def evaluation_tolerances(monkeypatch):
    """The linear tolerance of every policy evaluation of the solves that follow, in order."""
    from hjbplan.solvers import hjb

    seen: list[float] = []
    evaluate = hjb._Problem.evaluate

    def spy(self, U, system, linear_solver, tol, *args, **kw):
        seen.append(tol)
        return evaluate(self, U, system, linear_solver, tol, *args, **kw)

    monkeypatch.setattr(hjb._Problem, "evaluate", spy)
    return seen

"""Deprecated module paths of hjbplan 0.1 (the flat layout), kept for one release.

``import hjbplan.solvers.hjb`` and ``from hjbplan.paths.trajectory import descend`` still work: a meta-path
finder maps each old name to its new home and warns with a :class:`DeprecationWarning`. The
public names themselves (``hjbplan.solve_hjb``, ``hjbplan.descend``, ...) did not move.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

MOVED = {
    "hjbplan.control": "hjbplan.chain.control",
    "hjbplan._sweep": "hjbplan.chain._sweep",
    "hjbplan.harmonic": "hjbplan.solvers.harmonic",
    "hjbplan.hjb": "hjbplan.solvers.hjb",
    "hjbplan.linalg": "hjbplan.solvers.linalg",
    "hjbplan.multigrid": "hjbplan.solvers.multigrid",
    "hjbplan.interpolate": "hjbplan.paths.interpolate",
    "hjbplan.trajectory": "hjbplan.paths.trajectory",
    "hjbplan.dynamics": "hjbplan.paths.dynamics",
    "hjbplan.rollout": "hjbplan.paths.rollout",
    "hjbplan.costs": "hjbplan.problems.costs",
    "hjbplan.boundary": "hjbplan.problems.boundary",
    "hjbplan.configspace": "hjbplan.problems.configspace",
    "hjbplan.mapgen": "hjbplan.problems.mapgen",
    "hjbplan.incremental": "hjbplan.problems.incremental",
}


class _Alias(importlib.abc.Loader):
    def __init__(self, target: str):
        self.target = target

    def create_module(self, spec):
        module = importlib.import_module(self.target)
        self.spec = module.__spec__  # the import system overwrites it after this call
        return module

    def exec_module(self, module) -> None:  # the target is already executed
        module.__spec__ = self.spec


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        warnings.warn(f"{fullname} moved to {new}; the old path goes away in hjbplan 0.3",
                      DeprecationWarning, stacklevel=2)
        return importlib.util.spec_from_loader(fullname, _Alias(new))


def install() -> None:
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())

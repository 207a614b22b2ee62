"""The per-cell memory estimates of hjbplan.memory: the guard uses them, and they bound real solves."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hjbplan import World, solve_harmonic, solve_hjb
from hjbplan.memory import BYTES_PER_CELL, ENV_CAP, bytes_per_cell


def _open_world(n):
    goal = np.zeros((n, n), bool)
    goal[0, 0] = True
    return World(np.zeros((n, n), bool), goal)


@pytest.mark.skipif(importlib.util.find_spec("numba") is None,
                    reason="without numba σ = 0 runs through policy iteration's guard (one estimate)")
def test_the_guard_uses_the_estimate_of_the_solve_that_runs(monkeypatch):
    """A cap between the σ = 0 estimate and the others lets σ = 0 through and refuses the rest."""
    w = _open_world(200)
    cells = w.free.size
    cap = int(0.5 * (BYTES_PER_CELL["sigma0"] + min(BYTES_PER_CELL["hjb"], BYTES_PER_CELL["harmonic"]))
              * cells)
    monkeypatch.setenv(ENV_CAP, str(cap))
    sol = solve_hjb(w, sigma=0.0, gamma=0.95)
    assert sol.converged
    with pytest.raises(MemoryError, match=ENV_CAP):
        solve_hjb(w, sigma=0.5, gamma=0.95)
    with pytest.raises(MemoryError, match="coarsen the map"):
        solve_harmonic(w)


_CHILD = """
import json, sys
import numpy as np
from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems.mapgen import scaled
from hjbplan import solve_hjb, solve_harmonic

def rss(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024

planner = sys.argv[1]
solve = {"sigma0": lambda w: solve_hjb(w, sigma=0.0, gamma=0.99),
         "hjb": lambda w: solve_hjb(w, sigma=0.5, gamma=0.99),
         "harmonic": lambda w: solve_harmonic(w)}[planner]
solve(scaled(paper_maze(), 2))  # numba kernels compiled or loaded from the cache
w = scaled(paper_maze(), 12)  # 720 x 720
w.free
base = rss("VmRSS")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")
sol = solve(w)
print(json.dumps({"added": rss("VmHWM") - base, "cells": int(np.prod(w.shape))}))
"""


@pytest.mark.skipif(not Path("/proc/self/clear_refs").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("planner", ["sigma0", "harmonic", "hjb"])
def test_a_solve_adds_less_than_its_estimate(planner):
    """Peak RSS added by a 720² maze solve (VmHWM after clear_refs) against BYTES_PER_CELL."""
    out = subprocess.run([sys.executable, "-c", _CHILD, planner], capture_output=True, text=True,
                         check=True, timeout=300)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    per_cell = r["added"] / r["cells"]
    assert 0 < per_cell <= bytes_per_cell(planner), per_cell  # the installed backend's estimate

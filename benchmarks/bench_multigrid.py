"""The harmonic linear solve side by side: this multigrid, an earlier revision's, pyamg RS.

On the benchmark maze (``bench.build_world("maze", n)``: the paper's maze scaled up), the
harmonic system of :func:`hjbplan.solvers.harmonic.solve_harmonic` is solved to a relative
residual of 1e-10 by

* ``new``: :func:`hjbplan.solvers.multigrid.solve_stencil` of this checkout (setup + solve);
* ``old``: the same of an earlier git revision (``--before REV``, default ``main``), exported
  with ``git archive`` into a temporary folder and run from there — the before/after comparison;
* ``pyamg``: ``pyamg.ruge_stuben_solver(A)`` + CG, setup + solve (the issue-9 reference).

Every timed solve runs in a fresh child process (one per solver and repetition, interleaved:
new, old, pyamg, new, ...), after a warm-up solve of the same system in that process (numba
caches loaded, compile time excluded); the best of ``--reps`` is reported in wall and CPU
seconds, with the load average before and after (the machine may be shared). Each child also
reports the peak resident memory of its timed solve (VmHWM after a ``clear_refs`` reset, minus
the RSS before it) in bytes per cell.

Run: ``python -m benchmarks.bench_multigrid [--sizes 1020] [--reps 3] [--before main]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

# the child: one warm-up and one timed solve of the harmonic system of the n² maze
CHILD = r"""
import json, sys, time
import numpy as np
from benchmarks.bench import build_world
from hjbplan.solvers.harmonic import _system
from hjbplan.solvers.linalg import stencil_csr
from hjbplan.stencil import build_stencil

which, n = sys.argv[1], int(sys.argv[2])
world = build_world("maze", n)[0]
st = build_stencil(world)
diag, W, rhs = _system(world, st)[:3]
A = stencil_csr(diag, W, st.col)

def status(key):
    with open("/proc/self/status") as f:
        return next(float(l.split()[1]) for l in f if l.startswith(key + ":"))

def solve():
    if which == "pyamg":
        import pyamg
        res = []
        x = pyamg.ruge_stuben_solver(A).solve(rhs, tol=1e-10, accel="cg", residuals=res, maxiter=500)
        return x, len(res) - 1
    from hjbplan.solvers import multigrid
    x, info = multigrid.solve_stencil(world.shape, world.free, diag, W, st.col, rhs, tol=1e-10,
                                      symmetric=True, check=False)
    return x, info.iterations

if which != "pyamg":
    from hjbplan.solvers import multigrid
    multigrid.precompile()
solve()
rss0 = status("VmRSS")
try:
    open("/proc/self/clear_refs", "w").write("5")
except OSError:
    pass
t, c = time.perf_counter(), time.process_time()
x, iters = solve()
t, c = time.perf_counter() - t, time.process_time() - c
rel = float(np.linalg.norm(rhs - A @ x) / np.linalg.norm(rhs))
print(json.dumps({"wall": t, "cpu": c, "iterations": iters, "relres": rel,
                  "bytes_per_cell": (status("VmHWM") - rss0) * 1024 / world.free.size,
                  "unknowns": int(diag.size), "n": world.shape[0]}))
"""


def _export(rev: str, tmp: Path) -> Path | None:
    """``git archive`` of revision ``rev`` (hjbplan and benchmarks) into ``tmp``; None if unknown."""
    out = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "hjbplan", "benchmarks"],
                         capture_output=True)
    if out.returncode != 0:
        return None
    tar = tmp / "rev.tar"
    tar.write_bytes(out.stdout)
    with tarfile.open(tar) as tf:
        tf.extractall(tmp / "tree", filter="data")
    return tmp / "tree"


def _run(which: str, n: int, root: Path) -> dict:
    """One warm-up + timed solve in a child process importing hjbplan from ``root``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", CHILD, which, str(n)], capture_output=True,
                         text=True, cwd=root, env=env)
    if out.returncode != 0:
        return {"error": (out.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1020")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--before", default="main", help="git revision of the 'old' multigrid")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp())
    old = _export(args.before, tmp)
    solvers = [("new", ROOT), ("pyamg", ROOT)] + ([("old", old)] if old is not None else [])
    print(f"load before: {os.getloadavg()}")
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        best: dict[str, dict] = {}
        for _ in range(args.reps):
            for which, root in solvers:
                r = _run("pyamg" if which == "pyamg" else "mg", n, root)
                if "error" in r:
                    best.setdefault(which, r)
                    continue
                b = best.get(which)
                if b is None or "error" in b or r["wall"] < b["wall"]:
                    r["cpu"] = min(r["cpu"], b["cpu"]) if b and "cpu" in b else r["cpu"]
                    best[which] = r
                else:
                    b["cpu"] = min(b["cpu"], r["cpu"])
        row = {"n": n, **{k: v for k, v in best.items()}}
        if "wall" in best.get("new", {}) and "wall" in best.get("pyamg", {}):
            row["new_over_pyamg"] = best["new"]["wall"] / best["pyamg"]["wall"]
        if "wall" in best.get("new", {}) and "wall" in best.get("old", {}):
            row["new_over_old"] = best["new"]["wall"] / best["old"]["wall"]
            row["new_over_old_cpu"] = best["new"]["cpu"] / best["old"]["cpu"]
        rows.append(row)
        print(json.dumps(row, default=float))
    print(f"load after: {os.getloadavg()}")
    return rows


if __name__ == "__main__":
    main()

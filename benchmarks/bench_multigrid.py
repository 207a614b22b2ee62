"""The harmonic linear solve side by side: this multigrid, an earlier revision's, pyamg RS.

On the benchmark maze (``bench.build_world("maze", n)``: the paper's maze scaled up), the
harmonic system of :func:`hjbplan.solvers.harmonic.solve_harmonic` is solved to a relative
residual of 1e-10 by

* ``new``: :func:`hjbplan.solvers.multigrid.solve_stencil` of this checkout (setup + solve);
* ``old``: the same function of an earlier git revision (``--before REV``, default ``main``),
  extracted into a temporary folder and imported from there — the before/after comparison;
* ``pyamg``: ``pyamg.ruge_stuben_solver(A)`` + CG, setup + solve (the issue-9 reference).

Repetitions are interleaved (new, old, pyamg, new, ...) and the best of ``--reps`` is reported,
with the load average before and after (the machine may be shared). Peak memory of a solve is
measured in a child process per solver (``--memory``): the resident-set high-water mark minus
the RSS before the solve, in bytes per cell.

Run: ``python -m benchmarks.bench_multigrid [--sizes 1020] [--reps 3] [--before main] [--memory]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _system(n):
    from benchmarks.bench import build_world
    from hjbplan.solvers.harmonic import _system as harmonic_system
    from hjbplan.stencil import build_stencil

    world = build_world("maze", n)[0]
    st = build_stencil(world)
    diag, W, rhs, _ = harmonic_system(world, st)
    return world, st, diag, W, rhs


def _old_module(rev: str, tmp: Path):
    """Import hjbplan/solvers/multigrid(.py) and its kernels of revision ``rev`` as ``oldmg``."""
    pkg = tmp / "oldmg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name in ("multigrid.py", "_mg_kernels.py"):
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:hjbplan/solvers/{name}"],
                             capture_output=True, text=True)
        if src.returncode != 0:
            return None
        text = src.stdout.replace("from hjbplan.solvers import _mg_kernels as _K",
                                  "from oldmg import _mg_kernels as _K")
        (pkg / name).write_text(text)
    sys.path.insert(0, str(tmp))
    return importlib.import_module("oldmg.multigrid")


def _solve(which, mod, world, st, diag, W, rhs):
    """One setup + solve; returns (seconds, iterations, relative residual)."""
    from hjbplan.solvers.linalg import kernels, stencil_csr

    t = time.perf_counter()
    if which == "pyamg":
        import pyamg

        A = stencil_csr(diag, W, st.col)
        t = time.perf_counter()
        ml = pyamg.ruge_stuben_solver(A)
        res: list[float] = []
        x = ml.solve(rhs, tol=1e-10, accel="cg", residuals=res, maxiter=500)
        dt = time.perf_counter() - t
        return dt, len(res) - 1, float(np.linalg.norm(rhs - A @ x) / np.linalg.norm(rhs))
    x, info = mod.solve_stencil(world.shape, world.free, diag, W, st.col, rhs, tol=1e-10,
                                symmetric=True, check=False)
    dt = time.perf_counter() - t
    r = np.empty_like(rhs)  # the residual matrix-free: no CSR copy counted in the peak
    rel = np.sqrt(kernels().stencil_residual_norm(diag, W, st.col, x, rhs, r)) / np.linalg.norm(rhs)
    return dt, info.iterations, float(rel)


def _peak_child(which: str, n: int, before: str) -> dict:
    """Peak RSS increase of one solve, in a fresh process."""
    code = (
        "import json, resource, sys, tempfile\n"
        "from pathlib import Path\n"
        "from benchmarks import bench_multigrid as b\n"
        f"world, st, diag, W, rhs = b._system({n})\n"
        f"which = {which!r}\n"
        "mod = None\n"
        "if which == 'new':\n"
        "    from hjbplan.solvers import multigrid as mod\n"
        "    mod.precompile()\n"
        "elif which == 'old':\n"
        f"    mod = b._old_module({before!r}, Path(tempfile.mkdtemp()))\n"
        "    mod.precompile()\n"
        "import gc; gc.collect()\n"
        "rss0 = b._rss_kb()\n"
        "b._reset_peak()\n"
        "b._solve(which, mod, world, st, diag, W, rhs)\n"
        "print(json.dumps({'before_kb': rss0, 'peak_kb': b._hwm_kb(), 'cells': world.free.size}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
    d = json.loads(out.stdout.strip().splitlines()[-1])
    d["bytes_per_cell"] = (d["peak_kb"] - d["before_kb"]) * 1024 / d["cells"]
    return d


def _status_kb(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return float(line.split()[1])
    return float("nan")


def _rss_kb():
    return _status_kb("VmRSS")


def _hwm_kb():
    return _status_kb("VmHWM")


def _reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1020")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--before", default="main", help="git revision of the 'old' multigrid")
    ap.add_argument("--memory", action="store_true", help="also measure peak RSS per cell")
    args = ap.parse_args(argv)
    from hjbplan.solvers import multigrid as new

    new.precompile()
    old = _old_module(args.before, Path(tempfile.mkdtemp()))
    if old is not None:
        old.precompile()
    print(f"load before: {os.getloadavg()}")
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        world, st, diag, W, rhs = _system(n)
        best: dict[str, tuple] = {}
        for _ in range(args.reps):
            for which, mod in (("new", new), ("old", old), ("pyamg", None)):
                if which == "old" and old is None:
                    continue
                r = _solve(which, mod, world, st, diag, W, rhs)
                if which not in best or r[0] < best[which][0]:
                    best[which] = r
        row = {"n": world.shape[0], "unknowns": int(diag.size),
               **{f"{k}_s": v[0] for k, v in best.items()},
               **{f"{k}_iters": v[1] for k, v in best.items()},
               **{f"{k}_relres": v[2] for k, v in best.items()}}
        row["new_over_pyamg"] = best["new"][0] / best["pyamg"][0]
        if "old" in best:
            row["new_over_old"] = best["new"][0] / best["old"][0]
        if args.memory:
            for which in best:
                row[f"{which}_mem"] = _peak_child(which, n, args.before)
        rows.append(row)
        print(json.dumps(row, default=float))
    print(f"load after: {os.getloadavg()}")
    return rows


if __name__ == "__main__":
    main()

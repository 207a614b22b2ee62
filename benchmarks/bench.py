"""The benchmark runner (issues 5 and 9): hjbplan against the tools users would pick instead, in one run.

Run it with ``python -m benchmarks.bench`` or ``python -m benchmarks.run`` (same options; ``--help``).
For each map
family (the paper's maze scaled up, an open room with walls, a dense random map, a long thin
maze; see :mod:`hjbplan.problems.mapgen`) and size it runs, side by side:

* **harmonic**: :func:`hjbplan.solvers.harmonic.solve_harmonic` vs pyamg (Ruge–Stuben setup + CG-accelerated
  solve, ``tol=1e-10``) vs SciPy's sparse direct ``spsolve`` (small sizes only), each on the same
  5-point Laplace system (assembled here, independently of hjbplan's stencil); relative residual
  ``‖b − AΦ‖₂/‖b‖₂`` of every answer and max difference of the values;
* **σ = 0**: :func:`hjbplan.solvers.hjb.solve_hjb` vs scikit-fmm ``travel_time`` (obstacles masked, speed 1,
  ``dx = δ``, goals as the zero level set), comparing J with −γ^T;
* **σ ∈ {0, 0.5, 1, 50, 10⁶}**: hjbplan's default (policy iteration) path for both control rules,
  and, on the smallest maze, its own value iteration (Gauss–Seidel and Jacobi: the paper's
  relaxation) capped at a sweep budget and extrapolated to the tolerance from the observed rate.

Every case runs in its own subprocess (``python -m benchmarks.bench --case ...``) so that its peak
memory can be read (VmHWM of ``/proc/self/status``, reset with ``/proc/self/clear_refs`` just before
the solve; ``ru_maxrss`` where that is not possible). Each subprocess first solves a small map of
the same kind (numba compilation and caches warm), then times the solve ``reps`` times and reports
the median. Results go to a Markdown report (default ``docs/benchmarks.md``).

This module is the benchmark *runner*, a thin layer over the numerical core: it prints, writes
files and spawns processes; the core does none of that.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "build_world", "laplace_system", "extrapolate_sweeps", "fit_exponent",
           "FAMILIES", "SIGMAS"]

FAMILIES = ("maze", "room", "random", "longmaze")
FAMILY_TEXT = {
    "maze": "the paper's maze (Fig. 2, 60×60, δ = 1) scaled up by np.kron (δ = 1 kept)",
    "room": "open room with 3 baffle walls (`open_room(n, walls=3)`)",
    "random": "dense random map, 30 % obstacle cells, cut-off pockets filled (`random_map(n, 0.3, 0)`)",
    "longmaze": "long thin perfect maze, corridors 3 cells, walls 1 (`long_maze(n, 3, 0)`)",
}
SIGMAS = (0.0, 0.5, 1.0, 50.0, 1e6)
#: the rest of the σ dial, timed on the maze at DIAL_N² only (paper rule, paired with our
#: harmonic solve): between the target σ the regimes change (the upwind sweeps and front
#: corrections to σ² = 25δ, the multilevel start below σ² = 50δ, the Laplace-preconditioned
#: evaluations from there), and a user moves σ through all of them
DIAL_SIGMAS = (0.25, 1.5, 2.0, 3.0, 5.0, 7.0, 10.0)
DIAL_N = 1024
# the targets of issue 9 (ratios measured side by side in one run)
HARMONIC_VS_PYAMG = 0.25  # harmonic setup+solve over pyamg Ruge–Stuben setup+solve
SIGMA_VS_HARMONIC = 3.0  # every σ > 0, paper rule, over our own harmonic solve
#: Largest n whose σ > 0 paper-rule cases time the harmonic solve beside each run, and whose
#: exact-rule cases the paper rule's (the ratio's denominator from the same process and minutes;
#: above it the memory target is what counts)
PAIRED_MAX = 2048
SIGMA0_VS_FMM = 1.0  # σ = 0 over scikit-fmm travel_time
EXACT_VS_PAPER = 1.5  # exact rule over the paper rule, every σ
MAX_EXPONENT = 1.1  # time ∝ cells^e, 256² to 2040²
BIG_SECONDS = 60.0  # 2040², every σ > 0
INCREMENTAL_RATIO = 0.2  # warm re-solve over a cold solve after a 12 × 12 block is added
#: Repetitions of the incremental case (the edit undone and redone): the verdict is the median of
#: their warm/cold ratios (until round 13 one repetition: the harmonic ratio read 0.16–0.26 in
#: different runs of the same code, a 0.13 s warm solve against the machine's load)
INCREMENTAL_REPEAT = 5
GAMMA = 0.99
HJB_TOL = 1e-10
HARM_TOL = 1e-10
DEFAULT_SIZES = (256, 512, 1024, 2048, 4096)
QUICK_SIZES = (256, 512)


# ============================================================================== maps
def _paper_maze():
    """The lead's paper maze if it has landed, else a stand-in 60×60 maze (said in the report)."""
    try:
        from hjbplan.experiments.paper_maze import paper_maze  # type: ignore[import-not-found]

        return paper_maze(), "hjbplan.experiments.paper_maze.paper_maze()"
    except Exception:  # noqa: BLE001 - any failure means: not available yet
        from hjbplan.problems.mapgen import long_maze

        return (long_maze(60, 6, 0, wall_width=2),
                "stand-in: long_maze(60, 6, 0, wall_width=2) (paper_maze not available)")


def build_world(family: str, n: int):
    """The benchmark map of ``family`` at about ``n × n`` cells (the maze: ``60·round(n/60)``).

    Returns ``(world, description)``.
    """
    from hjbplan.problems import mapgen

    if family == "maze":
        base, src = _paper_maze()
        k = max(1, round(n / base.shape[0]))
        return mapgen.scaled(base, k), f"{src}, k = {k}"
    if family == "room":
        return mapgen.open_room(n, walls=3, seed=0), "open_room"
    if family == "random":
        return mapgen.random_map(n, 0.3, seed=0), "random_map"
    if family == "longmaze":
        return mapgen.long_maze(n, 3, seed=0), "long_maze"
    raise ValueError(f"unknown map family {family!r}; choose from {', '.join(FAMILIES)}")


def _cached_world(family: str, n: int, cache: Path | None):
    from hjbplan.world import World

    if cache is None:
        return build_world(family, n)[0]
    f = cache / f"{family}_{n}.npz"
    if f.exists():
        z = np.load(f)
        return World(z["obstacle"], z["goal"], spacing=float(z["spacing"]), cost=z["cost"],
                     edge_cost=float(z["edge_cost"]))
    w = build_world(family, n)[0]
    tmp = f.with_suffix(".tmp.npz")
    np.savez(tmp, obstacle=w.obstacle, goal=w.goal, cost=w.cost, spacing=w.spacing,
             edge_cost=w.edge_cost)
    os.replace(tmp, f)
    return w


def laplace_system(world):
    """The 5-point (2n+1-point) Laplace system of a world on its free cells, assembled here.

    ``A Φ = b`` with ``A = 2n·I − (free-neighbour adjacency)`` and ``b`` the sum of the terminal
    costs of boundary neighbours (beyond the array edge: ``edge_cost``). Only for worlds without
    periodic axes or reflecting walls (the generated ones). Returns ``(A, b, free_flat)``.
    """
    import scipy.sparse as sp

    if any(world.periodic) or world.reflecting.any() or world.edge_reflecting:
        raise ValueError("laplace_system handles absorbing, non-periodic worlds only")
    free = world.free
    shape = world.shape
    m_idx = -np.ones(shape, np.int64)
    free_flat = np.flatnonzero(free)
    m_idx.ravel()[free_flat] = np.arange(free_flat.size)
    cost = np.where(free, 0.0, world.cost)
    nd = world.ndim
    rows, cols = [], []
    b = np.zeros(free_flat.size)
    for ax in range(nd):
        for s in (-1, 1):
            # neighbour of every cell along ax by s, padded with the edge
            nb_idx = np.full(shape, -2, np.int64)  # -2: beyond the edge
            nb_cost = np.full(shape, world.edge_cost)
            src = [slice(None)] * nd
            dst = [slice(None)] * nd
            if s == 1:
                dst[ax], src[ax] = slice(0, -1), slice(1, None)
            else:
                dst[ax], src[ax] = slice(1, None), slice(0, -1)
            nb_idx[tuple(dst)] = m_idx[tuple(src)]
            nb_cost[tuple(dst)] = cost[tuple(src)]
            nbf = nb_idx.ravel()[free_flat]
            inner = nbf >= 0
            rows.append(np.flatnonzero(inner))
            cols.append(nbf[inner])
            b += np.where(inner, 0.0, nb_cost.ravel()[free_flat])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    m = free_flat.size
    A = sp.csr_matrix((-np.ones(r.size), (r, c)), shape=(m, m)) + 2.0 * nd * sp.identity(
        m, format="csr")
    return A.tocsr(), b, free_flat


# ============================================================================== numerics of the report
def extrapolate_sweeps(residuals: Sequence[float], tol: float) -> tuple[float, float]:
    """Sweeps a linearly converging iteration needs to reach ``tol``, from its residual history.

    The convergence factor ρ is the least-squares slope of ``log r_k`` over the last half of the
    history (at least 4 points). Returns ``(rho, sweeps)``; ``sweeps`` is ``len(residuals)`` when
    already converged and ``inf`` when no decrease is observed (ρ ≥ 1).
    """
    r = np.asarray(residuals, dtype=float)
    if r.size and r[-1] <= tol:
        return float("nan"), float(r.size)
    ok = np.isfinite(r) & (r > 0)
    k = np.arange(1, r.size + 1)[ok]
    r = r[ok]
    if r.size < 4:
        return float("nan"), float("inf")
    tail = slice(r.size // 2, None)
    if r[tail].size < 4:
        tail = slice(-4, None)
    slope = np.polyfit(k[tail], np.log(r[tail]), 1)[0]
    rho = float(np.exp(slope))
    if not rho < 1.0:
        return rho, float("inf")
    return rho, float(k[-1] + max(0.0, math.log(tol / r[-1]) / math.log(rho)))


def fit_exponent(cells: Sequence[float], times: Sequence[float]) -> float:
    """Least-squares slope of ``log t`` against ``log cells`` (NaN with fewer than 2 points)."""
    c = np.asarray(cells, float)
    t = np.asarray(times, float)
    ok = np.isfinite(t) & (t > 0) & (c > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(c[ok]), np.log(t[ok]), 1)[0])


# ============================================================================== one case (child side)
def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _rss_mb(key: str) -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _copy_time(size: int, reps: int = 5) -> float:
    a = np.random.default_rng(0).random(size)
    b = np.empty_like(a)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        np.copyto(b, a)
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def _relres(A, x, b) -> float:
    return float(np.linalg.norm(b - A @ x) / np.linalg.norm(b))


def _solve_once(spec: dict, world, state: dict) -> dict:
    """One timed solve of a case. Returns metrics; stores the value field in ``state``."""
    solver = spec["solver"]
    out: dict[str, Any] = {}
    if solver == "hjbplan-harmonic":
        from hjbplan.solvers.harmonic import solve_harmonic

        t = time.perf_counter()
        sol = solve_harmonic(world, tol=spec.get("tol", HARM_TOL))
        out["time"] = time.perf_counter() - t
        out["iterations"] = sol.iterations
        state["value"] = sol.value
    elif solver == "pyamg":
        import pyamg

        A, b = state["A"], state["b"]
        t = time.perf_counter()
        ml = pyamg.ruge_stuben_solver(A)
        t1 = time.perf_counter()
        res: list[float] = []
        x = ml.solve(b, tol=spec.get("tol", HARM_TOL), accel="cg", residuals=res, maxiter=500)
        t2 = time.perf_counter()
        out.update(time=t2 - t, setup=t1 - t, solve=t2 - t1, iterations=max(len(res) - 1, 0))
        state["x"] = x
    elif solver == "direct":
        import scipy.sparse.linalg as spla

        A, b = state["A"], state["b"]
        t = time.perf_counter()
        x = spla.spsolve(A.tocsc(), b)
        out["time"] = time.perf_counter() - t
        out["iterations"] = 1
        state["x"] = x
    elif solver == "skfmm":
        import skfmm

        # zero level set AT the goal nodes (phi = -1e-6 there, +1 elsewhere): skfmm places the
        # front by linear interpolation, so T is the node-to-goal-node distance as in hjbplan
        # (phi = -1/+1 would put it half a cell out and shift T by δ/2)
        phi = np.ma.MaskedArray(np.where(world.goal, -1e-6, 1.0), mask=world.obstacle)
        speed = np.ones(world.shape)
        t = time.perf_counter()
        T = skfmm.travel_time(phi, speed, dx=world.spacing)
        out["time"] = time.perf_counter() - t
        out["iterations"] = 1
        T = np.ma.filled(T, np.nan)
        T[world.goal] = 0.0  # goal nodes: travel time 0 by definition (skfmm gives ~1e-6 there)
        state["T"] = T
    elif solver == "incremental":
        from benchmarks.bench_incremental import run as run_incremental

        t = time.perf_counter()
        out["incremental"] = run_incremental(int(spec["n"]), INCREMENTAL_REPEAT)
        out["time"] = time.perf_counter() - t
        out["iterations"] = 1
        state["value"] = np.array(world.cost, dtype=float)
    elif solver in ("hjbplan-hjb", "vi"):
        from hjbplan.solvers.hjb import bellman_residual, solve_hjb

        kw = dict(sigma=spec["sigma"], gamma=spec.get("gamma", GAMMA), control=spec["control"],
                  tol=spec.get("tol", HJB_TOL))
        stamps: list[float] = []
        if solver == "vi":
            kw.update(iteration=spec["method"], max_iter=spec["cap"], throw=False,
                      callback=lambda info: stamps.append(time.perf_counter()))
        t = time.perf_counter()
        sol = solve_hjb(world, **kw)
        out["time"] = time.perf_counter() - t
        out["solve_peak_mb"] = _rss_mb("VmHWM")  # before bellman_residual's own arrays below
        out["iterations"] = sol.iterations
        out["residual"] = sol.residual
        out["converged"] = bool(sol.converged)
        out["bellman"] = bellman_residual(sol)
        if solver == "vi":
            out["residuals"] = [float(r) for r in sol.residuals]
            st = np.asarray(stamps) - t
            out["stamps"] = st.tolist()
        state["value"] = sol.value
    else:
        raise ValueError(f"unknown solver {solver!r}")
    return out


def _warm_up(spec: dict) -> float:
    """Solve the same case on a small map of the family: compiles numba, fills caches."""
    t = time.perf_counter()
    try:
        from hjbplan.solvers import multigrid

        multigrid.precompile()
    except Exception:  # noqa: BLE001 - the solve below still warms what it uses
        pass
    small = dict(spec, n=64)
    if small["solver"] == "vi":
        small["cap"] = 5
    w = build_world(spec["family"], 64)[0]
    state: dict = {}
    if small["solver"] in ("pyamg", "direct"):
        state["A"], state["b"], _ = laplace_system(w)
    try:
        _solve_once(small, w, state)
    except Exception:  # noqa: BLE001 - a failure shows up in the timed run
        pass
    return time.perf_counter() - t


def _partner_spec(spec: dict) -> tuple[str, dict] | tuple[None, None]:
    """The solve timed beside each run of ``spec``, and the result's key for it.

    ``spec["paired"]`` (a solver, our harmonic one): the σ > 0 paper-rule cases, whose target is
    a ratio to it. ``spec["paired_ref"]`` (a reference solver, pyamg): our harmonic cases, whose
    target is a ratio to it. ``spec["paired_rule"]`` (a control rule, the paper's): the
    exact-rule cases, whose target is a ratio to the same solve under that rule.
    """
    if spec.get("paired"):
        return "paired", dict(family=spec["family"], n=spec["n"], solver=spec["paired"])
    if spec.get("paired_ref"):
        return "paired_ref", dict(family=spec["family"], n=spec["n"], solver=spec["paired_ref"])
    if spec.get("paired_rule"):
        keep = ("family", "n", "solver", "sigma", "gamma", "tol")
        return "paired_rule", dict({k: spec[k] for k in keep if k in spec},
                                   control=spec["paired_rule"])
    return None, None


def _partner_timer(pspec: dict, world, state: dict):
    """A function that times one solve of the partner case ``pspec`` (:func:`_partner_spec`) on
    ``world``, warmed up here, plus one untimed solve: the first in a process pays its first
    touches (1024² maze harmonic 0.64–0.80 s against 0.48–0.56 s after). ``state``: the case's
    own, whose Laplace system (``A``, ``b``: :func:`run_case` builds it for the harmonic cases,
    the only ones paired with pyamg) a pyamg partner solves.

    :func:`run_case` calls it before the case's first run and after each run (H₀, S₁, H₁, ...,
    S_k, H_k); run i's ratio is S_i / ((H_{i-1} + H_i)/2), so a load change during the case
    enters both sides of it.
    """
    _warm_up(pspec)  # the partner's kernels and caches, as its own case has them
    pstate = {k: state[k] for k in ("A", "b", "free_flat") if k in state}

    def timed() -> float:
        return _solve_once(pspec, world, dict(pstate))["time"]  # its fields are dropped at once

    timed()
    return timed


def run_case(spec: dict, cache: Path | None, outdir: Path | None, *, warm: bool = True) -> dict:
    """Run one benchmark case and return its metrics (the child's entry point).

    ``spec``: family, n, solver, and for the HJB cases sigma, control (method, cap for "vi").
    The value field is written to ``outdir/<id>.npy`` (or kept in the result under "_value" when
    ``outdir`` is None) for the parent's comparisons.
    """
    res: dict[str, Any] = {"spec": spec}
    warm_s = _warm_up(spec) if warm else 0.0
    world = _cached_world(spec["family"], spec["n"], cache)
    res["shape"] = list(world.shape)
    res["cells"] = int(np.prod(world.shape))
    res["free"] = int(world.free.sum())
    res["warmup_s"] = warm_s
    state: dict = {}
    if spec["solver"] in ("pyamg", "direct", "hjbplan-harmonic"):
        state["A"], state["b"], state["free_flat"] = laplace_system(world)
    res["copy_s"] = _copy_time(res["cells"])
    res["baseline_mb"] = _rss_mb("VmRSS")
    reps = int(spec.get("reps", 3))
    runs = []
    pkey, pspec = _partner_spec(spec)
    partner = _partner_timer(pspec, world, state) if pspec else None
    hs = [partner()] if partner else []
    # the peak is reset before each run and read after it: the partner's solves between the
    # runs are not in it
    peak, reset_ok = 0.0, True
    for i in range(reps):
        reset_ok = _reset_peak() and reset_ok
        runs.append(_solve_once(spec, world, state))
        peak = max(peak, _rss_mb("VmHWM"))
        if partner:
            hs.append(partner())
        if i == 0 and runs[0]["time"] > spec.get("rep_limit_s", 10.0):
            break  # one run is all that is affordable
    res["peak_mb"] = peak
    if partner:
        ratios = [r["time"] / (0.5 * (hs[k] + hs[k + 1])) for k, r in enumerate(runs)]
        if pkey == "paired":
            res["paired"] = dict(solver=spec["paired"], harmonic_times=hs, ratios=ratios,
                                 ratio=float(np.median(ratios)), harmonic=float(np.median(hs)))
        else:  # paired_ref / paired_rule: who the partner was, its times, the ratios
            who = {k: v for k, v in pspec.items() if k in ("solver", "control")}
            res[pkey] = dict(who, times=hs, ratios=ratios, ratio=float(np.median(ratios)),
                             time=float(np.median(hs)))
    res["peak_method"] = "VmHWM after clear_refs" if reset_ok else "ru_maxrss (process lifetime)"
    # the solve's own peak: the first run's VmHWM read right after its solve (the HJB cases then
    # build bellman_residual's stencil and differences, which peak_mb includes)
    res["solve_peak_mb"] = runs[0].get("solve_peak_mb", res["peak_mb"])
    res["reps"] = len(runs)
    res["time"] = float(np.median([r["time"] for r in runs]))
    for k in ("setup", "solve"):
        if k in runs[0]:
            res[k] = float(np.median([r[k] for r in runs]))
    for k, v in runs[-1].items():
        if k not in ("time", "setup", "solve"):
            res[k] = v
    # a value field for comparisons (full grid, NaN off the unknowns where needed)
    A, b = state.get("A"), state.get("b")
    if "x" in state:
        res["relres"] = _relres(A, state["x"], b)
        val = np.array(world.cost, dtype=float)
        val.ravel()[state["free_flat"]] = state["x"]
    elif "T" in state:
        val = state["T"]
    else:
        val = state["value"]
        if A is not None:
            res["relres"] = _relres(A, val.ravel()[state["free_flat"]], b)
    if spec["solver"] != "vi":
        if outdir is None:
            res["_value"] = val
        else:
            f = outdir / f"{spec['id']}.npy"
            np.save(f, val)
            res["value_file"] = str(f)
    return res


# ============================================================================== plan and parent side
@dataclass
class Plan:
    cases: list[dict] = field(default_factory=list)

    def add(self, **spec) -> None:
        spec["id"] = f"c{len(self.cases):04d}"
        self.cases.append(spec)


def make_plan(families: Sequence[str], sizes: Sequence[int], *, reps: int, vi_cap: int,
              vi_size: int, direct_max: int, pyamg_max: int, all_families_max: int,
              exact_max: int, sigmas: Sequence[float] = SIGMAS) -> Plan:
    """The ordered list of cases, most important first, so that a time budget cuts the least useful.

    First the maze (the issue's target map) up to 1024², then every other family at the smallest
    size, then the maze above 1024², then the other families at the remaining sizes
    ≤ ``all_families_max``. The exact rule runs above ``exact_max`` only at σ = 0.5; pyamg up
    to ``pyamg_max``; the direct solve up to ``direct_max``; value iteration on the maze at
    ``vi_size`` only. The paper rule's σ > 0 cases up to ``PAIRED_MAX`` time our harmonic solve
    beside each run, and the exact rule's cases the paper rule's solve (:func:`_partner_timer`):
    their targets are ratios to these.
    """
    plan = Plan()
    ns = sorted(sizes)
    others = [f for f in families if f != "maze"]
    maze = "maze" in families
    order = [("maze", n) for n in ns if maze and n <= 1024]
    order += [(f, n) for n in ns[:1] for f in others]  # every family at the smallest size
    order += [("maze", n) for n in ns if maze and n > 1024]
    order += [(f, n) for n in ns[1:] if n <= all_families_max for f in others]
    for f, n in order:
        common = dict(family=f, n=n, reps=reps)
        ref = dict(paired_ref="pyamg") if n <= min(pyamg_max, PAIRED_MAX) else {}
        plan.add(group="harmonic", solver="hjbplan-harmonic", **common, **ref)
        if n <= pyamg_max:
            plan.add(group="harmonic", solver="pyamg", **common)
        if n <= direct_max:
            plan.add(group="harmonic", solver="direct", **common)
        plan.add(group="sigma0", solver="skfmm", **common)
        for s in sigmas:
            for c in ("paper", "exact"):
                if c == "exact" and n > exact_max and s != 0.5:
                    continue
                extra = {}
                if c == "paper" and s > 0 and n <= PAIRED_MAX:
                    extra["paired"] = "hjbplan-harmonic"  # its target is a ratio to it
                if c == "exact" and n <= PAIRED_MAX:
                    extra["paired_rule"] = "paper"  # its target is a ratio to the paper rule
                plan.add(group="hjb", solver="hjbplan-hjb", sigma=float(s), control=c, **common,
                         **extra)
        if f == "maze" and n == DIAL_N:
            for s in DIAL_SIGMAS:
                plan.add(group="dial", solver="hjbplan-hjb", sigma=float(s), control="paper",
                         paired="hjbplan-harmonic", **common)
        if f == "maze" and n == vi_size:
            for s in sigmas:
                for c in ("paper", "exact"):
                    for m in ("gauss-seidel", "jacobi"):
                        plan.add(group="vi", solver="vi", sigma=float(s), control=c, method=m,
                                 cap=vi_cap, family=f, n=n, reps=1)
    if maze and ns:  # warm vs cold re-solve after a local edit (benchmarks/bench_incremental.py)
        plan.add(group="incremental", solver="incremental", family="maze", n=min(1024, ns[-1]),
                 reps=1)
    return plan


def _key(spec: dict) -> tuple:
    return (spec["family"], spec["solver"], spec.get("sigma"), spec.get("control"),
            spec.get("method"))


def _run_child(spec: dict, cache: Path, outdir: Path, timeout: float) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.bench", "--case", json.dumps(spec), "--cache",
           str(cache), "--outdir", str(outdir)]
    env = dict(os.environ)
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                           cwd=Path(__file__).resolve().parent.parent)
    except subprocess.TimeoutExpired:
        return {"spec": spec, "error": f"timeout after {timeout:.0f} s"}
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not lines:
        err = (p.stderr.strip().splitlines() or ["no output"])[-1]
        if p.returncode < 0 or p.returncode == 137:
            err = f"killed (signal {-p.returncode}; out of memory?) {err}"
        return {"spec": spec, "error": err[:300]}
    return json.loads(lines[-1])


def _compare(results: list[dict], inline: bool) -> None:
    """Cross-comparisons between value fields of the same map; drops the fields afterwards."""
    def load(r):
        if "_value" in r:
            return r["_value"]
        f = r.get("value_file")
        return np.load(f) if f and os.path.exists(f) else None

    by_map: dict[tuple, list[dict]] = {}
    for r in results:
        if "error" not in r:
            by_map.setdefault((r["spec"]["family"], r["spec"]["n"]), []).append(r)
    for (_f, _n), rs in by_map.items():
        world = None
        ref = {r["spec"]["solver"]: r for r in rs if r["spec"]["group"] == "harmonic"}
        if "hjbplan-harmonic" in ref:
            v0 = load(ref["hjbplan-harmonic"])
            for name in ("pyamg", "direct"):
                if name in ref and v0 is not None:
                    v1 = load(ref[name])
                    ref[name]["maxdiff"] = float(np.max(np.abs(v1 - v0)))
        fast = {(r["spec"]["sigma"], r["spec"]["control"]): r for r in rs
                if r["spec"]["solver"] == "hjbplan-hjb"}
        fmm = next((r for r in rs if r["spec"]["solver"] == "skfmm"), None)
        if fmm is not None:
            T = load(fmm)
            for c in ("paper", "exact"):
                r = fast.get((0.0, c))
                if r is None or T is None:
                    continue
                J = load(r)
                if world is None:
                    from hjbplan.world import World  # noqa: F401

                free = np.isfinite(T) & (J < 0) & np.isfinite(J)
                mask = np.isfinite(T)
                gam = r["spec"].get("gamma", GAMMA)
                ref_J = -np.power(gam, np.where(mask, T, 0.0))
                d = np.abs(J - ref_J)[mask & ~np.isnan(J)]
                # only cells the solver actually sees as free (T > 0 off the goal)
                r["fmm_maxdiff"] = float(d.max()) if d.size else float("nan")
                r["fmm_meandiff"] = float(d.mean()) if d.size else float("nan")
                rep = free & (J < -1e-290) & (T > 0)
                if rep.any():
                    Th = np.log(-J[rep]) / np.log(gam)
                    rel = np.abs(Th - T[rep]) / T[rep]
                    r["fmm_T_median_rel"] = float(np.median(rel))
                    r["fmm_T_max_rel"] = float(np.max(rel))
                    r["fmm_T_cells"] = int(rep.sum())
        for r in rs:
            r.pop("_value", None)
            f = r.pop("value_file", None)
            if f and os.path.exists(f):
                os.remove(f)


# ============================================================================== report
def _fmt(x, spec=".3g", none="—") -> str:
    if x is None:
        return none
    if isinstance(x, float) and not math.isfinite(x):
        return "∞" if x > 0 else none
    return format(x, spec)


def _machine() -> dict:
    info: dict[str, Any] = {}
    model = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info["cpu"] = model
    info["cores"] = os.cpu_count()
    try:
        info["cores_usable"] = len(os.sched_getaffinity(0))
    except AttributeError:
        info["cores_usable"] = os.cpu_count()
    mem = "unknown"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal"):
                    mem = f"{int(line.split()[1]) / 1024**2:.1f} GiB"
    except OSError:
        pass
    info["memory"] = mem
    vers = {"python": platform.python_version()}
    for mod in ("numpy", "scipy", "pyamg", "numba", "skfmm"):
        try:
            vers[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001
            vers[mod] = "not installed"
    info["versions"] = vers
    blas = "unknown"
    try:
        cfg = np.show_config(mode="dicts")
        b = cfg.get("Build Dependencies", {}).get("blas", {})
        blas = f"{b.get('name', '?')} {b.get('version', '')}".strip()
    except Exception:  # noqa: BLE001
        pass
    envs = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                       "NUMBA_NUM_THREADS") if k in os.environ}
    try:
        import numba

        envs.setdefault("numba threads", str(numba.config.NUMBA_NUM_THREADS))
    except Exception:  # noqa: BLE001
        pass
    info["blas"] = blas
    info["threads"] = ", ".join(f"{k}={v}" for k, v in envs.items()) or (
        "no thread variables set (libraries use all cores)")
    info["platform"] = platform.platform()
    return info


def _git_state() -> str:
    """The commit of the checkout and whether hjbplan/ has uncommitted changes ('' outside git)."""
    pinned = os.environ.get("HJBPLAN_BENCH_COMMIT")
    if pinned:  # a run from a clean snapshot (git archive) of that commit
        return f"commit {pinned} (a clean snapshot of it)"
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "hjbplan"], cwd=root,
                               text=True, capture_output=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    if not head:
        return ""
    n = len(dirty.splitlines())
    return f"commit {head}" + (f" with {n} uncommitted file(s) under hjbplan/" if n else "")


def _by(results, **match):
    out = []
    for r in results:
        s = r["spec"]
        if all(s.get(k) == v for k, v in match.items()):
            out.append(r)
    return out


def _one(results, **match):
    rs = [r for r in _by(results, **match) if "error" not in r]
    return rs[0] if rs else None


def _time_or_err(r) -> str:
    if r is None:
        return "—"
    if "error" in r:
        return "failed: " + r["error"][:80].replace("|", "/")
    return _fmt(r["time"], ".3f")


def _ratio(a, b) -> float | None:
    if a is None or b is None or "error" in a or "error" in b:
        return None
    return a["time"] / b["time"] if b["time"] > 0 else None


def _paired_or_apart(r, other, key: str, name: str, row: str) -> tuple[float | None, str]:
    """``r``'s time over ``other``'s, and how it was measured: the median ratio to the partner
    timed beside ``r`` (its result's ``key``: ``paired_ref``, ``paired_rule``) where it was, else
    the ratio of the two rows (``name``, ``row``: what the partner and its row are called in the
    text)."""
    sep = _ratio(r, other)
    pr = None if r is None or "error" in r else r.get(key)
    if pr:
        rs = ", ".join(f"{x:.2f}" for x in pr["ratios"])
        sep_txt = f"; {sep:.2f}× the {row} row" if sep is not None else ""
        return pr["ratio"], (f"{r['time']:.3f} s = **{pr['ratio']:.2f}×** {name} timed beside "
                             f"it (median {pr['time']:.3f} s; run ratios {rs}){sep_txt}")
    if sep is None:
        return None, ""
    return sep, f"{r['time']:.3f} s / {other['time']:.3f} s = {sep:.2f}×"


def _exact_vs_paper(e, p) -> tuple[float | None, str]:
    """The exact rule's time over the paper rule's (:func:`_paired_or_apart`)."""
    return _paired_or_apart(e, p, "paired_rule", "the paper rule", "paper")


def _mb(r) -> str:
    return "—" if r is None or "error" in r else f"{r['peak_mb']:.0f}"


def _bpc(r) -> str:
    """Bytes per grid cell of the solve's peak resident memory (interpreter and map included)."""
    if r is None or "error" in r or not r.get("cells"):
        return "—"
    return f"{r.get('solve_peak_mb', r['peak_mb']) * 2**20 / r['cells']:.0f}"


def _passes(r) -> str:
    if r is None or "error" in r or r.get("copy_s", 0) <= 0:
        return "—"
    return f"{r['time'] / r['copy_s']:.0f}"


def write_report(results: list[dict], meta: dict, path: Path) -> str:
    """Render the Markdown report and write it to ``path`` (atomically); return the text."""
    R = results
    mach = meta["machine"]
    v = mach["versions"]
    L: list[str] = []
    A = L.append
    A("# Benchmarks")
    A("")
    A(f"Generated by `{meta['command']}` on {meta['date']} in {meta['wall_s'] / 60:.1f} min "
      "(this file is written by the runner; do not edit by hand).")
    A("")
    A("## Machine")
    A("")
    A(f"- CPU: {mach['cpu']}, {mach['cores']} cores ({mach['cores_usable']} usable), "
      f"memory {mach['memory']}; {mach['platform']}")
    A(f"- Python {v['python']}, numpy {v['numpy']}, scipy {v['scipy']}, pyamg {v['pyamg']}, "
      f"numba {v['numba']}, scikit-fmm {v['skfmm']}; BLAS: {mach['blas']}; threads: "
      f"{mach['threads']}")
    if "load" in meta:
        l0, l1 = meta["load"]
        A(f"- Load average (1 / 5 / 15 min) at the start {l0[0]:.2f} / {l0[1]:.2f} / {l0[2]:.2f}, at "
          f"the end {l1[0]:.2f} / {l1[1]:.2f} / {l1[2]:.2f}: other work on this machine shares the "
          "cores, so absolute times carry that noise; the ratios compare solves of the same run.")
    if meta.get("git") and meta["git"][0]:
        g0, g1 = meta["git"]
        A(f"- Code: {g0} at the start" + ("" if g1 == g0 else f", {g1} at the end (the core "
          "changed during the run: each case imports the working tree as it was when it "
          "started)") + ".")
    A("")
    A("## How it is measured")
    A("")
    A("- Every case runs in its own subprocess. It first solves the same case on a 64² map of the "
      "same family (numba compilation and caches warm: **compile time is excluded** from every "
      "timing), then times the solve `reps` times (3, or 1 when one run takes over "
      f"{meta['rep_limit_s']:.0f} s) and reports the **median** wall time. The reps column says "
      "how many.")
    if any(r.get("paired") for r in R):
        A("- **σ > 0 against our harmonic solve** (the paper rule, up to "
          f"{meta.get('paired_max', PAIRED_MAX)}²): the case's subprocess also times our harmonic "
          "solve of the same map before and after each of its runs (H₀, S₁, H₁, ..., S_k, H_k, "
          "after one untimed harmonic solve); run i's ratio is S_i / ((H_{i−1} + H_i)/2) and "
          "the target's verdict is the median of these. The load of the machine then enters "
          "both sides of each ratio; the ratio to the separate harmonic case is shown beside "
          "it. The harmonic solves are not in the case's peak memory (the peak is reset before "
          "each of its runs and read after it).")
    if any(r.get("paired_ref") for r in R):
        A("- **Our harmonic solve against pyamg** (up to "
          f"{meta.get('paired_max', PAIRED_MAX)}²): the harmonic case's subprocess times pyamg's "
          "setup + solve of the same Laplace system the same way (P₀, H₁, P₁, ..., H_k, P_k, "
          "after one untimed pyamg solve); *time / pyamg* of the harmonic rows and the target's "
          "verdict are the median of H_i / ((P_{i−1} + P_i)/2), the ratio of the two separate "
          "rows is shown beside it.")
    if any(r.get("paired_rule") for r in R):
        A("- **The exact rule against the paper rule** (up to "
          f"{meta.get('paired_max', PAIRED_MAX)}²): the exact rule's subprocess times the paper "
          "rule's solve of the same map and σ the same way (P₀, E₁, P₁, ..., E_k, P_k, after one "
          "untimed paper solve); *exact / paper* and the target's verdict are the median of "
          "E_i / ((P_{i−1} + P_i)/2), the ratio of the two separate rows is shown beside it "
          "(two processes minutes apart differ by up to ±15 % on the same code here).")
    A("- **Peak memory**: the subprocess's peak resident set (VmHWM of /proc/self/status) during "
      "the timed solves, reset with `/proc/self/clear_refs` just before them; it includes the "
      "interpreter, the libraries and the map (the *baseline* RSS before the solve is "
      "listed per family below).")
    A("- **B/cell**: the solve's own peak resident set over the grid cells (interpreter, libraries "
      "and map included): VmHWM read right after the first timed solve, before the HJB cases "
      "compute `bellman_residual` (its stencil and differences are in *peak MB*).")
    A("- **Memory pass**: a measured `np.copyto` of a float64 array with one entry per grid "
      "cell; *passes* = solve time / copy time, i.e. how many full sweeps over one float64 "
      "grid the solve costs (the bandwidth floor is ~1 pass; a relaxation sweep over the "
      "stencil is ~10).")
    A(f"- Tolerances: hjbplan HJB `tol={HJB_TOL:g}` (scaled Bellman residual max|BJ−J|·N/δ, which "
      "bounds the plain one); the *Bellman* column is the plain `bellman_residual(sol)` = "
      f"max|BJ − J|. Harmonic: hjbplan and pyamg `tol={HARM_TOL:g}` (relative residual; pyamg "
      "Ruge–Stuben, `accel='cg'`); spsolve is a direct LU (SuperLU, COLAMD). The *rel. res.* "
      "column is ‖b − AΦ‖₂/‖b‖₂ of each answer against the same Laplace system, assembled by the "
      "runner independently of hjbplan.")
    A(f"- Discount γ = {GAMMA} for every HJB solve; δ = 1 on every map; goal cost −1, obstacle "
      "and edge cost +1.")
    A("- Maps: " + "; ".join(f"**{f}**: {FAMILY_TEXT[f]}" for f in meta["families"]) + ".")
    A(f"- Maze source: {meta['maze_source']}.")
    A("")
    # ------------------------------------------------------------------ targets
    A("## Targets (issue 9)")
    A("")
    A("| target | measured | met? |")
    A("| --- | --- | --- |")
    for row in _targets(R, meta):
        A("| " + " | ".join(row) + " |")
    A("")
    root = Path(__file__).resolve().parent.parent
    analysis = root / "benchmarks" / "analysis.md"
    if analysis.is_file():  # the hand-written why of the misses, kept beside the runner
        A(analysis.read_text(encoding="utf-8").rstrip("\n"))
        A("")
    if meta.get("before"):
        L.extend(_before_after(R, meta["before"]))
    # ------------------------------------------------------------------ harmonic
    A("## Harmonic (Laplace, σ → ∞)")
    A("")
    A("| map | n | free cells | method | time (s) | pyamg setup / solve (s) | reps | iters "
      "| rel. res. | max abs diff of values vs hjbplan | peak MB | time / pyamg | passes | B/cell |")
    A("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for f, n in _maps(R):
        pa = _one(R, family=f, n=n, solver="pyamg")
        for solver in ("hjbplan-harmonic", "pyamg", "direct"):
            for r in _by(R, family=f, n=n, solver=solver):
                ok = "error" not in r
                sp_ = f"{r['setup']:.3f} / {r['solve']:.3f}" if ok and "setup" in r else "—"
                A(f"| {f} | {_shape(r)} | {_free(r)} | {solver} | {_time_or_err(r)} | {sp_} | "
                  f"{r.get('reps', '—')} | {r.get('iterations', '—')} | {_fmt(r.get('relres'))} | "
                  f"{_fmt(r.get('maxdiff'))} | {_mb(r)} | "
                  f"{_fmt(_paired_or_apart(r, pa, 'paired_ref', 'pyamg', 'pyamg')[0], '.2f')} | "
                  f"{_passes(r)} | {_bpc(r)} |")
    A("")
    # ------------------------------------------------------------------ sigma = 0
    A("## σ = 0: hjbplan vs scikit-fmm")
    A("")
    A("J is compared with −γ^T (T = scikit-fmm travel time, speed 1, dx = δ, obstacles masked, "
      "φ = −10⁻⁶ on goal nodes and +1 elsewhere so that the zero level set sits on the goal nodes "
      "and T is the node-to-goal distance, as in hjbplan; φ = ±1 would shift T by δ/2). The "
      "schemes differ "
      "(FMM: first-order upwind eikonal, isotropic; hjbplan: the Kushner–Dupuis chain, whose "
      "diagonal moves are a random walk over the 4 neighbours), so a first-order discrepancy is "
      "expected. *T rel. diff* compares T̂ = ln(−J)/ln γ with T on the cells where J is "
      "representable (J < −1e−290; γ^T underflows in long mazes).")
    A("")
    A("| map | n | method | time (s) | reps | iters | Bellman | peak MB | time / fmm | "
      "max / mean abs(J + γ^T) | T rel. diff median / max | passes | B/cell |")
    A("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for f, n in _maps(R):
        fmm = _one(R, family=f, n=n, solver="skfmm")
        for r in _by(R, family=f, n=n, solver="skfmm"):
            A(f"| {f} | {_shape(r)} | skfmm travel_time | {_time_or_err(r)} | {r.get('reps', '—')}"
              f" | — | — | {_mb(r)} | 1 | — | — | {_passes(r)} | {_bpc(r)} |")
        for c in ("paper", "exact"):
            for r in _by(R, family=f, n=n, solver="hjbplan-hjb", sigma=0.0, control=c):
                dd = (f"{_fmt(r.get('fmm_maxdiff'))} / {_fmt(r.get('fmm_meandiff'))}"
                      if "fmm_maxdiff" in r else "—")
                tt = (f"{_fmt(r.get('fmm_T_median_rel'))} / {_fmt(r.get('fmm_T_max_rel'))}"
                      if "fmm_T_median_rel" in r else "—")
                A(f"| {f} | {_shape(r)} | hjbplan {c} | {_time_or_err(r)} | {r.get('reps', '—')} | "
                  f"{r.get('iterations', '—')} | {_fmt(r.get('bellman'))} | {_mb(r)} | "
                  f"{_fmt(_ratio(r, fmm), '.2f')} | {dd} | {tt} | {_passes(r)} | {_bpc(r)} |")
    A("")
    # ------------------------------------------------------------------ hjb fast
    A("## Optimal control, hjbplan's fast path (policy iteration), every σ")
    A("")
    A("*time / pyamg*: against pyamg's Laplace setup + solve on the same map (the target's "
      "reference); *exact / paper*: time of the exact rule over the paper's rule at that σ.")
    A("")
    A("| map | n | σ | rule | time (s) | reps | policy iters | Bellman | peak MB | time / pyamg | "
      "exact / paper | passes | B/cell |")
    A("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for f, n in _maps(R):
        pa = _one(R, family=f, n=n, solver="pyamg")
        for s in SIGMAS:
            pp = _one(R, family=f, n=n, solver="hjbplan-hjb", sigma=float(s), control="paper")
            for c in ("paper", "exact"):
                for r in _by(R, family=f, n=n, solver="hjbplan-hjb", sigma=float(s), control=c):
                    ep = _exact_vs_paper(r, pp)[0] if c == "exact" else None
                    A(f"| {f} | {_shape(r)} | {s:g} | {c} | {_time_or_err(r)} | {r.get('reps', '—')}"
                      f" | {r.get('iterations', '—')} | {_fmt(r.get('bellman'))} | {_mb(r)} | "
                      f"{_fmt(_ratio(r, pa), '.2f')} | {_fmt(ep, '.2f')} | {_passes(r)} | {_bpc(r)} |")
    A("")
    # ------------------------------------------------------------------ the σ dial
    dial = sorted((r for r in _by(R, family="maze", n=DIAL_N, solver="hjbplan-hjb",
                                  control="paper") if r["spec"]["sigma"] > 0),
                  key=lambda r: r["spec"]["sigma"])
    if any(r["spec"]["sigma"] in DIAL_SIGMAS for r in dial):
        A(f"## The σ dial (maze {DIAL_N}², paper rule)")
        A("")
        A("Every σ > 0 measured on this map, the target σ among them (not a target of its own: "
          "the issue's target σ are 0.5, 1, 50 and 10⁶). *× harmonic*: the median ratio to our "
          "harmonic solve timed beside the case (see *How it is measured*). Below σ² = 50δ the "
          "solve starts from the multilevel coarse levels (to σ² = 25δ with upwind sweeps between "
          "its evaluations); from σ² = 50δ it is single-level, its evaluations preconditioned by "
          "the Laplace system's multigrid.")
        A("")
        A("| σ | time (s) | reps | × harmonic | policy iters | Bellman |")
        A("| --- | --- | --- | --- | --- | --- |")
        for r in dial:
            pr = r.get("paired")
            A(f"| {r['spec']['sigma']:g} | {_time_or_err(r)} | {r.get('reps', '—')} | "
              f"{_fmt(pr['ratio'] if pr else None, '.2f')} | {r.get('iterations', '—')} | "
              f"{_fmt(r.get('bellman'))} |")
        A("")
    # ------------------------------------------------------------------ VI
    vis = _by(R, solver="vi")
    if vis:
        A("## Against the paper's value iteration (hjbplan's own Jacobi / red–black Gauss–Seidel)")
        A("")
        A(f"Each relaxation is **capped at {meta['vi_cap']} sweeps**; the sweeps to reach the "
          f"tolerance ({HJB_TOL:g}, the same scaled residual as the fast path) are "
          "**extrapolated** from the convergence factor ρ fitted to the last half of the "
          "observed residuals, and the time from the measured time per sweep (callback time "
          "stamps). This is an estimate: value iteration at large σ often slows down further "
          "in its tail, so the extrapolated time is more likely an under- than an over-estimate. "
          "At σ² ≥ δ hjbplan iterates the deviation J − Φ and starts from Φ (Φ's solve is in the "
          "time); below, it starts from the same warm start as the fast path (at σ = 0 an "
          "ordered upwind pass, already the answer for the paper's rule, hence 1 sweep). The "
          "issue measured 50,210 sweeps (98 s) to convergence at σ = 50 on a 256² map, 5× "
          "the extrapolated count here: the extrapolation favours value iteration. "
          "*speed-up* = extrapolated VI time / fast-path time (same σ and rule).")
        A("")
        A("| map | n | σ | rule | method | sweeps run | time run (s) | residual reached | ρ | "
          "sweeps to tol (extrap.) | time to tol (extrap., s) | speed-up of fast path |")
        A("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for r in vis:
            s = r["spec"]
            if "error" in r:
                A(f"| {s['family']} | {s['n']}² | {s['sigma']:g} | {s['control']} | {s['method']} | "
                  f"{_time_or_err(r)} | | | | | | |")
                continue
            fast = _one(R, family=s["family"], n=s["n"], solver="hjbplan-hjb", sigma=s["sigma"],
                        control=s["control"])
            sp_ = (r["vi_time_est"] / fast["time"]) if fast and math.isfinite(
                r["vi_time_est"]) else None
            conv = " (converged)" if r.get("converged") else ""
            A(f"| {s['family']} | {_shape(r)} | {s['sigma']:g} | {s['control']} | {s['method']} | "
              f"{r['iterations']}{conv} | {r['time']:.2f} | {_fmt(r['residual'])} | "
              f"{_fmt(r['vi_rho'], '.6f')} | {_fmt(r['vi_sweeps_est'], '.3g')} | "
              f"{_fmt(r['vi_time_est'], '.3g')} | {_fmt(sp_, '.0f')} |")
        A("")
    # ------------------------------------------------------------------ scaling
    A("## Scaling: fitted exponent of time against cell count")
    A("")
    A("Least-squares slope of log(time) against log(cells) over the sizes measured "
      "(256² … 2048² where present; issue 9 asks ≤ 1.1 at every σ).")
    A("")
    A("| map | method | sizes | exponent |")
    A("| --- | --- | --- | --- |")
    for row in _exponents(R):
        A("| " + " | ".join(row) + " |")
    A("")
    # ------------------------------------------------------------------ skipped
    skipped = meta.get("skipped", [])
    fails = [r for r in R if "error" in r]
    if skipped or fails:
        A("## Skipped and failed cases")
        A("")
        for r in fails:
            A(f"- failed: {_desc(r['spec'])}: {r['error']}")
        budget: dict[tuple, int] = {}
        for s, why in skipped:
            if why.startswith("total time budget"):
                k = (s["family"], s["n"])
                budget[k] = budget.get(k, 0) + 1
            else:
                A(f"- skipped: {_desc(s)}: {why}")
        if budget:
            A("- skipped for the total time budget (`--budget`): "
              + "; ".join(f"{f} {n}² ({c} cases)" for (f, n), c in budget.items())
              + " — run them with e.g. `python -m benchmarks.bench --families room,random,longmaze "
              "--sizes 512,1024`.")
        A("")
    viewer = root / "docs" / "benchmarks_viewer.md"
    if viewer.is_file():  # written by benchmarks/bench_viewer.py (a browser run of its own)
        A("#" + viewer.read_text(encoding="utf-8").rstrip("\n").replace("\n#", "\n##"))
        A("")
    A("## Baseline memory (RSS before the solve, MB)")
    A("")
    base = {}
    for r in R:
        if "error" not in r:
            base.setdefault((r["spec"]["family"], r["spec"]["n"]), []).append(r["baseline_mb"])
    A("| map | n | baseline MB (min–max over cases) |")
    A("| --- | --- | --- |")
    for (f, n), b in base.items():
        A(f"| {f} | {n} | {min(b):.0f}–{max(b):.0f} |")
    A("")
    text = "\n".join(L) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return text


def _load_results(path: Path) -> tuple[dict, list[dict]] | None:
    """``(meta, results)`` of a saved run, or None after saying why it cannot be read."""
    try:
        data = json.loads(path.read_text())
        return data["meta"], data["results"]
    except (OSError, ValueError, KeyError) as e:
        print(f"benchmarks.bench: cannot read results from {path}: {e}", file=sys.stderr)
        return None


def _before_rows(loaded: tuple[dict, list[dict]]) -> dict:
    """What a before/after table needs of an earlier run: its provenance and per-case times."""
    meta, results = loaded
    git = meta.get("git") or [None]
    cases = [{"spec": r["spec"], "time": r["time"], "iterations": r.get("iterations"),
              "peak_mb": r.get("peak_mb")} for r in results if "error" not in r and "time" in r]
    return {"date": meta.get("date", "?"), "command": meta.get("command", "?"),
            "git": git[0], "machine": (meta.get("machine") or {}).get("cpu", "?"), "cases": cases}


def _before_after(R: list[dict], before: dict) -> list[str]:
    """Markdown rows: every case of this run that the earlier run measured too, time and ratio."""
    old = {(_key(c["spec"]), c["spec"]["n"]): c for c in before["cases"]}
    L = ["## Before / after", "",
         f"Before: `{before['command']}` on {before['date']} (code {before['git'] or '?'}, "
         f"{before['machine']}); after: this run. Same machine kind; the ratio is after / before "
         "(< 1 is faster). Times are medians of separate runs, so machine load at either time "
         "enters the ratio.", "",
         "| case | before s | after s | after / before | iterations before → after |",
         "| --- | --- | --- | --- | --- |"]
    for r in R:
        if "error" in r or "time" not in r:
            continue
        o = old.get((_key(r["spec"]), r["spec"]["n"]))
        if o is None:
            continue
        its = f"{o.get('iterations', '?')} → {r.get('iterations', '?')}"
        L.append(f"| {_desc(r['spec'])} | {o['time']:.3g} | {r['time']:.3g} | "
                 f"{r['time'] / o['time']:.2f} | {its} |")
    L.append("")
    return L


def _desc(s: dict) -> str:
    parts = [s["family"], f"{s['n']}²", s["solver"]]
    if s.get("sigma") is not None:
        parts.append(f"σ={s['sigma']:g}")
    if s.get("control"):
        parts.append(s["control"])
    if s.get("method"):
        parts.append(s["method"])
    return " ".join(parts)


def _shape(r) -> str:
    if "shape" in r:
        return "×".join(str(x) for x in r["shape"])
    return f"{r['spec']['n']}²"


def _free(r) -> str:
    return f"{r['free']:,}" if "free" in r else "—"


def _maps(R):
    seen = []
    for r in R:
        k = (r["spec"]["family"], r["spec"]["n"])
        if k not in seen:
            seen.append(k)
    return seen


def _exponents(R) -> list[list[str]]:
    rows = []
    keys = []
    for r in R:
        s = r["spec"]
        k = (s["family"], s["solver"], s.get("sigma"), s.get("control"))
        if s["solver"] != "vi" and k not in keys:
            keys.append(k)
    for f, solver, sigma, c in keys:
        rs = [r for r in _by(R, family=f, solver=solver, sigma=sigma, control=c)
              if "error" not in r and r["spec"]["n"] <= 2048]
        if len(rs) < 2:
            continue
        e = fit_exponent([r["cells"] for r in rs], [r["time"] for r in rs])
        name = solver + (f" σ={sigma:g} {c}" if sigma is not None else "")
        sizes = ", ".join(str(r["spec"]["n"]) for r in rs)
        rows.append([f, name, sizes, _fmt(e, ".2f")])
    return rows


def _target_map(R, n_target=1024):
    """The maze at 1024² if measured, else the largest maze measured (said in the table)."""
    ns = sorted({r["spec"]["n"] for r in R if r["spec"]["family"] == "maze"})
    if not ns:
        return None
    return n_target if n_target in ns else max(n for n in ns if n <= n_target) if any(
        n <= n_target for n in ns) else ns[0]


def _why_missing(meta, **match) -> str:
    """Why a case has no result: its entry in the skipped list, else '—'."""
    for s, why in meta.get("skipped", []):
        if all(s.get(k) == v for k, v in match.items()):
            return why
    return "—"


def _targets(R, meta) -> list[list[str]]:
    rows: list[list[str]] = []
    n = _target_map(R)
    if n is None:
        return [["(no maze measured)", "—", "—"]]
    where = f"maze {n}²" + ("" if n == 1024 else " (1024² not measured: this is the nearest)")

    def verdict(ok: bool | None, miss: str = "") -> str:
        if ok is None:
            return "not measured"
        return "**met**" if ok else f"**missed** {miss}".strip()

    h = _one(R, family="maze", n=n, solver="hjbplan-harmonic")
    pa = _one(R, family="maze", n=n, solver="pyamg")
    rat, how = _paired_or_apart(h, pa, "paired_ref", "pyamg", "pyamg")
    if rat is not None:
        okres = h.get("relres", 1) <= 1e-10
        rows.append([f"harmonic ≤ 0.25× pyamg setup+solve, rel. res. ≤ 1e-10 ({where})",
                     f"hjbplan {how} (target ≤ {HARMONIC_VS_PYAMG}); rel. res. "
                     f"{h['relres']:.2g}",
                     verdict(rat <= HARMONIC_VS_PYAMG and okres,
                             f"(by {rat / HARMONIC_VS_PYAMG:.1f}×)" if rat > HARMONIC_VS_PYAMG
                             else "(residual)")])
    else:
        rows.append([f"harmonic ≤ 0.25× pyamg ({where})", _time_or_err(h), "not measured"])
    for s in SIGMAS:
        if s == 0.0:
            continue  # σ = 0 is measured against scikit-fmm below
        r = _one(R, family="maze", n=n, solver="hjbplan-hjb", sigma=float(s), control="paper")
        rr = _ratio(r, h)
        label = f"σ = {s:g}, paper rule ≤ {SIGMA_VS_HARMONIC:g}× our harmonic, Bellman ≤ 1e-10"
        if rr is None:
            bad = _by(R, family="maze", n=n, solver="hjbplan-hjb", sigma=float(s), control="paper")
            rows.append([label, _time_or_err(bad[0]) if bad else _why_missing(
                             meta, family="maze", n=n, solver="hjbplan-hjb", sigma=float(s),
                             control="paper"), "**missed** (no result)"])
            continue
        okb = r["bellman"] <= 1e-10
        pr = r.get("paired")
        if pr:  # the verdict is the paired ratio: its denominator ran beside it
            rs = ", ".join(f"{x:.2f}" for x in pr["ratios"])
            txt = (f"{r['time']:.3f} s = **{pr['ratio']:.2f}×** the harmonic solve timed beside "
                   f"it (median {pr['harmonic']:.3f} s; run ratios {rs}); {rr:.2f}× the "
                   f"harmonic case above; Bellman {r['bellman']:.2g}")
            rr = pr["ratio"]  # the verdict's ratio
        else:
            txt = f"{r['time']:.3f} s = {rr:.2f}× harmonic; Bellman {r['bellman']:.2g}"
        rows.append([label, txt,
                     verdict(rr <= SIGMA_VS_HARMONIC and okb,
                             f"(by {rr / SIGMA_VS_HARMONIC:.1f}×)" if rr > SIGMA_VS_HARMONIC
                             else "(residual)")])
    for s in SIGMAS:
        p = _one(R, family="maze", n=n, solver="hjbplan-hjb", sigma=float(s), control="paper")
        e = _one(R, family="maze", n=n, solver="hjbplan-hjb", sigma=float(s), control="exact")
        rr, how = _exact_vs_paper(e, p)
        if rr is None:
            bad = _by(R, family="maze", n=n, solver="hjbplan-hjb", sigma=float(s), control="exact")
            why = _why_missing(meta, family="maze", n=n, solver="hjbplan-hjb", sigma=float(s),
                               control="exact")
            rows.append([f"σ = {s:g}: exact rule ≤ {EXACT_VS_PAPER:g}× paper rule",
                         _time_or_err(bad[0]) if bad else why,
                         "**missed** (no result)" if bad or "failure" in why else "not measured"])
            continue
        rows.append([f"σ = {s:g}: exact rule ≤ {EXACT_VS_PAPER:g}× paper rule",
                     f"{how}; Bellman {e['bellman']:.2g}",
                     verdict(rr <= EXACT_VS_PAPER and e["bellman"] <= 1e-10,
                             f"(by {rr / EXACT_VS_PAPER:.1f}×)" if rr > EXACT_VS_PAPER
                             else "(residual)")])
    fm = _one(R, family="maze", n=n, solver="skfmm")
    z = _one(R, family="maze", n=n, solver="hjbplan-hjb", sigma=0.0, control="paper")
    rr = _ratio(z, fm)
    rows.append([f"σ = 0 ≤ {SIGMA0_VS_FMM:g}× scikit-fmm",
                 f"{z['time']:.3f} s vs {fm['time']:.3f} s = {rr:.2f}×" if rr is not None else "—",
                 verdict(None if rr is None else rr <= SIGMA0_VS_FMM,
                         f"(by {(rr or 0) / SIGMA0_VS_FMM:.1f}×)")])
    vi = [r for r in _by(R, solver="vi", sigma=50.0) if "error" not in r]
    if vi:
        best = []
        for r in vi:
            fast = _one(R, family=r["spec"]["family"], n=r["spec"]["n"], solver="hjbplan-hjb",
                        sigma=50.0, control=r["spec"]["control"])
            if fast and math.isfinite(r["vi_time_est"]):
                best.append((r["vi_time_est"] / fast["time"], r))
        if best:
            lo = min(best, key=lambda t: t[0])
            txt = "; ".join(f"{r['spec']['control']}/{r['spec']['method']}: {x:.0f}×"
                            for x, r in best)
            rows.append([f"≥ 1000× faster than value iteration at σ = 50 on "
                         f"{vi[0]['spec']['n']}² (extrapolated VI)", txt,
                         verdict(lo[0] >= 1000, f"(worst {lo[0]:.0f}×)")])
    else:
        rows.append(["≥ 1000× faster than value iteration at σ = 50 on 256²", "—", "not measured"])
    for name, solver, sig in (("harmonic", "hjbplan-harmonic", None),
                              ("σ = 0 paper", "hjbplan-hjb", 0.0),
                              ("σ = 0.5 paper", "hjbplan-hjb", 0.5),
                              ("σ = 50 paper", "hjbplan-hjb", 50.0)):
        match = dict(family="maze", solver=solver)
        if sig is not None:
            match.update(sigma=sig, control="paper")
        rs = [r for r in _by(R, **match) if "error" not in r and 256 <= r["spec"]["n"] <= 2048]
        if len(rs) >= 2:
            e = fit_exponent([r["cells"] for r in rs], [r["time"] for r in rs])
            span = f"{min(r['spec']['n'] for r in rs)}²–{max(r['spec']['n'] for r in rs)}²"
            full = span == "256²–2048²"
            rows.append([f"time ∝ cells^≤{MAX_EXPONENT:g}, 256²–2040² ({name}, maze)",
                         f"exponent {e:.3f} over {span}" + ("" if full else " (partial range)"),
                         verdict(e <= MAX_EXPONENT, f"({e:.3f} > {MAX_EXPONENT:g})")])
    big2 = [r for r in _by(R, family="maze", n=2048, solver="hjbplan-hjb", control="paper")
            if r["spec"].get("sigma") in SIGMAS[1:]]
    if big2:
        worst = max((r.get("time", math.inf) if "error" not in r else math.inf) for r in big2)
        rows.append([f"2040²: every σ > 0 (paper rule) in ≤ {BIG_SECONDS:g} s",
                     "; ".join(f"σ = {r['spec']['sigma']:g}: {_time_or_err(r)}" for r in big2),
                     verdict(worst <= BIG_SECONDS and len(big2) == len(SIGMAS) - 1,
                             f"(worst {worst:.0f} s)")])
    inc = _one(R, solver="incremental")
    if inc is not None and "error" not in inc:
        parts, ok = [], True
        for row in inc["incremental"]:
            if "error" in row:
                parts.append(f"{row['case']}: {row['error'][:60]}")
                ok = False
                continue
            parts.append(f"{row['case']}: {row['warm_s']:.2f} / {row['cold_s']:.2f} s = "
                         f"{row['ratio']:.2f}× (max|warm − cold| {row['max_diff']:.1e})")
            ok = ok and row["ratio"] <= INCREMENTAL_RATIO
        rows.append([f"incremental ({inc['spec']['n']}², 12 × 12 block added): warm ≤ "
                     f"{INCREMENTAL_RATIO:g}× cold", "; ".join(parts), verdict(ok)])
    else:
        bad = _by(R, solver="incremental")
        rows.append([f"incremental: warm ≤ {INCREMENTAL_RATIO:g}× cold",
                     _time_or_err(bad[0]) if bad else "—",
                     "**missed** (no result)" if bad else "not measured"])
    big = [r for r in _by(R, family="maze", n=4096) if r["spec"]["solver"] in (
        "hjbplan-hjb", "hjbplan-harmonic")]
    if big:
        ok = [r for r in big if "error" not in r]
        worst = max((r.get("solve_peak_mb", r["peak_mb"]) for r in ok), default=float("nan"))
        names = ", ".join(_desc(r["spec"]).split(" ", 2)[2] for r in ok) or "none"
        failed = "; ".join(f"{_desc(r['spec']).split(' ', 2)[2]}: {r['error'][:40]}"
                           for r in big if "error" in r)
        wanted = 1 + len(SIGMAS)  # harmonic + the paper rule at every σ
        # (an exact-rule row that ran counts in the peak, not as one of the wanted solves)
        got = sum(1 for r in ok if r["spec"]["solver"] == "hjbplan-harmonic"
                  or r["spec"].get("control", "paper") == "paper")
        per_cell = max((r.get("solve_peak_mb", r["peak_mb"]) * 2**20 / r["cells"] for r in ok),
                       default=float("nan"))
        txt = (f"ran: {names}; worst peak {worst:.0f} MB ({per_cell:.0f} B per cell)"
               + (f"; failed: {failed}" if failed else "")
               + f"; {wanted - got} of the {wanted} solves (harmonic + paper rule at each σ) "
               "without a result (see the skipped list)")
        if ok and worst > 8192:
            v = f"**missed** (peak {worst / 1024:.1f} GB)"
        elif got >= wanted:
            v = "**met**"
        else:
            v = "**not shown**: met for the solves that ran, the others have no result"
        rows.append(["4096² solve at any σ fits in 8 GB (maze)", txt, v])
    else:
        rows.append(["4096² solve at any σ fits in 8 GB", "—", "not measured (4096² not run)"])
    return rows


# ============================================================================== main
def _parse(argv):
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bench",
        description="Benchmark hjbplan against pyamg, SciPy's direct solver, scikit-fmm and its "
        "own value iteration; writes a Markdown report (docs/benchmarks.md).")
    p.add_argument("--sizes", type=str, default=None,
                   help="comma-separated side lengths (default 256,512,1024,2048,4096)")
    p.add_argument("--quick", action="store_true",
                   help="sizes 256,512 only, 1 repetition, VI cap 200 sweeps (a few minutes)")
    p.add_argument("--families", type=str, default=",".join(FAMILIES),
                   help=f"comma-separated map families ({', '.join(FAMILIES)})")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks.md"),
                   help="Markdown report to write (default docs/benchmarks.md)")
    p.add_argument("--json", type=Path, default=None, help="also write the raw results as JSON")
    p.add_argument("--reps", type=int, default=3, help="timed repetitions per case (median)")
    p.add_argument("--rep-limit", type=float, default=10.0,
                   help="one repetition only when a run takes longer than this (s)")
    p.add_argument("--vi-cap", type=int, default=400, help="sweep budget of value iteration")
    p.add_argument("--vi-size", type=int, default=256, help="map size of the value iteration")
    p.add_argument("--direct-max", type=int, default=1024, help="largest n for spsolve")
    p.add_argument("--pyamg-max", type=int, default=2048, help="largest n for pyamg")
    p.add_argument("--all-families-max", type=int, default=1024,
                   help="above this n only the maze is run")
    p.add_argument("--exact-max", type=int, default=1024,
                   help="above this n the exact rule runs at σ = 0.5 only")
    p.add_argument("--case-timeout", type=float, default=300.0, help="per-case limit (s)")
    p.add_argument("--budget", type=float, default=1500.0,
                   help="total time budget (s); cases beyond it are skipped and listed")
    p.add_argument("--inline", action="store_true",
                   help="run cases in this process (no subprocess, no memory isolation; for "
                   "smoke tests)")
    p.add_argument("--no-warmup", action="store_true", help="skip the warm-up solve (tests)")
    p.add_argument("--render", type=Path, default=None, metavar="JSON",
                   help="only re-write the report from a results JSON of an earlier run")
    p.add_argument("--merge", type=Path, default=None, metavar="JSON",
                   help="start from the results JSON of an earlier run: its cases are kept, not "
                   "rerun, and the report shows both")
    p.add_argument("--before", type=Path, default=None, metavar="JSON",
                   help="results JSON of an earlier run (an older commit): the report adds a "
                   "before/after table of the cases both runs have")
    p.add_argument("--case", type=str, default=None, help=argparse.SUPPRESS)
    p.add_argument("--cache", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--outdir", type=Path, default=None, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def _sizes(args) -> list[int]:
    if args.sizes:
        try:
            sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
        except ValueError:
            raise SystemExit(f"--sizes must be comma-separated integers; got {args.sizes!r}") from None
        if not sizes or min(sizes) < 8:
            raise SystemExit("--sizes must list side lengths of at least 8 cells")
        return sizes
    return list(QUICK_SIZES if args.quick else DEFAULT_SIZES)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (see ``--help``); returns the exit status (0 on success)."""
    args = _parse(argv)
    if args.case is not None:  # child process: one case, JSON on stdout
        spec = json.loads(args.case)
        try:
            res = run_case(spec, args.cache, args.outdir, warm=not args.no_warmup)
        except MemoryError:
            print("MemoryError: out of memory", file=sys.stderr)
            return 3
        except Exception as e:  # noqa: BLE001 - reported to the parent as the case's error
            traceback.print_exc(limit=2, file=sys.stderr)
            print(f"{type(e).__name__}: {e}".replace("\n", " "), file=sys.stderr)
            return 2
        print(json.dumps(res))
        return 0

    before = None
    if args.before is not None:
        before = _load_results(args.before)
        if before is None:
            return 2
    if args.render is not None:
        loaded = _load_results(args.render)
        if loaded is None:
            return 2
        meta, results = loaded
        meta["skipped"] = [tuple(x) for x in meta.get("skipped", [])]
        if before is not None:
            meta["before"] = _before_rows(before)
        write_report(results, meta, args.out)
        print(f"report written to {args.out} from {args.render}")
        return 0
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    bad = [f for f in families if f not in FAMILIES]
    if bad:
        print(f"benchmarks.bench: unknown map family {bad[0]!r}; choose from {', '.join(FAMILIES)}",
              file=sys.stderr)
        return 2
    sizes = _sizes(args)
    if args.quick:
        args.reps = min(args.reps, 1)
        args.vi_cap = min(args.vi_cap, 200)
    plan = make_plan(families, sizes, reps=args.reps, vi_cap=args.vi_cap, vi_size=args.vi_size,
                     direct_max=args.direct_max, pyamg_max=args.pyamg_max,
                     all_families_max=args.all_families_max, exact_max=args.exact_max)
    for c in plan.cases:
        c["rep_limit_s"] = args.rep_limit
    previous: list[dict] = []
    prev_meta: dict = {}
    if args.merge is not None:
        loaded = _load_results(args.merge)
        if loaded is None:
            return 2
        prev_meta, previous = loaded
        done = {(_key(r["spec"]), r["spec"]["n"]) for r in previous}
        plan.cases = [c for c in plan.cases if (_key(c), c["n"]) not in done]
        for j, c in enumerate(plan.cases):
            c["id"] = f"m{j:04d}"
    t_start = time.perf_counter()
    deadline = t_start + args.budget
    results: list[dict] = []
    skipped: list[tuple[dict, str]] = []
    dead: dict[tuple, str] = {}
    seen_t: dict[tuple, tuple[int, float]] = {}
    load0 = os.getloadavg()
    git0 = _git_state()
    tmp = tempfile.TemporaryDirectory(prefix="hjbplan-bench-")
    cache = Path(tmp.name) / "maps"
    outdir = Path(tmp.name) / "values"
    cache.mkdir()
    outdir.mkdir()
    last_map = None
    try:
        for i, spec in enumerate(plan.cases):
            key = _key(spec)
            if key in dead:
                skipped.append((spec, dead[key]))
                continue
            if key in seen_t:
                n0, t0 = seen_t[key]
                pred = t0 * (spec["n"] / n0) ** 2.2  # cells^1.1 from the last size measured
                if pred > args.case_timeout:
                    skipped.append((spec, f"predicted {pred:.0f} s from {t0:.1f} s at {n0}² "
                                          f"(× cells^1.1) exceeds the per-case limit of "
                                          f"{args.case_timeout:.0f} s"))
                    continue
            left = deadline - time.perf_counter()
            if left < 5:
                skipped.append((spec, f"total time budget of {args.budget:.0f} s used up"))
                continue
            mp = (spec["family"], spec["n"])
            if last_map is not None and mp != last_map:
                _compare([r for r in results if (r["spec"]["family"], r["spec"]["n"]) == last_map],
                         args.inline)
            last_map = mp
            print(f"[{i + 1}/{len(plan.cases)} {time.perf_counter() - t_start:6.0f} s] "
                  f"{_desc(spec)} ...", end=" ", flush=True)
            if args.inline:
                try:
                    r = run_case(spec, None, None, warm=not args.no_warmup)
                except Exception as e:  # noqa: BLE001 - recorded as the case's failure
                    r = {"spec": spec, "error": f"{type(e).__name__}: {e}"[:300]}
            else:
                r = _run_child(spec, cache, outdir, min(args.case_timeout, left))
            if "error" in r:
                print("FAILED:", r["error"][:120], flush=True)
                dead[key] = f"skipped after the failure at {spec['n']}²"
            else:
                print(f"{r['time']:.3f} s" + (f" (VI est. {_vi_est(r)})" if spec["solver"] == "vi"
                                               else ""), flush=True)
                seen_t[key] = (spec["n"], r["time"])
                if r["time"] > args.case_timeout / 2:
                    dead[key] = (f"the {spec['n']}² run took {r['time']:.0f} s, over half the "
                                 f"per-case limit ({args.case_timeout:.0f} s)")
            results.append(r)
        if last_map is not None:
            _compare([r for r in results if (r["spec"]["family"], r["spec"]["n"]) == last_map],
                     args.inline)
    finally:
        tmp.cleanup()
    for r in results:
        if r["spec"]["solver"] == "vi" and "error" not in r:
            _vi_est(r)
    cmd = "python -m benchmarks.bench " + " ".join(argv if argv is not None else sys.argv[1:])
    if previous:
        ran = {(_key(r["spec"]), r["spec"]["n"]) for r in results}
        old_skips = [tuple(x) for x in prev_meta.get("skipped", [])
                     if (_key(x[0]), x[0]["n"]) not in ran]
        skipped = old_skips + skipped
        results = previous + results
        cmd = f"{prev_meta.get('command', '?')}` ({prev_meta.get('date', '?')}), then `{cmd}"
        families = list(dict.fromkeys(list(prev_meta.get("families", [])) + families))
    meta = dict(before=_before_rows(before) if before is not None else None,
                machine=_machine(), date=_dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
                command=cmd.strip(),
                wall_s=time.perf_counter() - t_start + float(prev_meta.get("wall_s", 0.0)),
                families=families, maze_source=_paper_maze()[1], vi_cap=args.vi_cap,
                rep_limit_s=args.rep_limit, skipped=skipped, paired_max=PAIRED_MAX,
                load=(load0, os.getloadavg()), git=(git0, _git_state()))
    write_report(results, meta, args.out)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        clean = [{k: v for k, v in r.items() if k not in ("residuals", "stamps")} for r in results]
        args.json.write_text(json.dumps(dict(meta=meta, results=clean), indent=1, default=str))
    print(f"report written to {args.out} ({time.perf_counter() - t_start:.0f} s)")
    return 0


def _vi_est(r: dict) -> str:
    """Extrapolate a capped value iteration to the tolerance (stored in the result)."""
    if "vi_time_est" not in r:
        res = r.get("residuals", [])
        st = r.get("stamps", [])
        tol = r["spec"].get("tol", HJB_TOL)
        rho, sweeps = extrapolate_sweeps(res, tol)
        if len(st) >= 4:
            k = np.arange(1, len(st) + 1)
            half = slice(len(st) // 2, None)
            per = float(np.polyfit(k[half], np.asarray(st)[half], 1)[0])
        else:
            per = r["time"] / max(1, r["iterations"])
        t_run = float(st[-1]) if st else r["time"]
        r["vi_rho"], r["vi_sweeps_est"], r["vi_per_sweep"] = rho, sweeps, per
        r["vi_time_est"] = t_run + max(0.0, sweeps - len(res)) * per if math.isfinite(
            sweeps) else float("inf")
    return f"{r['vi_sweeps_est']:.3g} sweeps, {r['vi_time_est']:.3g} s"


if __name__ == "__main__":
    raise SystemExit(main())

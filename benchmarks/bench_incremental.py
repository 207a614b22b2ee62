"""Warm vs cold re-solve after a local map change (the paper's incrementality).

A 1024 × 1024 map with random wall segments and one goal is solved once; then a 12 × 12 block
of obstacle is added in the middle. We time (a) the planner's warm re-solve
(:class:`hjbplan.problems.incremental.IncrementalPlanner`, started from the previous value) and (b) a
cold solve of the changed map, for the harmonic planner and σ ∈ {0.5, 50} (γ = 0.95), and print
the ratio warm / cold and the largest difference of the two values. With ``--repeat k`` the edit
is undone and redone k times; each repetition times its warm and cold solve back to back, and
the ratio reported is the median of the k ratios (the times: the medians).

The planner's warm path (``docs/incremental.md``): the harmonic planner re-solves on a kept
solver state (one multigrid hierarchy updated in place, no stencil built); at σ² < δ the
optimal-control planner first solves a window around the edit; in the deviation form Φ is
re-solved on a kept state. ``warm_iters`` counts all of it (the window's policy evaluations
included). The cold solve is ``IncrementalPlanner.cold_solve`` on the same world: it builds its
stencil itself (the warm path no longer leaves one cached on the world).

Run: ``python benchmarks/bench_incremental.py [--size 1024] [--repeat 1]``. The first solve
also compiles the numba kernels and builds the planner's state; it is not timed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hjbplan.problems.incremental import IncrementalPlanner
from hjbplan.world import World


def make_map(n: int, seed: int = 0) -> World:
    rng = np.random.default_rng(seed)
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    L, t = max(4, n // 20), max(2, n // 128)
    for _ in range(max(4, n // 25)):
        y, x = rng.integers(0, n - L, 2)
        if rng.random() < 0.5:
            ob[y : y + L, x : x + t] = True
        else:
            ob[y : y + t, x : x + L] = True
    g = max(2, n // 50)
    go[n - g - 5 : n - 5, n - g - 5 : n - 5] = True
    ob[go] = False
    return World(ob, go)


def local_change(world: World) -> np.ndarray:
    n = world.shape[0]
    k = max(2, n // 85)
    m = np.zeros(world.shape, bool)
    m[n // 2 : n // 2 + k, n // 3 : n // 3 + k] = True
    return m & ~world.goal


def run(size: int, repeat: int) -> list[dict]:
    world = make_map(size)
    change = local_change(world)
    rows = []
    configs = [("harmonic", {}), ("sigma=0.5", dict(sigma=0.5, gamma=0.95)),
               ("sigma=50", dict(sigma=50.0, gamma=0.95))]
    for name, kw in configs:
        planner = "harmonic" if not kw else "hjb"
        row = {"case": name}
        try:
            p = IncrementalPlanner(world, planner=planner, **kw)
            p.solve()
            warm_t, cold_t = [], []
            for _ in range(repeat):
                p.add_obstacle(change)
                t0 = time.perf_counter()
                warm = p.solve()
                warm_t.append(time.perf_counter() - t0)
                warm_iters = p.history[-1].iterations
                t0 = time.perf_counter()
                cold = p.cold_solve()
                cold_t.append(time.perf_counter() - t0)
                p.remove_obstacle(change)
                p.solve()
            # each repetition's warm and cold solves run back to back: the ratio is the median
            # of the repetitions' ratios (as the paired σ rows of bench.py), robust to a load
            # change between repetitions; the times are the medians
            ratios = [w / c for w, c in zip(warm_t, cold_t, strict=True)]
            row.update(warm_s=float(np.median(warm_t)), cold_s=float(np.median(cold_t)),
                       ratio=float(np.median(ratios)), ratios=ratios, warm_times=warm_t,
                       cold_times=cold_t, warm_iters=warm_iters, cold_iters=cold.iterations,
                       max_diff=float(np.max(np.abs(warm.value - cold.value))))
        except Exception as e:  # report, don't hide: a solver failure is a result too
            row["error"] = f"{type(e).__name__}: {e}"
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    rows = run(args.size, args.repeat)
    print(f"map {args.size}x{args.size}, local change: one block added")
    for r in rows:
        if "error" in r:
            print(f"{r['case']:>10}: FAILED {r['error']}")
        else:
            print(f"{r['case']:>10}: warm {r['warm_s']:.3f} s ({r['warm_iters']} it)  cold "
                  f"{r['cold_s']:.3f} s ({r['cold_iters']} it)  ratio {r['ratio']:.3f}  "
                  f"max|warm-cold| {r['max_diff']:.2e}")
    return rows


if __name__ == "__main__":
    main()

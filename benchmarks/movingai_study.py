"""Moving AI study: success rate and length ratio of hjbplan's planners on grid benchmarks.

Runs ``hjbplan scen``'s library (:func:`hjbplan.experiments.scen.run_scen`) on

* the two shared Moving AI pairs (``../shared/movingai``: ``maze512-4-0`` with ≥ 1,000 problems
  spread over its 9,730, and ``arena`` with all 130),
* a generated 512² perfect maze with **1-cell corridors** (``mapgen.long_maze``), written as a
  Moving AI ``.map``/``.scen`` pair (100 goals × 10 starts, optimal octile lengths by Dijkstra
  with the benchmark's rules: diagonal √2, no corner cutting),

at σ = 0 (γ = 0.95 and 0.999), a mid σ and the harmonic planner, and writes ``docs/movingai.md``
and ``docs/img/movingai.png``. Not installed; run from the repository root::

    python -m benchmarks.movingai_study --shared ../shared/movingai --limit 1000

Each configuration's rows are kept in ``--work`` (default ``/tmp/hjbplan-movingai``) and resumed.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from hjbplan.experiments.scen import ScenOptions, read_rows, run_scen, summarise

ROOT = Path(__file__).resolve().parent.parent


def octile_graph(free: np.ndarray):
    """Sparse graph of the free cells: 4-neighbours cost 1, diagonals √2 where both orthogonal
    neighbours are free (no corner cutting), as the Moving AI optimal lengths."""
    from scipy.sparse import coo_matrix

    H, W = free.shape
    ids = -np.ones(free.shape, np.int64)
    ids[free] = np.arange(int(free.sum()))
    rows, cols, vals = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, c0 = np.mgrid[0:H - dr, max(0, -dc):W - max(0, dc)]
        r0, c0 = r0.ravel(), c0.ravel()
        r1, c1 = r0 + dr, c0 + dc
        ok = free[r0, c0] & free[r1, c1]
        if dr and dc:
            ok &= free[r1, c0] & free[r0, c1]
        rows.append(ids[r0[ok], c0[ok]])
        cols.append(ids[r1[ok], c1[ok]])
        vals.append(np.full(int(ok.sum()), np.sqrt(2.0) if (dr and dc) else 1.0))
    r, c, v = (np.concatenate(x) for x in (rows, cols, vals))
    n = int(free.sum())
    g = coo_matrix((np.r_[v, v], (np.r_[r, c], np.r_[c, r])), shape=(n, n)).tocsr()
    return g, ids


def make_corridor_maze(work: Path, n: int = 512, goals: int = 100, per_goal: int = 10, seed: int = 0):
    """Write ``maze{n}-1-0.map`` / ``.map.scen`` (1-cell corridors) into ``work``; the .scen path."""
    from scipy.sparse.csgraph import dijkstra

    from hjbplan.maps import MapData, write_movingai, write_scen
    from hjbplan.problems.mapgen import long_maze

    name = f"maze{n}-1-0.map"
    scen = work / (name + ".scen")
    if scen.exists():
        return scen
    ob = long_maze(n, corridor_width=1, seed=seed).obstacle.copy()
    m = MapData(ob)
    write_movingai(work / name, m)
    free = ~ob
    g, ids = octile_graph(free)
    rng = np.random.default_rng(seed)
    cells = np.argwhere(free)
    gsel = cells[rng.choice(len(cells), goals, replace=False)]
    dist = dijkstra(g, indices=ids[gsel[:, 0], gsel[:, 1]])
    pairs, lengths = [], []
    H = ob.shape[0]
    for k, (gr, gc) in enumerate(gsel):
        reach = np.flatnonzero(np.isfinite(dist[k]))
        for j in rng.choice(reach, per_goal, replace=False):
            sr, sc = cells[j]
            pairs.append(((int(sc), int(H - 1 - sr)), (int(gc), int(H - 1 - gr))))
            lengths.append(float(dist[k, j]))
    write_scen(scen, m, pairs, map_name=name, optimal_lengths=lengths)
    return scen


def run(scen: Path, tag: str, opt: ScenOptions, work: Path, limit: int | None):
    out = work / f"{tag}.csv"
    t0 = time.perf_counter()
    rows = run_scen(scen, out, opt, limit=limit, resume=out.exists())
    print(f"{tag}: {summarise(rows, 20.0).text()} [{time.perf_counter() - t0:.0f} s]", flush=True)
    return rows


def _fmt(x, f="{:.3f}"):
    return "–" if x != x else f.format(x)


def speed(scen: Path) -> list[str]:
    """Doc lines: following one ~3,000-cell path of maze512-4-0 with each engine (same call)."""
    from hjbplan.experiments.scen import load_scen
    from hjbplan.paths import descend
    from hjbplan.solvers.hjb import solve_hjb
    from hjbplan.world import World

    m, sc = load_scen(scen)
    s = next(s for s in sc if 2900 <= s.optimal_length <= 3100)
    goal = np.zeros(m.shape, bool)
    goal[m.shape[0] - 1 - s.goal_cell[1], s.goal_cell[0]] = True
    w = World(m.obstacle, goal)
    t0 = time.perf_counter()
    sol = solve_hjb(w, sigma=0.0, gamma=0.95)
    t_solve = time.perf_counter() - t0
    st = np.array([s.start])
    tr = descend(sol, st)  # compiles / loads the kernel, caches the transform
    best = []
    for _ in range(5):
        t0 = time.perf_counter()
        tr = descend(sol, st)
        best.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    ref = descend(sol, st, engine="numpy")
    t_np = time.perf_counter() - t0
    return [
        "## Path following speed",
        "",
        f"One problem of `maze512-4-0` (optimal {s.optimal_length:.1f} cells, γ = 0.95, σ = 0), in one",
        f"process: solve {t_solve:.3f} s; `descend` with the compiled kernel {1e3 * min(best):.1f} ms",
        f"(best of 5; {tr.labels[0]}, {tr.length[0]:.1f} cells), with the NumPy engine {t_np:.2f} s",
        f"({ref.labels[0]}, {ref.length[0]:.1f} cells): {t_np / min(best):.0f}× slower.",
        "",
    ]


def write_doc(results, doc: Path, img: Path, load: str, extra=(), j_text: str = "–"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [
        "# hjbplan on the Moving AI grid benchmark",
        "",
        "Written by `python -m benchmarks.movingai_study` (do not edit by hand). Each row is one",
        "`hjbplan scen` run: one solve per goal cell, the path followed from every start of that goal",
        "(`hjbplan.paths.descend`, compiled 2-D kernel). Length is measured from the start cell's centre",
        "to the goal cell's centre, in cells; *optimal* is the benchmark's 8-connected octile length",
        "(diagonal √2, no corner cutting), so an any-angle path can be a few per cent shorter (ratio",
        "< 1). Ratios are over problems with optimal length ≥ 20; times are medians per problem. The",
        "work done once per value function (the descended field of `descent_field` and the cell kinds:",
        "`hjbplan.paths.prepare_descent`) is counted in the solve time; the path time is the path alone.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, load average {load} while it ran "
        "(the machine was shared: times are indicative).",
        "",
        "| map | planner | problems | reached | length / optimal min | median | max | "
        "median path ms | path ms per 1,000 cells | median solve s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (mapname, label), rows in results.items():
        s = summarise(rows, 20.0)
        solve = float(np.median([r.solve_s for r in rows])) if rows else float("nan")
        per_k = [1e6 * r.path_s / r.length for r in rows if r.length]
        per_k = float(np.median(per_k)) if per_k else float("nan")
        lines.append(
            f"| {mapname} | {label} | {s.problems} | {s.reached} ({100 * s.success_rate:.1f} %) | "
            f"{_fmt(s.ratio_min)} | {_fmt(s.ratio_median)} | {_fmt(s.ratio_max)} | "
            f"{_fmt(s.path_median_s * 1e3, '{:.2f}')} | {_fmt(per_k, '{:.1f}')} | "
            f"{_fmt(solve, '{:.3f}')} |")
    lines += [
        "",
        *extra,
        "A stochastic planner (σ > 0) may take a longer, safer route away from walls: its ratios",
        "are reported, not bounded. The harmonic planner's paths keep to the middle of open areas.",
        "At σ > 0 on `arena` the *value itself* has discrete local minima in the side rooms (free",
        "nodes below all four neighbours, where J ≥ 0: with this much noise, waiting there is worth",
        "more than setting out): descending J itself (`descend(..., field=\"monotone\")`, the paper's",
        f"controller) {j_text}. Wherever J has positive free nodes at σ > 0 the paths",
        "descend −log G instead, G = E[γ^τ; the goal is hit first] the discounted goal-hitting measure",
        "of the chain under the solved policy (one sparse solve per value function): by the discrete",
        "maximum principle it has no interior local maximum, so every path arrives. At σ = 0 it is",
        "−J (the travel time), for the harmonic planner the goals' harmonic measure h.",
        "",
        "![length ratio against optimal length](img/movingai.png)",
        "",
        "Reproduce: `python -m benchmarks.movingai_study --shared ../shared/movingai --limit 1000`",
        "(or the same runs by hand, e.g. `hjbplan scen maze512-4-0.map.scen --limit 1000 --gamma 0.999",
        "--out maze.csv --plot maze.png`, with `--workers N` for a local Dask cluster).",
        "",
    ]
    doc.write_text("\n".join(lines), encoding="utf-8")
    maps = sorted({k[0] for k in results})
    fig, axes = plt.subplots(1, len(maps), figsize=(4.2 * len(maps), 3.6), constrained_layout=True,
                             squeeze=False)
    for ax, mp in zip(axes[0], maps, strict=True):
        for k, ((mname, label), rows) in enumerate(results.items()):
            if mname != mp:
                continue
            pts = [(r.optimal_length, r.length / r.optimal_length) for r in rows
                   if r.length is not None and r.optimal_length > 0]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.scatter(x, y, s=4, alpha=0.5, label=label, color=f"C{k % 10}")
        ax.axhline(1.0, color="0.5", lw=0.8)
        ax.set_title(mp)
        ax.set_xlabel("optimal length (cells)")
        ax.set_ylabel("length / optimal")
        ax.legend(fontsize=7, markerscale=3)
    img.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(img, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--shared", default=str(ROOT.parent.parent / "shared" / "movingai"))
    ap.add_argument("--work", default="/tmp/hjbplan-movingai")
    ap.add_argument("--limit", type=int, default=1000, help="problems of maze512-4-0 per run")
    ap.add_argument("--doc", default=str(ROOT / "docs" / "movingai.md"))
    ap.add_argument("--img", default=str(ROOT / "docs" / "img" / "movingai.png"))
    ap.add_argument("--only", default="", help="comma list of run tags (default all)")
    a = ap.parse_args(argv)
    shared, work = Path(a.shared), Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    corridor = make_corridor_maze(work)
    plan = [
        ("maze512-4-0", "σ = 0, γ = 0.95", shared / "maze512-4-0.map.scen", ScenOptions(gamma=0.95), a.limit),
        ("maze512-4-0", "σ = 0, γ = 0.999", shared / "maze512-4-0.map.scen", ScenOptions(gamma=0.999),
         a.limit),
        ("maze512-1-0", "σ = 0, γ = 0.95", corridor, ScenOptions(gamma=0.95), None),
        ("maze512-1-0", "σ = 0, γ = 0.999", corridor, ScenOptions(gamma=0.999), None),
        ("arena", "σ = 0, γ = 0.95", shared / "arena.map.scen", ScenOptions(), None),
        ("arena", "σ = 0.5, γ = 0.95", shared / "arena.map.scen", ScenOptions(sigma=0.5), None),
        ("arena", "σ = 5, γ = 0.95", shared / "arena.map.scen", ScenOptions(sigma=5.0), None),
        ("arena", "σ = 5, γ = 0.999", shared / "arena.map.scen", ScenOptions(sigma=5.0, gamma=0.999),
         None),
        ("arena", "harmonic", shared / "arena.map.scen", ScenOptions(planner="harmonic"), None),
    ]
    # the same σ = 5 problems descending J itself (the paper's controller): quoted in the text
    compare = [(g, shared / "arena.map.scen", ScenOptions(sigma=5.0, gamma=g, field="monotone"))
               for g in (0.95, 0.999)]
    only = {s for s in a.only.split(",") if s}
    results = {}
    for mapname, label, scen, opt, limit in plan:
        tag = f"{mapname}_{opt.planner}_s{opt.sigma:g}_g{opt.gamma:g}"
        if only and tag not in only:
            out = work / f"{tag}.csv"
            if out.exists():
                results[(mapname, label)] = read_rows(out)
            continue
        results[(mapname, label)] = run(scen, tag, opt, work, limit)
    j_parts = []
    for g, scen, opt in compare:
        tag = f"arena_hjb_s5_g{g:g}_monotone"
        out = work / f"{tag}.csv"
        rows = read_rows(out) if only and tag not in only and out.exists() else run(scen, tag, opt, work,
                                                                                   None)
        j_parts.append(f"{sum(r.outcome == 'goal' for r in rows)} of {len(rows)} reach the goal at "
                       f"σ = 5, γ = {g:g}")
    j_text = "; ".join(j_parts)
    extra = speed(shared / "maze512-4-0.map.scen") if (shared / "maze512-4-0.map.scen").exists() else []
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    write_doc(results, Path(a.doc), Path(a.img), load, extra, j_text)
    print(f"wrote {a.doc} and {a.img}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

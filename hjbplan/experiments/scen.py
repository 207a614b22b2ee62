"""Benchmark runs over Moving AI scenario files (the logic of ``hjbplan scen``).

A scenario file (``.scen``) lists start/goal pairs on one ``.map`` with their optimal octile
length. :func:`run_scen` selects problems (:func:`select`), solves **once per goal cell** (the
problems that share a goal share the solve), follows the path from every start of that goal
(:func:`~hjbplan.paths.descend`), and appends one CSV row per problem as soon as its goal's group
finishes (flushed and fsync'ed: a killed run loses no finished row; ``resume=True`` skips the
rows already in the file). Groups run in-process, on a local Dask cluster (``workers=N``) or on an
existing ``dask.distributed`` scheduler (``scheduler=ADDRESS``); the rows are the same, in any
order.

CSV columns (:data:`HEADER`): ``index`` (0-based line of the problem in the .scen), ``bucket``,
``map`` (as written in the .scen), start/goal cells as in the .scen (x = column, y = row from
the top), ``optimal_length`` (cells), ``length`` (cells, from the start cell's centre to the goal
cell's centre; empty without a path), ``outcome`` (``goal``, ``obstacle``, ``stalled``, ``flat``,
``max_length``, ``unreachable``), ``solve_s`` (the goal's solve, shared by its problems, including
the work done once per value function for its paths: :func:`~hjbplan.paths.prepare_descent`,
the descended field and the cell kinds) and ``path_s`` (following this problem's path alone),
seconds.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "HEADER", "OUTCOMES", "ScenOptions", "ScenRow", "ScenSummary", "select", "load_scen",
    "group_by_goal", "solve_group", "read_rows", "run_scen", "summarise", "plot_rows",
]

HEADER = ("index,bucket,map,start_x,start_y,goal_x,goal_y,optimal_length,length,outcome,"
          "solve_s,path_s")
OUTCOMES = ("goal", "obstacle", "stalled", "flat", "max_length", "unreachable")


@dataclass(frozen=True)
class ScenOptions:
    """Planner settings of a run (``planner`` "hjb" or "harmonic"; σ ≥ 0, γ in (0, 1); ``field``
    the field the paths descend, as :func:`~hjbplan.paths.descend`'s option: "auto", the
    library's rule and ``hjbplan scen``'s, or "monotone" / "value" for studies)."""

    planner: str = "hjb"
    sigma: float = 0.0
    gamma: float = 0.95
    control: str = "paper"
    field: str = "auto"

    def __post_init__(self):
        if self.planner not in ("hjb", "harmonic"):
            raise ValueError(f"planner must be 'hjb' or 'harmonic'; got {self.planner!r:.80}")
        if self.control not in ("paper", "exact"):
            raise ValueError(f"control must be 'paper' or 'exact'; got {self.control!r:.80}")
        if not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise ValueError(f"sigma must be a finite number >= 0; got {self.sigma!r:.80}")
        if not (0.0 < self.gamma < 1.0):
            raise ValueError(f"gamma must be in (0, 1); got {self.gamma!r:.80}")
        if self.field not in ("auto", "monotone", "value"):
            raise ValueError(f"field must be 'auto', 'monotone' or 'value'; got {self.field!r:.80}")


@dataclass(frozen=True)
class ScenRow:
    """One CSV row (see the module docs)."""

    index: int
    bucket: int
    map: str
    start_x: int
    start_y: int
    goal_x: int
    goal_y: int
    optimal_length: float
    length: float | None
    outcome: str
    solve_s: float
    path_s: float

    def line(self) -> str:
        """The row as one CSV line (no newline)."""
        buf = io.StringIO()
        length = "" if self.length is None else repr(float(self.length))
        csv.writer(buf, lineterminator="").writerow([
            self.index, self.bucket, self.map, self.start_x, self.start_y, self.goal_x, self.goal_y,
            repr(float(self.optimal_length)), length, self.outcome, f"{self.solve_s:.6f}",
            f"{self.path_s:.6f}"])
        return buf.getvalue()


def select(m: int, limit: int | None) -> list[int]:
    """Indices of ``limit`` problems spread evenly over ``m``: ``floor(i·m/limit)``, i < limit.

    >>> select(10, 4)
    [0, 2, 5, 7]
    """
    if limit is None or limit >= m:
        return list(range(m))
    if limit < 1:
        raise ValueError(f"limit must be a positive number of problems; got {limit!r:.80}")
    return [i * m // limit for i in range(limit)]


def load_scen(scen: str | os.PathLike[str], map_path: str | os.PathLike[str] | None = None):
    """(MapData, scenarios) of a ``.scen`` and its map (the base name of its map column next to
    the .scen, or ``map_path``)."""
    from ..maps.movingai import read_movingai, read_scen, scen_map_path

    scen = Path(os.fspath(scen))
    path = Path(os.fspath(map_path)) if map_path is not None else scen_map_path(scen)
    m = read_movingai(path)
    return m, read_scen(scen, m)


def group_by_goal(scens: Sequence, indices: Iterable[int]) -> dict[tuple[int, int], list[int]]:
    """Problem indices per goal cell, in order of first appearance."""
    groups: dict[tuple[int, int], list[int]] = {}
    for i in indices:
        groups.setdefault(tuple(scens[i].goal_cell), []).append(i)
    return groups


def _problem(s, i: int) -> tuple:
    return (i, s.bucket, s.map_name, s.start_cell, s.goal_cell, s.optimal_length)


def solve_group(obstacle: NDArray[np.bool_], goal_cell: tuple[int, int], problems: Sequence[tuple],
                options: ScenOptions) -> list[ScenRow]:
    """Solve once for ``goal_cell`` and follow the path of every problem of the group.

    Parameters
    ----------
    obstacle : ndarray of bool, shape ``(H, W)``
        The map, row 0 at the **bottom** (as :class:`~hjbplan.maps.MapData` stores it).
    goal_cell : (x, y)
        Moving AI cell of the goal (y from the top).
    problems : sequence of (index, bucket, map, start cell, goal cell, optimal length)
    options : ScenOptions

    Returns
    -------
    list of ScenRow
        One row per problem, in the order given. Runs on a Dask worker as well as in-process.
    """

    from ..paths import descend, prepare_descent
    from ..solvers.harmonic import solve_harmonic
    from ..solvers.hjb import solve_hjb
    from ..world import World

    H, W = obstacle.shape

    def node(cell):  # Moving AI (x, y from the top) -> (row from the bottom, col)
        return (H - 1 - int(cell[1]), int(cell[0]))

    goal = np.zeros_like(obstacle)
    gi = node(goal_cell)
    goal[gi] = True
    world = World(obstacle, goal)
    t0 = time.perf_counter()
    if options.planner == "harmonic":
        sol = solve_harmonic(world)
    else:
        sol = solve_hjb(world, sigma=options.sigma, gamma=options.gamma, control=options.control)
    prepare_descent(sol)  # once per value function: counted in solve_s, not in each path_s
    solve_s = time.perf_counter() - t0
    rows = []
    for index, bucket, name, sc, gc, opt in problems:
        si = node(sc)
        length, outcome, path_s = None, "unreachable", 0.0
        if world.goal_reachable[si]:
            t1 = time.perf_counter()
            tr = descend(sol, world.to_world(np.array([si], float)), field=options.field)
            path_s = time.perf_counter() - t1
            outcome = tr.outcome[0].value
            if tr.reached[0]:  # to the goal cell's centre: the descent stops on its face
                tail = float(np.linalg.norm(tr.points[0][-1] - world.to_world(np.array(gi, float))))
                length = float(tr.length[0]) / world.spacing + tail / world.spacing
        rows.append(ScenRow(index, bucket, name, int(sc[0]), int(sc[1]), int(gc[0]), int(gc[1]),
                            float(opt), length, outcome, solve_s, path_s))
    return rows


def read_rows(path: str | os.PathLike[str]) -> list[ScenRow]:
    """Rows of a results CSV (header checked); a last line cut short by a kill is ignored."""
    path = Path(os.fspath(path))
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    if not lines or lines[0].strip() != HEADER:
        raise ValueError(f"{str(path)!r:.80} is not a scen results file: its first line must be "
                         f"{HEADER!r}")
    complete = lines[1:-1] if not text.endswith("\n") else lines[1:]
    rows = []
    for k, rec in enumerate(csv.reader(ln for ln in complete if ln.strip())):
        if len(rec) != 12 or rec[9] not in OUTCOMES:
            raise ValueError(f"{str(path)!r:.80} line {k + 2}: not a results row: {repr(rec)[:80]}")
        rows.append(ScenRow(int(rec[0]), int(rec[1]), rec[2], int(rec[3]), int(rec[4]), int(rec[5]),
                            int(rec[6]), float(rec[7]), float(rec[8]) if rec[8] else None, rec[9],
                            float(rec[10]), float(rec[11])))
    return rows


class _Appender:
    """The results file, opened once in append mode; one flushed and fsync'ed line per row."""

    def __init__(self, path: Path, resume: bool):
        exists = path.exists() and path.stat().st_size > 0
        if exists and resume:
            data = path.read_bytes()
            if not data.endswith(b"\n"):  # a row cut short by a kill: drop it, it is re-run
                with open(path, "r+b") as f:
                    f.truncate(data.rfind(b"\n") + 1)
        self.f = open(path, "a", encoding="utf-8", newline="")  # noqa: SIM115 - closed in close()
        if not (exists and resume):
            self._write(HEADER)

    def _write(self, line: str) -> None:
        self.f.write(line + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())

    def add(self, rows: Iterable[ScenRow]) -> None:
        for r in rows:
            self._write(r.line())

    def close(self) -> None:
        self.f.close()


def check_output(path: str | os.PathLike[str], resume: bool) -> Path:
    """Validate the results path before any solve (ValueError says what is wrong)."""
    p = Path(os.fspath(path))
    if p.is_dir():
        raise ValueError(f"--out {str(p)!r:.80} is a folder; name a .csv file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"the folder of --out {str(p)!r:.80} does not exist; create it first")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ValueError(f"--out {str(p)!r:.80} is not writable")
    if p.exists() and p.stat().st_size > 0:
        if not resume:
            raise ValueError(f"--out {str(p)!r:.80} exists; pass --resume to continue it, or "
                             "remove it")
        read_rows(p)  # refuses a file that is not a results file before anything is appended
    return p


def run_scen(
    scen: str | os.PathLike[str],
    out: str | os.PathLike[str],
    options: ScenOptions = ScenOptions(),
    *,
    map_path: str | os.PathLike[str] | None = None,
    limit: int | None = None,
    resume: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[ScenRow]:
    """Run the selected problems of a ``.scen``, appending rows to ``out``; all rows returned.

    Parameters
    ----------
    scen : path of the ``.scen``
    out : path of the results CSV (validated before any solve; refused if it exists unless
        ``resume``)
    options : ScenOptions
    map_path : optional ``.map`` (default: the base name of the map column next to the .scen)
    limit : optional number of problems spread evenly over the file (:func:`select`)
    resume : skip the problems already in ``out`` and append the others
    workers, scheduler : a local Dask cluster of ``workers`` processes, or an existing
        scheduler's address; neither: in-process. Needs ``pip install "hjbplan[distributed]"``.
    progress : optional ``progress(done, total)`` after each group

    Returns
    -------
    list of ScenRow
        The rows of the whole selection (those from an earlier run first when resuming).
    """
    out_path = check_output(out, resume)
    m, scens = load_scen(scen, map_path)
    chosen = select(len(scens), limit)
    done = read_rows(out_path) if resume and out_path.exists() and out_path.stat().st_size else []
    have = {r.index for r in done}
    todo = [i for i in chosen if i not in have]
    groups = group_by_goal(scens, todo)
    jobs = [(g, [_problem(scens[i], i) for i in idx]) for g, idx in groups.items()]
    rows = [r for r in done if r.index in set(chosen)]
    sink = None  # opened with the first finished group: a run that fails earlier writes nothing
    try:
        total = len(jobs)
        for k, group_rows in enumerate(_execute(m.obstacle, jobs, options, workers, scheduler)):
            if sink is None:
                sink = _Appender(out_path, resume)
            sink.add(group_rows)
            rows.extend(group_rows)
            if progress is not None:
                progress(k + 1, total)
        if sink is None:
            sink = _Appender(out_path, resume)
    finally:
        if sink is not None:
            sink.close()
    return rows


def _execute(obstacle, jobs, options, workers, scheduler):
    """Rows of each group as it finishes: in-process, or on Dask."""
    if workers is None and scheduler is None:
        for g, probs in jobs:
            yield solve_group(obstacle, g, probs, options)
        return
    if workers is not None and scheduler is not None:
        raise ValueError("give --workers N or --scheduler ADDRESS, not both")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1; got {workers!r:.80}")
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ImportError("Dask scale-out needs the 'distributed' extra: "
                          "pip install 'hjbplan[distributed]'") from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        ob = client.scatter(obstacle, broadcast=True)
        futures = [client.submit(solve_group, ob, g, probs, options, pure=False) for g, probs in jobs]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


@dataclass(frozen=True)
class ScenSummary:
    """Success rate, length / optimal ratio (min / median / max over rows with a path and an
    optimal length ≥ ``min_optimal``), time per problem (distinct solves + paths, over rows)."""

    problems: int
    reached: int
    ratio_min: float
    ratio_median: float
    ratio_max: float
    time_per_problem: float
    path_median_s: float
    outcomes: dict

    @property
    def success_rate(self) -> float:
        return self.reached / self.problems if self.problems else math.nan

    def text(self) -> str:
        return (f"{self.problems} problems: {self.reached} reached the goal "
                f"({100 * self.success_rate:.1f} %); length / optimal min {self.ratio_min:.4f}, "
                f"median {self.ratio_median:.4f}, max {self.ratio_max:.4f}; "
                f"{self.time_per_problem * 1e3:.1f} ms per problem (median path "
                f"{self.path_median_s * 1e3:.2f} ms); outcomes "
                + ", ".join(f"{k} {v}" for k, v in self.outcomes.items() if v))


def summarise(rows: Sequence[ScenRow], min_optimal: float = 0.0) -> ScenSummary:
    """The summary printed by ``hjbplan scen`` (ratios over rows with optimal ≥ ``min_optimal``)."""
    n = len(rows)
    reached = sum(r.outcome == "goal" for r in rows)
    ratios = np.array([r.length / r.optimal_length for r in rows if r.length is not None
                       and r.optimal_length > 0 and r.optimal_length >= min_optimal])
    solves = {}
    for r in rows:
        solves[(r.goal_x, r.goal_y)] = r.solve_s
    total = sum(solves.values()) + sum(r.path_s for r in rows)
    paths = [r.path_s for r in rows if r.outcome != "unreachable"]
    q = (lambda f: float(f(ratios))) if ratios.size else (lambda f: math.nan)
    return ScenSummary(
        problems=n, reached=reached, ratio_min=q(np.min), ratio_median=q(np.median),
        ratio_max=q(np.max), time_per_problem=total / n if n else math.nan,
        path_median_s=float(np.median(paths)) if paths else math.nan,
        outcomes={o: sum(r.outcome == o for r in rows) for o in OUTCOMES},
    )


def plot_rows(rows: Sequence[ScenRow], title: str = ""):
    """Figure of length / optimal against optimal length (reached problems; others marked at 0)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
    ok = [(r.optimal_length, r.length / r.optimal_length) for r in rows
          if r.length is not None and r.optimal_length > 0]
    bad = [r.optimal_length for r in rows if r.outcome != "goal"]
    if ok:
        x, y = zip(*ok, strict=True)
        ax.scatter(x, y, s=6, alpha=0.6, label=f"reached ({len(ok)})")
    if bad:
        ax.scatter(bad, [0.0] * len(bad), s=12, marker="x", color="C3",
                   label=f"not reached ({len(bad)})")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_xlabel("optimal length (cells, octile)")
    ax.set_ylabel("path length / optimal")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    return fig

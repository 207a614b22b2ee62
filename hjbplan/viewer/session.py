"""Solving off the UI thread: the newest request wins, a cache per parameter set, a σ ladder.

No Bokeh here (testable without a browser). One :class:`SolveQueue` per page: a single worker
thread takes the newest :meth:`SolveQueue.request` (older ones that did not start are dropped; a
running one is cancelled at its next iteration when its result is no longer wanted), keeps each
solution in a byte-bounded LRU cache, and when idle precomputes the σ ladder (:data:`SIGMA_LADDER`,
the slider's stops) nearest the current σ first, so that scrubbing the slider over solved stops
only descends the path and redraws.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["SIGMA_LADDER", "Params", "Entry", "Result", "SolveQueue", "flow_lines", "sigma_label"]

#: the σ slider's stops (a 1-2-5 log scale from 0.01 to 1000, with 0 and the harmonic limit ∞)
SIGMA_LADDER: tuple[float, ...] = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0,
                                   50.0, 100.0, 200.0, 500.0, 1000.0, math.inf)


def sigma_label(sigma: float) -> str:
    """``"0"``, ``"0.5"``, ``"∞"``: how the page writes σ."""
    return "∞" if math.isinf(sigma) else f"{sigma:g}"


@dataclass(frozen=True)
class Params:
    """One solve: ``planner`` ``"hjb"`` (the σ family; σ = ∞ is the harmonic limit) or
    ``"harmonic"``; σ ≥ 0 (may be ``inf``), γ ∈ (0, 1], control rule ``"paper"``/``"exact"``."""

    planner: str = "hjb"
    sigma: float = 0.0
    gamma: float = 0.95
    control: str = "paper"

    @property
    def key(self) -> tuple:
        """Cache key: every σ = ∞ / harmonic request shares one solution."""
        if self.planner == "harmonic" or math.isinf(self.sigma):
            return ("harmonic",)
        return ("hjb", float(self.sigma), float(self.gamma), self.control)

    def describe(self) -> str:
        if self.key == ("harmonic",):
            return "harmonic (σ = ∞)"
        return f"σ = {sigma_label(self.sigma)}, γ = {self.gamma:g}, {self.control}"


@dataclass
class Entry:
    """A cached solution with what the picture needs: the value image (float32, NaN off the free
    cells), its colour range, and the flow lines of −∇J (segments, metres)."""

    solution: object
    solve_time: float
    image: NDArray[np.float32]
    low: float
    high: float
    flow_x: NDArray[np.float32] | None = None      # None until traced
    flow_y: NDArray[np.float32] | None = None
    paths: dict = field(default_factory=dict)    # start -> (PlannedPath or None, error or None)

    @property
    def nbytes(self) -> int:
        s = self.solution
        return int(s.value.nbytes + s.policy.nbytes + self.image.nbytes)


@dataclass
class Result:
    """What a request produced: the entry (None on failure), the path (or None), an error message
    (or None), whether it came from the cache, and the request's sequence number."""

    params: Params
    start: tuple[float, float] | None
    entry: Entry | None
    path: object | None
    error: str | None
    cached: bool
    seq: int
    generation: int
    flow_only: bool = False     # a second delivery: the flow lines traced after the picture


class _Superseded(Exception):
    """Raised inside a solver's callback to abandon a solve nobody wants any more."""


def flow_lines(solution, density: float = 1.2) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Streamlines of the solution's policy (−∇J directions) as one x and one y array in metres,
    segments separated by NaN (one Bokeh ``line``, sent as binary); traced by matplotlib's
    ``streamplot`` on an off-screen figure."""
    from matplotlib.figure import Figure

    w = solution.world
    y = w.origin[1] + np.arange(w.shape[0]) * w.spacing
    x = w.origin[0] + np.arange(w.shape[1]) * w.spacing
    ux = np.where(w.free, solution.policy[..., 1], 0.0)
    uy = np.where(w.free, solution.policy[..., 0], 0.0)
    ax = Figure().add_subplot()
    sp = ax.streamplot(x, y, ux, uy, density=density)
    parts = []
    for seg in sp.lines.get_segments():
        parts += [seg, np.full((1, 2), np.nan)]
    xy = np.concatenate(parts).astype(np.float32) if parts else np.zeros((0, 2), np.float32)
    return xy[:, 0].copy(), xy[:, 1].copy()


def solve(world, params: Params, callback=None):
    """Solve with the defaults of ``hjbplan plan`` (policy iteration, tol 1e-10; harmonic 1e-12)."""
    from ..solvers.harmonic import solve_harmonic
    from ..solvers.hjb import solve_hjb

    if params.key == ("harmonic",):
        return solve_harmonic(world, tol=1e-12, callback=callback)
    return solve_hjb(world, sigma=params.sigma, gamma=params.gamma, control=params.control,
                     iteration="policy", tol=1e-10, callback=callback)


def error_message(e: Exception) -> str:
    """The message ``hjbplan plan`` gives for a failed solve (without its command-line advice)."""
    from ..result import ConvergenceError

    if isinstance(e, ConvergenceError):
        return f"{e} Try another σ or γ, or a smaller map."
    if isinstance(e, MemoryError):
        return f"map too large: {e}"
    return str(e)


class SolveQueue:
    """A worker thread that solves the newest request, caches solutions and fills the σ ladder.

    Parameters
    ----------
    world : World or None
        The map (None: nothing to solve until :meth:`set_world`).
    on_result : callable
        ``on_result(Result)``, called **from the worker thread** for every request that finished
        (or failed) while still the newest; the caller hands it to its UI thread.
    on_busy : callable, optional
        ``on_busy(description or None)``: a solve of a request started (or everything is done).
    ladder : sequence of float
        σ values to precompute when idle (for the current γ and control rule).
    flow : bool
        Also trace the flow lines of each solution (about 0.3 s on 256²).
    cache_bytes : int
        Budget of the solution cache; the ladder stops filling it at the budget.
    """

    def __init__(self, world, on_result: Callable[[Result], None], *,
                 on_busy: Callable[[str | None], None] | None = None,
                 ladder=SIGMA_LADDER, flow: bool = True, cache_bytes: int = 512 * 2**20,
                 precompute: bool = True):
        self.world = world
        self.on_result = on_result
        self.on_busy = on_busy or (lambda _d: None)
        self.ladder = tuple(ladder)
        self.flow = flow
        self.cache_bytes = int(cache_bytes)
        self.precompute = precompute
        self.generation = 0
        self._cache: OrderedDict = OrderedDict()
        self._cv = threading.Condition()
        self._wanted: tuple | None = None   # (seq, params, start)
        self._base = Params()
        self._seq = 0
        self._closed = False
        self.solves: list[tuple] = []       # keys solved to completion, in order (for tests)
        self._thread = threading.Thread(target=self._run, name="hjbplan-viewer-solver", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ the UI thread's side
    def request(self, params: Params, start=None) -> int:
        """Ask for ``params`` (and the path from ``start``); returns the request's number. Supersedes
        every earlier request."""
        with self._cv:
            self._seq += 1
            self._wanted = (self._seq, params, None if start is None else tuple(map(float, start)))
            self._base = params
            self._cv.notify_all()
            return self._seq

    def set_world(self, world) -> None:
        """A new map (or goals): empties the cache and drops pending work."""
        with self._cv:
            self.world = world
            self.generation += 1
            self._cache.clear()
            self._wanted = None
            self._cv.notify_all()

    def cached(self, params: Params) -> bool:
        with self._cv:
            return params.key in self._cache

    def cached_keys(self) -> list[tuple]:
        with self._cv:
            return list(self._cache)

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout=5)

    def idle(self, timeout: float = 30.0) -> bool:
        """Wait until no request is pending and the ladder is done (tests, benchmark)."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            with self._cv:
                if self._wanted is None and self._next_ladder() is None and not self._busy:
                    return True
            time.sleep(0.01)
        return False

    # ------------------------------------------------------------------ the worker
    _busy = False

    def _next_ladder(self) -> Params | None:
        if not self.precompute or self.world is None or self._seq == 0:
            return None                      # the ladder grows around the σ asked for first
        if sum(e.nbytes for e in self._cache.values()) >= self.cache_bytes:
            return None
        b = self._base
        if b.planner == "harmonic":
            return None
        here = min(range(len(self.ladder)), key=lambda i: abs(_pos(self.ladder[i]) - _pos(b.sigma)))
        for i in sorted(range(len(self.ladder)), key=lambda i: (abs(i - here), i)):
            p = Params("hjb", self.ladder[i], b.gamma, b.control)
            if p.key not in self._cache:
                return p
        return None

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and self._wanted is None and self._next_ladder() is None:
                    self._busy = False
                    self._cv.wait()
                if self._closed:
                    return
                self._busy = True
                gen, world = self.generation, self.world
                if self._wanted is not None:
                    job, self._wanted = self._wanted, None
                    ladder = None
                else:
                    job, ladder = None, self._next_ladder()
            if job is not None:
                self._serve(job, gen, world)
            elif ladder is not None:
                try:
                    self._entry(ladder, gen, world, for_seq=None)
                except _Superseded:
                    pass
                except Exception:  # noqa: BLE001 - a failing stop is left out; a request reports it
                    with self._cv:
                        self.ladder = tuple(s for s in self.ladder if s != ladder.sigma)

    def _serve(self, job, gen, world) -> None:
        seq, params, start = job
        if world is None:
            return
        cached = self.cached(params)
        if not cached:
            self.on_busy(params.describe())
        try:
            entry = self._entry(params, gen, world, for_seq=seq)
            path, error = None, None
            if start is not None:
                if start not in entry.paths:
                    entry.paths[start] = self._path(entry.solution, start)
                path, error = entry.paths[start]
        except _Superseded:
            return
        except Exception as e:  # noqa: BLE001 - shown in the page, as the CLI would print it
            entry, path, error = None, None, error_message(e)
        if self._stale(gen):
            return
        self.on_result(Result(params, start, entry, path, error, cached, seq, gen))
        if entry is not None and self.flow and entry.flow_x is None:
            self._trace(entry)          # after the picture: the flow lines follow (~0.3 s on 256²)
            if not self._stale(gen):
                self.on_result(Result(params, start, entry, path, error, cached, seq, gen, True))
        self.on_busy(None)

    def _stale(self, gen: int) -> bool:
        with self._cv:
            return (self._wanted is not None) or gen != self.generation

    @staticmethod
    def _trace(entry: Entry) -> None:
        if entry.solution.world.ndim == 2:
            entry.flow_x, entry.flow_y = flow_lines(entry.solution)

    @staticmethod
    def _path(solution, start):
        from ..cli._common import CLIError, _check_start
        from ..paths.planned import plan_path

        try:
            idx = _check_start(solution.world, start)
        except CLIError as e:
            return None, str(e)
        if not solution.world.goal_reachable[idx]:
            return None, f"no path: the start {start} cannot reach any goal (it is walled off)"
        return plan_path(solution, start), None

    def _entry(self, params: Params, gen: int, world, for_seq: int | None) -> Entry:
        with self._cv:
            if params.key in self._cache:
                self._cache.move_to_end(params.key)
                return self._cache[params.key]

        def check(_info=None):
            with self._cv:
                if self._closed or gen != self.generation:
                    raise _Superseded
                w = self._wanted
                if w is not None and w[1].key != params.key and (for_seq is None or w[0] > for_seq):
                    raise _Superseded

        t0 = time.perf_counter()
        sol = solve(world, params, callback=check)
        dt = time.perf_counter() - t0
        check()
        img = np.where(world.free, sol.value, np.nan).astype(np.float32)
        v = sol.value[world.free]
        v = v[np.isfinite(v)]
        low, high = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
        if not high > low:
            high = low + 1e-12
        entry = Entry(sol, dt, img, low, high)
        if self.flow and for_seq is None:
            self._trace(entry)
        with self._cv:
            if gen != self.generation:
                raise _Superseded
            self._cache[params.key] = entry
            self.solves.append(params.key)
            while len(self._cache) > 1 and sum(e.nbytes for e in self._cache.values()) > self.cache_bytes:
                self._cache.popitem(last=False)
        return entry


def _pos(sigma: float) -> float:
    """Position on the log slider, for "nearest stop first"."""
    if sigma == 0:
        return -3.0
    if math.isinf(sigma):
        return 4.0
    return math.log10(sigma)

"""Trajectories by gradient descent on an interpolated value function.

From each start point the path follows ``-∇J/|∇J|`` at unit speed, where ``J`` is the n-linear
interpolant of the node values (boundary nodes hold their terminal cost C; beyond the array's
edge the interpolant reads ``edge_value``, by default the world's ``edge_cost``). This is the
paper's controller ``θ* = direction of −∇J`` (eq. 4) followed in continuous space.

Conventions (see :mod:`hjbplan.world`)
-------------------------------------
* Start points and path points are **world points** ``(x, y, ...)`` in metres.
* **Cells.** The cell of node ``i`` is the box of points whose nearest node is ``i``
  (``|index - i| <= 1/2`` per axis). A path *reaches goal k* when it enters a cell of goal
  component ``k`` (numbered by :meth:`World.goal_labels`: 1, 2, ... in raster order of each
  component's first cell); it *hits an obstacle* when it must enter an obstacle cell (or leave the
  array on a non-periodic axis). Periodic axes wrap; path points are kept on the map.

Integrator and step control
---------------------------
* Unit-speed **Heun (RK2)** by default (``integrator="rk4"`` and ``"euler"`` are available), fixed
  step ``step`` (default ``spacing/4``, at most ``spacing``), the step direction normalised so
  that every regular step has length exactly ``step``.
* **Sliding on valleys (Filippov).** The gradient of an n-linear interpolant jumps across cell
  faces (the grid lines through the nodes). Where the predictor crosses a face and the far side
  points back (a valley of the interpolant, e.g. along a 1-wide corridor), the path moves onto
  the face and then follows the face's own slope (the tangential part of −∇J, the same from both
  sides), stopping at the next grid line it meets, instead of zig-zagging across the face.
* **Nodes, saddles, ties.** Where that sliding direction vanishes (on a node where several faces
  meet) every cell and face around the point is tried and the move that lowers J most is taken.
  If none does (a saddle of the interpolant inside a cell, a valley floor level between two equal
  nodes), a probe looks for a clearly lower point within ``stall_radius`` reachable by a straight
  segment in one of the 3^n − 1 grid directions and jumps there (at most 3 times in a row).
* **Obstacles.** Every segment is tested exactly (slab test) against the cells it touches. A
  segment that enters an obstacle cell is rejected and the step halved (down to ``min_step``);
  after each accepted step the step doubles back towards ``step``. Only a segment that still
  enters an obstacle cell at ``min_step`` ends the path with ``Outcome.OBSTACLE``. Segments are
  closed at their far end, so a path cannot slip through the shared corner of two obstacle cells.
* **Stalls.** Path length is cut into windows of ``stall_window`` (default ``4·spacing``). A
  window is *idle* if the net displacement over it is below ``stall_radius`` (default
  ``spacing``) or, where the gradient was resolved, J did not decrease over it. An idle window
  triggers the probe above; if the probe finds nothing lower (or ran 3 times in a row) the path
  ends with ``Outcome.STALLED``: at or circling a local minimum of J.
* **Flat fields.** A gradient component whose corner differences are below ``flat_rtol`` times
  the largest corner magnitude is round-off and is dropped. Where nothing is left (``|∇J|``
  underflows: e.g. the harmonic potential Φ far down a long corridor equals C to the last bit),
  ``direction="auto"`` follows the interpolated policy (``Solution.policy``) instead; where that
  vanishes too, or leads straight into a wall, and the probe finds nothing lower, the path ends
  with ``Outcome.FLAT``.
* **The field descended.** Descent is invariant under increasing transforms of J at the nodes,
  and a Solution is descended through the one rule of :mod:`.descent_field` (``field="auto"``):
  the travel time ``T = ln(−J)/ln γ`` for the HJB planner where J < 0 on every free node, at
  σ > 0 otherwise ``−log G`` (G the discounted goal-hitting measure of the solved policy's chain,
  which has no interior local maximum, while J can have local minima in dead ends), and for the
  harmonic planner Φ first, then ``−log h`` (the goals' harmonic measure, relative precision) for
  the paths that did not arrive on Φ. So paths arrive wherever the value says they can, at every
  γ and corridor length, the flatness and stall tests above being relative to the cell's own
  corner scale. :func:`prepare_descent` computes these fields once per solution.
* **Engines.** In 2-D with numba installed each path is followed by a compiled scalar port of the
  same loop (:mod:`._descent_kernel`, about a microsecond per step); otherwise, and in other
  dimensions, by the vectorised NumPy loop over all starts at once (the reference).

Accuracy (measured in ``tests/test_trajectory.py``): against the exact gradient flow of a smooth
field (J = x² + 4y², paths y = y₀(x/x₀)⁴) the path error is first order in ``spacing``,
about 0.15·spacing at step = spacing/4, dominated by the n-linear interpolation of J, not by the
integrator. On one fixed interpolant (domain [−1, 1]², spacing 0.05) RK2 and RK4 at
step = spacing/4 are within 5e-4 (0.01·spacing) of the step → 0 path, about 8× closer than Euler
at the same step; refining further gains order ~1 only, limited by the gradient jumps at faces.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecate import renamed_keywords
from ..result import Solution
from ..world import World
from . import _descent_kernel
from ._cells import _wrap, cells_of
from ._descent_loop import _CODE, _run_numpy, _Setup
from .descent_field import DescentField, descent_field
from .interpolate import interpolate
from .outcome import ORDER, Outcome, OutcomeLabels, outcome_counts

__all__ = ["Outcome", "Trajectories", "descend", "outcome_counts", "prepare_descent"]

_NO_NUMBA = bool(os.environ.get("HJBPLAN_NO_NUMBA"))  # read once: forces the NumPy engine

Integrator = Literal["rk2", "rk4", "euler"]
DirectionSource = Literal["auto", "gradient", "policy"]
Engine = Literal["auto", "numba", "numpy"]


@dataclass(frozen=True, eq=False)
class Trajectories(OutcomeLabels):
    """Descent paths from many starts (result of :func:`descend`).

    Attributes
    ----------
    world : World
    points : tuple of ndarray, each shape ``(k_i, n)``
        Path points in world coordinates ``(x, y, ...)``, start first, metres. The last point of a
        ``GOAL`` / ``OBSTACLE`` path is where it enters the goal / obstacle cell.
    values : tuple of ndarray, each shape ``(k_i,)``
        Interpolated value (the solution's J or the array given) along the path.
    length : ndarray, shape ``(m,)``
        Path length in metres.
    outcome : tuple of Outcome, length m
    goal : ndarray of int, shape ``(m,)``
        Goal component reached (1..K, see :meth:`World.goal_labels`), 0 if none.
    policy_steps : ndarray of int, shape ``(m,)``
        Steps whose direction came from the policy because |∇J| underflowed.
    fields : tuple of str, length m
        The field each path descended: ``"value"``, ``"travel_time"`` or ``"log_goal_measure"``.
    """

    world: World
    points: tuple[NDArray[np.float64], ...]
    values: tuple[NDArray[np.float64], ...]
    length: NDArray[np.float64]
    outcome: tuple[Outcome, ...]
    goal: NDArray[np.int64]
    policy_steps: NDArray[np.int64]
    fields: tuple[str, ...] = ()

    @property
    def end(self) -> NDArray[np.float64]:
        """Last point of each path, shape ``(m, n)``."""
        return np.array([p[-1] for p in self.points])


# --------------------------------------------------------------------------- validate
def _source(source, world, policy):
    """(world, J, policy) of a Solution or a plain array field."""
    if isinstance(source, Solution):
        if world is not None and world is not source.world:
            raise ValueError("world differs from the solution's world; pass one or the other")
        return source.world, np.asarray(source.value, dtype=float), (
            source.policy if policy is None else policy)
    if world is None:
        raise ValueError("descending a plain array needs world=...; or pass a Solution")
    return world, np.asarray(source, dtype=float), policy


def _check_options(world, value, policy, direction, integrator):
    n = world.ndim
    if value.shape != world.shape:
        raise ValueError(f"the field must have the world's shape {world.shape}; got {value.shape}")
    if policy is not None:
        policy = np.asarray(policy, dtype=float)
        if policy.shape != world.shape + (n,):
            raise ValueError(
                f"policy must have shape {world.shape + (n,)} (axis-order unit vectors per node); "
                f"got {policy.shape}"
            )
    if direction not in ("auto", "gradient", "policy"):
        raise ValueError(f"direction must be 'auto', 'gradient' or 'policy'; got {direction!r:.80}")
    if direction == "policy" and policy is None:
        raise ValueError("direction='policy' needs a policy: pass a Solution or policy=...")
    if integrator not in ("rk2", "rk4", "euler"):
        raise ValueError(f"integrator must be 'rk2', 'rk4' or 'euler'; got {integrator!r:.80}")
    if np.isnan(value).any() and np.isnan(value[world.free]).any():  # cheap test first
        raise ValueError("the field is NaN on some free node; descend a complete value function")
    return policy


def _check_lengths(world, step, min_step, max_length, stall_window, stall_radius):
    """(h_max, h_min, max_length, win, rad) in metres, validated."""
    sp = world.spacing
    h_max = sp / 4 if step is None else float(step)
    if not (np.isfinite(h_max) and 0 < h_max <= sp):
        raise ValueError(f"step must be in (0, spacing] = (0, {sp:g}]; got {step!r:.80}")
    h_min = h_max / 256 if min_step is None else float(min_step)
    if not (0 < h_min <= h_max):
        raise ValueError(f"min_step must be in (0, step]; got {min_step!r:.80}")
    if max_length is None:
        max_length = (int(world.free.sum()) + int(sum(world.shape))) * sp
    max_length = float(max_length)
    if not max_length > 0:
        raise ValueError(f"max_length must be positive; got {max_length!r:.80}")
    win = 4 * sp if stall_window is None else float(stall_window)
    rad = sp if stall_radius is None else float(stall_radius)
    if not (win > 0 and rad >= 0):
        raise ValueError("stall_window must be positive and stall_radius non-negative")
    return h_max, h_min, max_length, win, rad


def _start_indices(world, starts):
    """Start points → (index points (m, n), cell kinds, goal labels), refusing bad starts."""
    n = world.ndim
    p = np.asarray(starts, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != n:
        raise ValueError(f"starts must have shape (m, {n}) (world points x, y, ...); got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("starts must be finite world coordinates")
    shape = np.asarray(world.shape, dtype=float)
    per = np.asarray(world.periodic)
    x = _wrap(world.to_index(p), shape, per)
    near = world.nearest_node(world.to_world(x))
    inside = np.all(per | world.on_grid(near)[:, None], axis=1)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise ValueError(
            f"start {i} at {tuple(float(v) for v in p[i])} lies off the map (its nearest node is "
            f"index {tuple(int(v) for v in near[i])}, shape {world.shape}); give points on the map"
        )
    kind0, lab0 = cells_of(world).lookup(near)
    if (kind0 == 1).any():
        i = int(np.flatnonzero(kind0 == 1)[0])
        raise ValueError(
            f"{int((kind0 == 1).sum())} start(s) lie in an obstacle cell (first: start {i} at "
            f"{tuple(float(v) for v in p[i])}, node index {tuple(int(v) for v in near[i])}); "
            "move the starts into free space"
        )
    return x, kind0, lab0


def _run_kernel(S: _Setup):
    """The compiled 2-D kernel, one path at a time (same returns as :func:`_run_numpy`)."""
    w = S.world
    cells = cells_of(w)
    kind, labels = cells.kernel_arrays
    has_pol = S.policy is not None
    pol = np.ascontiguousarray(S.policy if has_pol else np.zeros((1, 1, 2)), dtype=float)
    value = np.ascontiguousarray(S.value)
    src = {"auto": 0, "gradient": 1, "policy": 2}[S.direction]
    integ = {"rk2": 0, "rk4": 1, "euler": 2}[S.integrator]
    radii = np.asarray(S.radii, dtype=float)
    per0, per1 = bool(w.periodic[0]), bool(w.periodic[1])
    m = S.x.shape[0]
    pts, length = [], np.zeros(m)
    code, goal, pol_steps = np.zeros(m, np.int64), np.zeros(m, np.int64), np.zeros(m, np.int64)
    for i in range(m):
        p, length[i], code[i], goal[i], pol_steps[i] = _descent_kernel.trace_2d(
            value, S.edge, kind, labels, pol, has_pol, src, integ, per0, per1,
            float(S.x[i, 0]), float(S.x[i, 1]), S.h_max, S.h_min, S.win, S.rad, S.max_length,
            S.max_iter, S.flat_rtol, radii, w.spacing, S.direction == "auto")
        pts.append(p)
    return pts, length, code, goal, pol_steps


def _engine(engine: str, n: int) -> str:
    if engine not in ("auto", "numba", "numpy"):
        raise ValueError(f"engine must be 'auto', 'numba' or 'numpy'; got {engine!r:.80}")
    if engine == "numba" and not (_descent_kernel.AVAILABLE and n == 2):
        raise ImportError("engine='numba' needs numba (pip install 'hjbplan[fast]') and a 2-D world")
    if engine == "auto":
        fast = _descent_kernel.AVAILABLE and n == 2 and not _NO_NUMBA
        return "numba" if fast else "numpy"
    return engine


# --------------------------------------------------------------------------- assemble
def _assemble(world, report, edge_report, runs, compiled=False):
    """Trajectories from the runs ``[(path indices, field name, (pts, length, codes, goal,
    pol_steps)), ...]`` (later runs replace earlier ones for their paths)."""
    m = max(int(idx.max()) + 1 for idx, _, _ in runs if idx.size)
    pts: list = [None] * m
    length = np.zeros(m)
    code = np.zeros(m, np.int64)
    goal = np.zeros(m, np.int64)
    pol = np.zeros(m, np.int64)
    names = [""] * m
    for idx, name, (p, ln, c, g, ps) in runs:
        for k, i in enumerate(idx):
            pts[i] = p[k]
            names[i] = name
        length[idx], code[idx], goal[idx], pol[idx] = ln, c, g, ps
    if compiled:
        rep = np.ascontiguousarray(report, dtype=float)
        p0, p1 = bool(world.periodic[0]), bool(world.periodic[1])
        values = tuple(_descent_kernel.values_2d(rep, q, float(edge_report), p0, p1) for q in pts)
    else:
        values = tuple(interpolate(report, q, fill=edge_report, periodic=world.periodic) for q in pts)
    return Trajectories(
        world=world, points=tuple(world.to_world(q) for q in pts), values=values, length=length,
        outcome=tuple(ORDER[int(c)] for c in code), goal=goal, policy_steps=pol, fields=tuple(names),
    )


# --------------------------------------------------------------------------- main entry point
def prepare_descent(solution: Solution) -> None:
    """Compute and cache everything :func:`descend` does once per value function.

    That is the descended field of :func:`~hjbplan.paths.descent_field.descent_field` (for the
    harmonic planner the −log h field that paths missing on Φ fall back to; at σ > 0 the
    goal-hitting measure's factorisation; the travel time's continuation) and the cell kinds of
    the world. Later :func:`descend` calls on ``solution`` then cost only the paths themselves;
    ``hjbplan scen`` calls it inside the solve time.

    Parameters
    ----------
    solution : Solution
    """
    if not isinstance(solution, Solution):
        raise TypeError(f"prepare_descent needs a Solution; got {type(solution).__name__:.80}")
    cells_of(solution.world).kernel_arrays  # noqa: B018 - computed and cached
    descent_field(solution)


@renamed_keywords(method="integrator")
def descend(
    source: Solution | ArrayLike,
    starts: ArrayLike,
    *,
    world: World | None = None,
    policy: ArrayLike | None = None,
    direction: DirectionSource = "auto",
    integrator: Integrator = "rk2",
    step: float | None = None,
    min_step: float | None = None,
    max_length: float | None = None,
    stall_window: float | None = None,
    stall_radius: float | None = None,
    flat_rtol: float = 1e-12,
    edge_value: float | None = None,
    field: Literal["auto", "monotone", "value"] = "auto",
    engine: Engine = "auto",
) -> Trajectories:
    """Follow ``−∇J/|∇J|`` at unit speed from many start points at once.

    Parameters
    ----------
    source : Solution or array_like of shape ``world.shape``
        A solved value function (descended through :func:`~hjbplan.paths.descent_field.descent_field`,
        its ``policy`` the fallback where |∇J| underflows) or a node field J (then ``world`` is
        required; it is descended as given). Boundary nodes of the field are part of the
        interpolant (they hold C for a solver's value).
    starts : array_like, shape ``(m, n)`` or ``(n,)``
        Start points in world coordinates ``(x, y, ...)``, metres. Any point of the map, not only
        nodes; its nearest node must not be an obstacle.
    world : World, optional
        Required when ``source`` is an array; must be the solution's world if both are given.
    policy : array_like, shape ``(*world.shape, n)``, optional
        Unit controls in axis order for the fallback (default: ``source.policy`` of a Solution).
    direction : {"auto", "gradient", "policy"}
        ``"auto"``: −∇J where resolved, else the interpolated policy; ``"gradient"``: never the
        policy (flat cells end the path with ``Outcome.FLAT``); ``"policy"``: follow the
        interpolated policy everywhere.
    integrator : {"rk2", "rk4", "euler"}
        Integrator (unit-speed Heun, classical RK4, explicit Euler).
    step : float, optional
        Step length in metres, ``0 < step <= spacing``; default ``spacing / 4``.
    min_step : float, optional
        Smallest step of the step halving near obstacles; default ``step / 256``.
    max_length : float, optional
        Longest path in metres; default ``(free cells + sum(shape)) · spacing``.
    stall_window, stall_radius : float, optional
        Stall detection (see the module docs); defaults ``4·spacing`` and ``spacing``.
    flat_rtol : float
        Corner values that agree to this relative tolerance count as flat (|∇J| unresolved).
    edge_value : float, optional
        Field value beyond the array's edge for an array ``source``; default ``world.edge_cost``.
    field : {"auto", "monotone", "value"}
        For a Solution: ``"auto"`` descends the field of :mod:`.descent_field` (travel time,
        log goal measure); ``"monotone"`` only its increasing transforms of the value (never the
        goal-hitting measure G: the value's own gradient, which stalls on local minima of J, as
        in the paper's Figure 2); ``"value"`` descends J (or Φ) itself.
    engine : {"auto", "numba", "numpy"}
        ``"auto"``: the compiled kernel in 2-D when numba is installed (and ``HJBPLAN_NO_NUMBA``
        is unset), else the NumPy loop. Both follow the same rules.

    Returns
    -------
    Trajectories
        Points, values along the path, lengths, outcomes, goal numbers and the field descended.

    Raises
    ------
    ValueError
        A start lies in an obstacle cell or off the map, or an option is out of range.

    Examples
    --------
    >>> import numpy as np
    >>> from hjbplan.world import World
    >>> obstacle = np.zeros((5, 5), bool); goal = np.zeros((5, 5), bool); goal[2, 4] = True
    >>> w = World(obstacle, goal)
    >>> yy, xx = np.mgrid[0:5, 0:5]
    >>> J = -0.9 ** np.hypot(xx - 4, yy - 2)                    # J = −γ^|x − g|
    >>> tr = descend(J, [[0.0, 2.0]], world=w)
    >>> tr.labels, round(float(tr.length[0]), 2)                # enters the goal cell at x = 3.5
    (('goal 1',), 3.5)
    """
    world, value, policy = _source(source, world, policy)
    policy = _check_options(world, value, policy, direction, integrator)
    if field not in ("auto", "monotone", "value"):
        raise ValueError(f"field must be 'auto', 'monotone' or 'value'; got {field!r:.80}")
    sp = world.spacing
    h_max, h_min, max_length, win, rad = _check_lengths(
        world, step, min_step, max_length, stall_window, stall_radius)
    eng = _engine(engine, world.ndim)
    x, kind0, lab0 = _start_indices(world, starts)
    run = _run_kernel if eng == "numba" else _run_numpy
    edge = world.edge_cost if edge_value is None else float(edge_value)
    solution = source if isinstance(source, Solution) else None
    if solution is None or field == "value":
        first = DescentField(value, edge, "value")
    elif solution.planner == "hjb":
        first = descent_field(solution, field)
    else:
        first = DescentField(value, float(world.edge_cost), "value")

    def setup(f: DescentField, rows):
        return _Setup(
            world=world, value=np.asarray(f.value, float), edge=float(f.edge_value), policy=policy,
            direction=direction, integrator=integrator, h_max=h_max / sp, h_min=h_min / sp,
            max_length=max_length, win=win, rad=rad, flat_rtol=flat_rtol, x=x[rows],
            kind0=kind0[rows], lab0=lab0[rows])

    rows = np.arange(x.shape[0])
    runs = [(rows, first.name, run(setup(first, rows)))]
    if solution is not None and field != "value" and solution.planner == "harmonic":
        # Φ equals C to the last bit deep in long corridors: the paths that did not arrive on Φ
        # descend −log of the goals' harmonic measure (relative precision) instead
        missed = rows[runs[0][2][2] != _CODE[Outcome.GOAL]]
        if missed.size:
            second = descent_field(solution, field)
            if second.name != "value":
                runs.append((missed, second.name, run(setup(second, missed))))
    return _assemble(world, value, edge, runs, compiled=eng == "numba")

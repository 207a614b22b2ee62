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
  with ``Outcome.FLAT``. Descent is invariant under increasing transforms of J at the nodes, so a
  field kept with relative precision (e.g. ``-log(h)`` for the goals' harmonic measure
  ``h = (C_obstacle − Φ)/2``) can be descended instead where J itself is flat.

Accuracy (measured in ``tests/test_trajectory.py``): against the exact gradient flow of a smooth
field (J = x² + 4y², paths y = y₀(x/x₀)⁴) the path error is first order in ``spacing``,
about 0.15·spacing at step = spacing/4, dominated by the n-linear interpolation of J, not by the
integrator. On one fixed interpolant (domain [−1, 1]², spacing 0.05) RK2 and RK4 at
step = spacing/4 are within 5e-4 (0.01·spacing) of the step → 0 path, about 8× closer than Euler
at the same step; refining further gains order ~1 only, limited by the gradient jumps at faces.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecate import renamed_keywords
from ..result import Solution
from ..world import World
from .interpolate import _weights, cell_corners, interpolate

__all__ = ["Outcome", "Trajectories", "descend"]

Integrator = Literal["rk2", "rk4", "euler"]
DirectionSource = Literal["auto", "gradient", "policy"]


class Outcome(enum.Enum):
    """How a trajectory ended. ``outcome.message`` explains it in words.

    The label strings (``Trajectories.labels``) are ``"goal k"`` for ``GOAL`` (k = goal component
    number from :meth:`World.goal_labels`) and the enum value otherwise.
    """

    GOAL = "goal"
    OBSTACLE = "obstacle"
    STALLED = "stalled"
    FLAT = "flat"
    MAX_LENGTH = "max_length"

    @property
    def message(self) -> str:
        return {
            Outcome.GOAL: "entered a goal cell",
            Outcome.OBSTACLE: "had to enter an obstacle cell (or leave the map) even at the "
            "smallest step",
            Outcome.STALLED: "stopped making progress: at or circling a local minimum of J",
            Outcome.FLAT: "|∇J| underflowed (corner values equal to round-off) and no policy "
            "direction was available; descend a field kept with relative precision instead",
            Outcome.MAX_LENGTH: "reached max_length before any other outcome; raise max_length",
        }[self]


@dataclass(frozen=True, eq=False)
class Trajectories:
    """Descent paths from many starts (result of :func:`descend`).

    Attributes
    ----------
    world : World
    points : tuple of ndarray, each shape ``(k_i, n)``
        Path points in world coordinates ``(x, y, ...)``, start first, metres. The last point of a
        ``GOAL`` / ``OBSTACLE`` path is where it enters the goal / obstacle cell.
    values : tuple of ndarray, each shape ``(k_i,)``
        Interpolated field along the path.
    length : ndarray, shape ``(m,)``
        Path length in metres.
    outcome : tuple of Outcome, length m
    goal : ndarray of int, shape ``(m,)``
        Goal component reached (1..K, see :meth:`World.goal_labels`), 0 if none.
    policy_steps : ndarray of int, shape ``(m,)``
        Steps whose direction came from the policy because |∇J| underflowed.
    """

    world: World
    points: tuple[NDArray[np.float64], ...]
    values: tuple[NDArray[np.float64], ...]
    length: NDArray[np.float64]
    outcome: tuple[Outcome, ...]
    goal: NDArray[np.int64]
    policy_steps: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.outcome)

    @property
    def labels(self) -> tuple[str, ...]:
        """Outcome label per trajectory: ``"goal k"``, ``"obstacle"``, ``"stalled"``, ``"flat"``,
        ``"max_length"``."""
        return tuple(
            f"goal {int(g)}" if o is Outcome.GOAL else o.value
            for o, g in zip(self.outcome, self.goal, strict=True)
        )

    @property
    def reached(self) -> NDArray[np.bool_]:
        """Whether each trajectory reached a goal, shape ``(m,)``."""
        return np.array([o is Outcome.GOAL for o in self.outcome], dtype=bool)

    @property
    def end(self) -> NDArray[np.float64]:
        """Last point of each path, shape ``(m, n)``."""
        return np.array([p[-1] for p in self.points])

    def counts(self) -> dict[str, int]:
        """Number of trajectories per outcome label, every goal and outcome listed (0 if none)."""
        return outcome_counts(self.world, self.labels)


def outcome_counts(world: World, labels) -> dict[str, int]:
    """Count outcome labels (``"goal k"``, ``"obstacle"``, ...), listing every goal of ``world``
    and every outcome, 0 where none."""
    _, k = world.goal_labels()
    out = {f"goal {i}": 0 for i in range(1, k + 1)}
    out.update({o.value: 0 for o in Outcome if o is not Outcome.GOAL})
    for lab in labels:
        out[lab] += 1
    return out


# --------------------------------------------------------------------------- helpers
class _Field:
    """Direction field of the descent: −∇J/|∇J| with a policy fallback (internal)."""

    def __init__(self, world, value, policy, source, edge_value, flat_rtol):
        self.world = world
        self.value = value
        self.policy = policy
        self.source = source
        self.edge_value = edge_value
        self.flat_rtol = flat_rtol
        self.periodic = world.periodic

    def __call__(self, x):
        """Unit directions (a, n) in index space, ok (a,), from_policy (a,), unresolved (a, n).

        A gradient component is *unresolved* (set to 0) where the corner differences along its
        axis are below ``flat_rtol`` times the largest corner magnitude: round-off only.
        """
        a, n = x.shape
        d = np.zeros((a, n))
        ok = np.zeros(a, bool)
        unres = np.zeros((a, n), bool)
        if self.source != "policy":
            corners, frac = cell_corners(self.value, x, fill=self.edge_value, periodic=self.periodic)
            _, dw = _weights(frac)
            g = np.einsum("mcj,mc->mj", dw, corners)
            scale = np.abs(corners).max(axis=1)
            for i in range(n):
                lo = [c for c in range(2**n) if not (c >> i) & 1]
                hi = [c | (1 << i) for c in lo]
                r = np.abs(corners[:, hi] - corners[:, lo]).max(axis=1)
                unres[:, i] = ~(r > self.flat_rtol * scale)
            g = np.where(unres, 0.0, g)
            gn = np.linalg.norm(g, axis=1)
            ok = (gn > 0) & np.isfinite(gn)
            d[ok] = -g[ok] / gn[ok, None]
        from_policy = np.zeros(a, bool)
        if self.policy is not None and self.source != "gradient":
            need = ~ok
            if need.any():
                pv = interpolate(self.policy, x[need], fill=0.0, periodic=self.periodic)
                pn = np.linalg.norm(pv, axis=1)
                good = pn > 1e-9
                sel = np.flatnonzero(need)[good]
                d[sel] = pv[good] / pn[good, None]
                ok[sel] = True
                from_policy[sel] = True
                unres[sel] = False
        return d, ok, from_policy, unres


def _normalise(v, fallback, tiny=1e-9):
    nv = np.linalg.norm(v, axis=1)
    good = nv > tiny
    out = np.where(good[:, None], v / np.where(good, nv, 1.0)[:, None], fallback)
    return out


def _slide(field, x0, x1, d0, d1, h):
    """Filippov sliding where the predictor crossed a cell face into a region pointing back.

    The n-linear gradient jumps across a face; where both sides point into it (a valley of the
    interpolant) the descent slides along the face. The step first moves onto the face (snap,
    straight along the face normal, at most ``h``); on the face it follows the tangential part of
    −∇J, which is the same from both sides (the interpolant is continuous across the face).

    Returns
    -------
    slid : (a,) bool, rows handled here
    xb : (a, n) end of the step for those rows
    stalled : (a,) bool, tangential direction vanishes with resolved values (Filippov
        equilibrium: a local minimum of J on the face)
    flat : (a,) bool, tangential direction vanishes because it is round-off only
    from_policy : (a,) bool
    """
    crossed = np.floor(x0) != np.floor(x1)
    conflict = crossed & (d0 * d1 < 0)
    slid = conflict.any(axis=1)
    a = x0.shape[0]
    xb = x0.copy()
    stalled = np.zeros(a, bool)
    flat = np.zeros(a, bool)
    from_policy = np.zeros(a, bool)
    if not slid.any():
        return slid, xb, stalled, flat, from_policy
    r = np.flatnonzero(slid)
    xs0, c, dd = x0[r], conflict[r], d0[r]
    face = np.where(dd < 0, np.floor(xs0), np.floor(xs0) + 1.0)
    xs = np.where(c, face, xs0)
    snap = np.linalg.norm(xs - xs0, axis=1) > 0
    dt, okt, polt, unt = field(xs)
    tan = np.where(c, 0.0, dt)
    tn = np.linalg.norm(tan, axis=1)
    # unit directions carry ~1e-16 absolute error: a tangential part of 1e-13 is still signal
    moving = okt & (tn > 1e-13)
    that = tan / np.where(moving, tn, 1.0)[:, None]
    hr = h[r][:, None]
    step = hr * that
    # stop a slide on the next grid line it meets (a node in 2-D): the slope along the face may
    # turn there, and the escape at the node then looks at every cell around it
    with np.errstate(divide="ignore", invalid="ignore"):
        line = np.where(step > 0, np.floor(xs) + 1.0, np.ceil(xs) - 1.0)
        tl = np.where(step != 0, (line - xs) / step, np.inf)
    tmin = tl.min(axis=1)
    cut = tmin < 1.0
    jmin = np.argmin(tl, axis=1)
    slide_end = xs + np.minimum(tmin, 1.0)[:, None] * step
    rows = np.flatnonzero(cut)
    slide_end[rows, jmin[rows]] = line[rows, jmin[rows]]
    xb[r] = np.where(snap[:, None], xs, np.where(moving[:, None], slide_end, xs))
    vanish = ~snap & ~moving
    fl = vanish & (~okt | (unt & ~c).any(axis=1))
    flat[r] = fl
    stalled[r] = vanish & ~fl
    from_policy[r] = polt & ~snap
    return slid, xb, stalled, flat, from_policy


def _escape(field, value_at, x, h):
    """Where the sliding direction vanishes (typically on a node, where several faces meet),
    look at every cell around the point and every face between them: the candidate moves are the
    descent directions of the cells that lead into their own cell and their slides along the
    faces. Take the one whose step lowers the interpolated J most.

    Returns (moved (a,) bool, end points (a, n)); rows that cannot lower J stay put (stalled).
    """
    a, n = x.shape
    on_face = x == np.round(x)
    j0 = value_at(x)
    best_j = j0 - 4 * np.finfo(float).eps * np.maximum(np.abs(j0), 1e-300)
    best_x = x.copy()
    moved = np.zeros(a, bool)
    eps = 1e-9
    for c in range(2**n):
        sgn = np.array([1.0 if (c >> i) & 1 else -1.0 for i in range(n)])
        d, ok, _, _ = field(x + eps * sgn)
        into = ~on_face | (d * sgn >= 0)
        for k in range(-1, n):
            cand = d.copy()
            if k >= 0:
                cand[:, k] = 0.0
                use = ok & on_face[:, k] & np.all(into | (np.arange(n) == k), axis=1)
            else:
                use = ok & np.all(into, axis=1)
            nc = np.linalg.norm(cand, axis=1)
            use &= nc > 1e-13
            if not use.any():
                continue
            xe = x + h[:, None] * cand / np.where(nc > 0, nc, 1.0)[:, None]
            je = value_at(xe)
            better = use & (je < best_j)
            best_j = np.where(better, je, best_j)
            best_x = np.where(better[:, None], xe, best_x)
            moved |= better
    return moved, best_x


def _probe(cells, value_at, x, ref, radii):
    """Lowest point of J among short straight moves (the 3^n − 1 grid directions × radii) that
    touch no boundary cell; found where it is below ``ref`` by more than round-off.

    Returns found (a,), the point (a, n) and the segment length (a,) (index units).
    """
    a, n = x.shape
    dirs = np.array(
        [d for d in np.ndindex(*(3,) * n) if any(v != 1 for v in d)], dtype=float) - 1.0
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    best = ref - 16 * np.finfo(float).eps * np.maximum(np.abs(ref), 1e-300)
    best_x = x.copy()
    best_len = np.zeros(a)
    found = np.zeros(a, bool)
    for r in radii:
        for d in dirs:
            xe = x + r * d
            _, kind, _ = _first_hit(cells, x, xe)
            je = value_at(xe)
            better = (kind == 0) & (je < best)
            best = np.where(better, je, best)
            best_x = np.where(better[:, None], xe, best_x)
            best_len = np.where(better, r, best_len)
            found |= better
    return found, best_x, best_len


class _Cells:
    """Cell kinds for the segment test: 0 free, 1 obstacle (or beyond a non-periodic edge), 2 goal."""

    def __init__(self, world: World):
        self.shape = np.asarray(world.shape)
        self.periodic = np.asarray(world.periodic)
        kind = np.zeros(world.shape, np.int8)
        kind[world.obstacle] = 1
        kind[world.goal] = 2
        self.kind = kind
        self.labels = world.goal_labels()[0]

    def lookup(self, cell):
        """kind (a,), goal label (a,) of integer cells (a, n)."""
        c = np.where(self.periodic, np.mod(cell, self.shape), cell)
        inside = np.all((c >= 0) & (c < self.shape), axis=1)
        safe = tuple(np.where(inside[:, None], c, 0).T)
        kind = np.where(inside, self.kind[safe], 1)
        lab = np.where(inside, self.labels[safe], 0)
        return kind, lab


def _nearest(x):
    return np.floor(x + 0.5)


def _first_hit(cells: _Cells, a, b):
    """First boundary cell entered by each segment a→b (index space, |b − a|∞ ≤ 1).

    Returns t (a,) (inf if none), kind (a,) 0/1/2, goal label (a,).
    """
    m, n = a.shape
    d = b - a
    ca, cb = _nearest(a), _nearest(b)
    lo = np.minimum(ca, cb)
    span = ca != cb
    best_t = np.full(m, np.inf)
    best_kind = np.zeros(m, np.int8)
    best_lab = np.zeros(m, np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        for c in range(2**n):
            off = np.array([(c >> i) & 1 for i in range(n)], bool)
            use = np.all(~off | span, axis=1)
            if not use.any():
                continue
            cell = lo + off
            kind, lab = cells.lookup(cell.astype(np.int64))
            cand = use & (kind > 0)
            if not cand.any():
                continue
            t1 = (cell - 0.5 - a) / d
            t2 = (cell + 0.5 - a) / d
            lo_t = np.minimum(t1, t2)
            hi_t = np.maximum(t1, t2)
            zero = d == 0
            inside = (a >= cell - 0.5) & (a <= cell + 0.5)
            lo_t = np.where(zero, np.where(inside, -np.inf, np.inf), lo_t)
            hi_t = np.where(zero, np.where(inside, np.inf, -np.inf), hi_t)
            te = np.maximum(lo_t.max(axis=1), 0.0)
            tx = np.minimum(hi_t.min(axis=1), 1.0)
            hit = cand & ((te < tx) | ((te == tx) & (te > 0)))
            better = hit & ((te < best_t) | ((te == best_t) & (kind == 2)))
            best_t = np.where(better, te, best_t)
            best_kind = np.where(better, kind, best_kind)
            best_lab = np.where(better, lab, best_lab)
    return best_t, best_kind, best_lab


def _wrap(x, shape, periodic):
    return np.where(periodic, np.mod(x + 0.5, shape) - 0.5, x)


def _min_image(dx, shape, periodic):
    return np.where(periodic, dx - shape * np.round(dx / shape), dx)


# --------------------------------------------------------------------------- main entry point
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
) -> Trajectories:
    """Follow ``−∇J/|∇J|`` at unit speed from many start points at once.

    Parameters
    ----------
    source : Solution or array_like of shape ``world.shape``
        A solved value function (its ``value`` is descended, its ``policy`` is the fallback where
        |∇J| underflows) or a node field J (then ``world`` is required). Boundary nodes of the
        field are part of the interpolant (they hold C for a solver's value).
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
        Field value beyond the array's edge; default ``world.edge_cost``.

    Returns
    -------
    Trajectories
        Points, values along the path, lengths, outcomes and goal numbers.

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
    # ---------------------------------------------------------------- validate
    if isinstance(source, Solution):
        if world is not None and world is not source.world:
            raise ValueError("world differs from the solution's world; pass one or the other")
        world = source.world
        value = np.asarray(source.value, dtype=float)
        if policy is None:
            policy = source.policy
    else:
        if world is None:
            raise ValueError("descending a plain array needs world=...; or pass a Solution")
        value = np.asarray(source, dtype=float)
    if value.shape != world.shape:
        raise ValueError(f"the field must have the world's shape {world.shape}; got {value.shape}")
    n = world.ndim
    if policy is not None:
        policy = np.asarray(policy, dtype=float)
        if policy.shape != world.shape + (n,):
            raise ValueError(
                f"policy must have shape {world.shape + (n,)} (axis-order unit vectors per node); "
                f"got {policy.shape}"
            )
    if direction not in ("auto", "gradient", "policy"):
        raise ValueError(f"direction must be 'auto', 'gradient' or 'policy'; got {direction!r}")
    if direction == "policy" and policy is None:
        raise ValueError("direction='policy' needs a policy: pass a Solution or policy=...")
    if integrator not in ("rk2", "rk4", "euler"):
        raise ValueError(f"integrator must be 'rk2', 'rk4' or 'euler'; got {integrator!r}")
    if np.isnan(value[world.free]).any():
        raise ValueError("the field is NaN on some free node; descend a complete value function")
    sp = world.spacing
    h_max = sp / 4 if step is None else float(step)
    if not (np.isfinite(h_max) and 0 < h_max <= sp):
        raise ValueError(f"step must be in (0, spacing] = (0, {sp:g}]; got {step!r}")
    h_min = h_max / 256 if min_step is None else float(min_step)
    if not (0 < h_min <= h_max):
        raise ValueError(f"min_step must be in (0, step]; got {min_step!r}")
    if max_length is None:
        max_length = (int(world.free.sum()) + int(sum(world.shape))) * sp
    max_length = float(max_length)
    if not max_length > 0:
        raise ValueError(f"max_length must be positive; got {max_length!r}")
    win = 4 * sp if stall_window is None else float(stall_window)
    rad = sp if stall_radius is None else float(stall_radius)
    if not (win > 0 and rad >= 0):
        raise ValueError("stall_window must be positive and stall_radius non-negative")
    edge = world.edge_cost if edge_value is None else float(edge_value)

    p = np.asarray(starts, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != n:
        raise ValueError(f"starts must have shape (m, {n}) (world points x, y, ...); got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("starts must be finite world coordinates")
    m = p.shape[0]
    shape = np.asarray(world.shape, dtype=float)
    per = np.asarray(world.periodic)
    x = _wrap(world.to_index(p), shape, per)
    cells = _Cells(world)
    near = _nearest(x).astype(np.int64)
    inside = np.all(per | ((near >= 0) & (near < shape)), axis=1)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise ValueError(
            f"start {i} at {tuple(float(v) for v in p[i])} lies off the map (its nearest node is "
            f"index {tuple(int(v) for v in near[i])}, shape {world.shape}); give points on the map"
        )
    kind0, lab0 = cells.lookup(near)
    if (kind0 == 1).any():
        i = int(np.flatnonzero(kind0 == 1)[0])
        raise ValueError(
            f"{int((kind0 == 1).sum())} start(s) lie in an obstacle cell (first: start {i} at "
            f"{tuple(float(v) for v in p[i])}, node index {tuple(int(v) for v in near[i])}); "
            "move the starts into free space"
        )

    field = _Field(world, value, policy, direction, edge, flat_rtol)
    h = np.full(m, h_max / sp)  # step in index units
    hmin = h_min / sp
    hmax = h_max / sp
    length = np.zeros(m)
    outcome = np.full(m, -1, np.int64)  # index into _ORDER, -1 = running
    goal = np.zeros(m, np.int64)
    pol_steps = np.zeros(m, np.int64)
    # stall state: checkpoint position, length, value, whether the policy was used, idle flag
    ck_x = x.copy()
    ck_len = np.zeros(m)
    ck_J = interpolate(value, x, fill=edge, periodic=world.periodic)
    ck_pol = np.zeros(m, bool)
    probes = np.zeros(m, np.int64)
    max_probes = 3
    hs = h_max / sp
    probe_radii = [r for r in (hs, 2 * hs, 4 * hs) if r * sp <= max(rad, h_max) * (1 + 1e-12)]

    def value_at(q):
        return interpolate(value, q, fill=edge, periodic=world.periodic)


    order = [Outcome.GOAL, Outcome.OBSTACLE, Outcome.STALLED, Outcome.FLAT, Outcome.MAX_LENGTH]
    code = {o: i for i, o in enumerate(order)}
    at_goal = kind0 == 2
    outcome[at_goal] = code[Outcome.GOAL]
    goal[at_goal] = lab0[at_goal]

    rec_i = [np.arange(m)]
    rec_x = [x.copy()]
    max_iter = int(np.ceil(8 * max_length / h_max)) + 1000
    active = np.flatnonzero(outcome < 0)
    it = 0
    while active.size:
        it += 1
        xa = x[active]
        ha = h[active]
        act = active
        d0, ok0, pol0, _ = field(xa)
        xb = xa.copy()
        usedpol = pol0.copy()
        stuck = ~ok0  # no step direction found (yet)
        stuck_flat = ~ok0  # ... because the field is round-off flat (else: stalled)
        g = np.flatnonzero(ok0)
        if g.size:
            xg, hg, dg = xa[g], ha[g], d0[g]
            if integrator == "euler":
                xb[g] = xg + hg[:, None] * dg
            else:
                x1 = xg + hg[:, None] * dg
                d1, ok1, pol1, _ = field(x1)
                d1 = np.where(ok1[:, None], d1, dg)
                if integrator == "rk2":
                    smooth = _normalise(dg + d1, dg)
                    up = pol1 & ok1
                else:  # rk4, stages normalised to unit speed
                    k2, ok2, p2, _ = field(xg + 0.5 * hg[:, None] * dg)
                    k2 = np.where(ok2[:, None], k2, dg)
                    k3, ok3, p3, _ = field(xg + 0.5 * hg[:, None] * k2)
                    k3 = np.where(ok3[:, None], k3, k2)
                    k4, ok4, p4, _ = field(xg + hg[:, None] * k3)
                    k4 = np.where(ok4[:, None], k4, k3)
                    smooth = _normalise(dg + 2 * k2 + 2 * k3 + k4, dg)
                    up = (pol1 & ok1) | (p2 & ok2) | (p3 & ok3) | (p4 & ok4)
                slid, xs, st_s, fl_s, pol_s = _slide(field, xg, x1, dg, d1, hg)
                xb[g] = np.where(slid[:, None], xs, xg + hg[:, None] * smooth)
                usedpol[g] |= np.where(slid, pol_s, up)
                vanish = st_s | fl_s
                stuck[g[vanish]] = True
                stuck_flat[g[fl_s]] = True
                if vanish.any():
                    # the sliding direction vanished, typically on a node where several faces
                    # meet: pick the best move among the cells and faces around the point
                    r = g[vanish]
                    mv, xe = _escape(field, value_at, xa[r], ha[r])
                    xb[r[mv]] = xe[mv]
                    stuck[r[mv]] = False
        if stuck.any():
            # nothing lowers J along the cells and faces here (a valley floor level between two
            # equal nodes, a tie, a saddle): probe the neighbourhood as for a stall window
            r = np.flatnonzero(stuck)
            r = r[probes[act[r]] < max_probes]
            if r.size:
                ok_p, xp, _ = _probe(cells, value_at, xa[r], value_at(xa[r]), probe_radii)
                xb[r[ok_p]] = xp[ok_p]
                stuck[r[ok_p]] = False
                probes[act[r[ok_p]]] += 1
            # still stuck: a local minimum of the interpolant (stalled) or round-off (flat)
            outcome[act[stuck & stuck_flat]] = code[Outcome.FLAT]
            outcome[act[stuck & ~stuck_flat]] = code[Outcome.STALLED]
            keep = ~stuck
            act, xa, ha, xb, usedpol = act[keep], xa[keep], ha[keep], xb[keep], usedpol[keep]
            if act.size == 0:
                active = np.flatnonzero(outcome < 0)
                continue
        t, kind, lab = _first_hit(cells, xa, xb)
        seg = np.linalg.norm(xb - xa, axis=1)
        # obstacle first: halve the step, or stop at the smallest step
        hit_obs = kind == 1
        at_min = ha <= hmin * (1 + 1e-12)
        retry = hit_obs & ~at_min
        h[act[retry]] = np.maximum(ha[retry] * 0.5, hmin)
        stop_obs = hit_obs & at_min
        hit_goal = kind == 2
        end = stop_obs | hit_goal
        if end.any():
            xe = xa[end] + t[end, None] * (xb[end] - xa[end])
            rec_i.append(act[end])
            rec_x.append(_wrap(xe, shape, per))
            length[act[end]] += t[end] * seg[end] * sp
            # a policy-fallback step into a wall from a flat cell: the field said nothing there
            flat_wall = stop_obs & usedpol & (direction == "auto")
            outcome[act[stop_obs & ~flat_wall]] = code[Outcome.OBSTACLE]
            outcome[act[flat_wall]] = code[Outcome.FLAT]
            outcome[act[hit_goal]] = code[Outcome.GOAL]
            goal[act[hit_goal]] = lab[hit_goal]
            pol_steps[act[end]] += usedpol[end]
        acc = kind == 0
        ia = act[acc]
        if ia.size:
            xn = _wrap(xb[acc], shape, per)
            x[ia] = xn
            length[ia] += seg[acc] * sp
            h[ia] = np.minimum(ha[acc] * 2.0, hmax)
            pol_steps[ia] += usedpol[acc]
            ck_pol[ia] |= usedpol[acc]
            rec_i.append(ia)
            rec_x.append(xn)
            # stall windows
            due = length[ia] - ck_len[ia] >= win
            if due.any():
                j = ia[due]
                disp = np.linalg.norm(_min_image(x[j] - ck_x[j], shape, per), axis=1) * sp
                Jn = interpolate(value, x[j], fill=edge, periodic=world.periodic)
                no_descent = ~ck_pol[j] & ~(Jn < ck_J[j])
                idle = (disp < rad) | no_descent
                probes[j[~idle]] = 0
                # an idle window: a local minimum, or a trap of the interpolant such as its
                # saddle inside a cell. Probe the neighbourhood (radius <= stall_radius) for a
                # clearly lower point reachable in a straight segment; jump there (at most
                # max_probes times in a row), else the path has stalled
                ji = j[idle]
                if ji.size:
                    can = probes[ji] < max_probes
                    jp = ji[can]
                    found = np.zeros(ji.size, bool)
                    if jp.size:
                        ref = np.minimum(Jn[idle][can], ck_J[ji][can])
                        ok_p, xp, seg_p = _probe(cells, value_at, x[jp], ref, probe_radii)
                        moved = jp[ok_p]
                        xn = _wrap(xp[ok_p], shape, per)
                        x[moved] = xn
                        length[moved] += seg_p[ok_p] * sp
                        probes[moved] += 1
                        rec_i.append(moved)
                        rec_x.append(xn)
                        found[np.flatnonzero(can)[ok_p]] = True
                    outcome[ji[~found]] = code[Outcome.STALLED]
                Jc = value_at(x[j])
                ck_x[j], ck_len[j], ck_J[j], ck_pol[j] = x[j], length[j], Jc, False
            long = length[ia] >= max_length - 1e-12 * max_length
            outcome[ia[long & (outcome[ia] < 0)]] = code[Outcome.MAX_LENGTH]
        if it >= max_iter:
            outcome[outcome < 0] = code[Outcome.MAX_LENGTH]
        active = np.flatnonzero(outcome < 0)

    # ---------------------------------------------------------------- assemble
    ri = np.concatenate(rec_i)
    rx = np.concatenate(rec_x)
    perm = np.argsort(ri, kind="stable")
    ri, rx = ri[perm], rx[perm]
    vals = interpolate(value, rx, fill=edge, periodic=world.periodic)
    pts_w = world.to_world(rx)
    splits = np.searchsorted(ri, np.arange(1, m))
    points = tuple(a for a in np.split(pts_w, splits))
    values = tuple(a for a in np.split(vals, splits))
    return Trajectories(
        world=world,
        points=points,
        values=values,
        length=length,
        outcome=tuple(order[int(c)] for c in outcome),
        goal=goal,
        policy_steps=pol_steps,
    )


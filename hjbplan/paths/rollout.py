"""Stochastic rollouts: Monte Carlo of the controlled Markov chain (eq. 7) and of the SDE.

This module deliberately shares **no code with the solvers** (it does not import
``hjbplan.chain.control``, ``hjbplan.stencil`` or ``hjbplan.solvers.hjb``): it re-implements
the chain from its definition and reads only ``solution.policy``, the world's masks and costs.
Agreement between its estimates and ``solution.value`` is therefore an independent check of the solvers.

The chain (eq. 7, n dimensions). From a free node ``x`` with unit control ``u`` (axis order) the
neighbour ``x ± e_i`` (array axis ``i``) has weight ``w(±e_i) = σ²/2 + δ·max(±u_i, 0)``; with
``N = Σ w = δ·Σ|u_i| + n·σ²`` it is chosen with probability ``w/N``. The step lasts
``τ = δ²/N`` and discounts by ``γ^τ``. Entering an obstacle or goal node ends the run with its
terminal cost ``C = world.cost[node]``; beyond the array's edge is an obstacle of cost
``world.edge_cost`` (periodic axes wrap; with ``edge_reflecting`` the move stays in place); a move
into a ``world.reflecting`` cell stays in place (time still passes). With a running cost ``c``
each step from ``x`` also pays ``c(x)·τ`` (discounted by the time already spent). Then

    J(x) = E[ Σ_k γ^{t_k} c(x_k) τ_k + γ^{t_exit} C(x_exit) ],

and the estimate is the sample mean over runs with a normal-approximation confidence interval.

The SDE ``dx = u dt + σ dw`` (|u| = 1, the greedy control) is integrated by Euler–Maruyama; the
run exits when the nearest node of the new position is an obstacle or goal node, or when it
leaves the array (edge obstacle). Its exit time is biased by O(√dt) (the path can cross and come
back within a step); refine ``dt`` to check.

Runs that neither exit nor finish within ``max_steps`` / ``max_time`` are *timeouts*: they count
with the payoff accumulated so far and ``MonteCarlo.bias_bound`` bounds what they could still
add (``γ^t · max|C|`` averaged over runs, plus the running cost's tail).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtri

from .._deprecate import renamed_keywords
from ..result import Solution
from ..world import World
from ._cells import _nearest  # World.nearest_node in index space
from .interpolate import interpolate, interpolate_gradient

__all__ = ["MonteCarlo", "simulate_chain", "simulate_sde"]

SDEDirection = Literal["policy", "gradient"]

_TIMEOUT = -1
_OBSTACLE = 0


@dataclass(frozen=True, eq=False)
class MonteCarlo:
    """Monte Carlo estimates of ``E[γ^τ C(x_τ)]`` (plus running cost) per start.

    Attributes
    ----------
    world : World
    method : "chain" or "sde"
    starts : ndarray, shape ``(s, n)``
        Node indices in axis order (chain) or world points ``(x, y, ...)`` (SDE).
    n_runs : int
        Runs per start.
    estimate : ndarray, shape ``(s,)``
        Sample mean of the payoff.
    stderr : ndarray, shape ``(s,)``
        Standard error of the mean (sample standard deviation / √n_runs).
    ci : ndarray, shape ``(s, 2)``
        Normal-approximation confidence interval at ``level``.
    level : float
    probability : dict of str to ndarray of shape ``(s,)``
        Share of runs per outcome: ``"goal k"`` (k = goal component of
        :meth:`World.goal_labels`), ``"obstacle"`` (obstacle cells and the array edge),
        ``"timeout"``.
    mean_exit_time : ndarray, shape ``(s,)``
        Mean exit time (in the chain's/SDE's time units, seconds at unit speed) over runs that
        exited; NaN if none did.
    bias_bound : ndarray, shape ``(s,)``
        Bound on what the timed-out runs could still contribute to the mean (0 without timeouts).
    payoff : ndarray, shape ``(s, n_runs)``
        Payoff of every run.
    exit_label : ndarray of int, shape ``(s, n_runs)``
        ``k >= 1``: goal k; 0: obstacle (or edge); −1: timeout.
    """

    world: World
    method: str
    starts: NDArray[np.float64]
    n_runs: int
    estimate: NDArray[np.float64]
    stderr: NDArray[np.float64]
    ci: NDArray[np.float64]
    level: float
    probability: dict[str, NDArray[np.float64]]
    mean_exit_time: NDArray[np.float64]
    bias_bound: NDArray[np.float64]
    payoff: NDArray[np.float64]
    exit_label: NDArray[np.int64]

    def contains(self, values: ArrayLike) -> NDArray[np.bool_]:
        """Whether each value lies in its start's confidence interval, shape ``(s,)``."""
        v = np.asarray(values, dtype=float)
        return (self.ci[:, 0] <= v) & (v <= self.ci[:, 1])


# --------------------------------------------------------------------------- shared helpers
def _rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def _check_level(level: float) -> float:
    level = float(level)
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), e.g. 0.99; got {level!r}")
    return level


def _check_runs(n_runs: int) -> int:
    if int(n_runs) != n_runs or n_runs < 2:
        raise ValueError(f"n_runs must be an integer >= 2 (for a standard error); got {n_runs!r}")
    return int(n_runs)


def _params(solution: Solution, sigma, gamma):
    s = solution.sigma if sigma is None else sigma
    g = solution.gamma if gamma is None else gamma
    if s is None or g is None:
        raise ValueError(
            f"the {solution.planner} solution has no sigma/gamma; pass sigma=... and gamma=... "
            "(a harmonic solution is the sigma -> infinity limit)"
        )
    s, g = float(s), float(g)
    if not (np.isfinite(s) and s >= 0):
        raise ValueError(f"sigma must be finite and >= 0; got {s!r}")
    if not 0 < g <= 1:
        raise ValueError(f"gamma must be in (0, 1]; got {g!r}")
    return s, g


def _running(world: World, running_cost) -> NDArray[np.float64]:
    return world.check_running_cost(running_cost)  # the solvers' own rule: c >= 0, finite


def _summarise(world, method, starts, payoff, label, exit_time, tail, level):
    s, r = payoff.shape
    est = payoff.mean(axis=1)
    se = payoff.std(axis=1, ddof=1) / np.sqrt(r)
    z = float(ndtri(0.5 * (1 + level)))
    _, k = world.goal_labels()
    prob = {f"goal {i}": (label == i).mean(axis=1) for i in range(1, k + 1)}
    prob["obstacle"] = (label == _OBSTACLE).mean(axis=1)
    prob["timeout"] = (label == _TIMEOUT).mean(axis=1)
    exited = label != _TIMEOUT
    with np.errstate(invalid="ignore"):
        mean_t = np.where(exited, exit_time, 0.0).sum(axis=1) / exited.sum(axis=1)
    bias = np.where(label == _TIMEOUT, tail, 0.0).mean(axis=1)
    return MonteCarlo(
        world=world, method=method, starts=starts, n_runs=r, estimate=est, stderr=se,
        ci=np.stack([est - z * se, est + z * se], axis=1), level=level, probability=prob,
        mean_exit_time=mean_t, bias_bound=bias, payoff=payoff, exit_label=label,
    )


def _tail(world, lam, t, cmax_run):
    """What a run stopped at time t could still collect: γ^t (max|C| + max c / λ)."""
    cmax = max(abs(world.edge_cost), float(np.abs(world.cost[world.boundary]).max(initial=0.0)))
    disc = np.exp(-lam * t)
    extra = cmax_run / lam if lam > 0 else (np.inf if cmax_run > 0 else 0.0)
    return disc * (cmax + extra)


# --------------------------------------------------------------------------- the chain
def _neighbours(world: World) -> NDArray[np.int64]:
    """(size, 2n) flat neighbour index: column 2i = x − e_i, 2i+1 = x + e_i; ``size`` = the edge;
    the node itself where the move reflects."""
    shape = world.shape
    size = int(np.prod(shape))
    n = world.ndim
    idx = np.indices(shape).reshape(n, -1).T  # (size, n)
    me = np.arange(size)
    refl = world.reflecting.ravel()
    nb = np.empty((size, 2 * n), np.int64)
    for i in range(n):
        for k, sgn in enumerate((-1, 1)):
            j = idx.copy()
            j[:, i] += sgn
            if world.periodic[i]:
                j[:, i] %= shape[i]
                out = np.zeros(size, bool)
            else:
                out = (j[:, i] < 0) | (j[:, i] >= shape[i])
            jj = np.ravel_multi_index(tuple(np.where(out[:, None], 0, j).T), shape)
            col = np.where(out, me if world.edge_reflecting else size, jj)
            col = np.where(~out & refl[jj], me, col)
            nb[:, 2 * i + k] = col
    return nb


def _as_start_nodes(world: World, starts: ArrayLike) -> NDArray[np.int64]:
    s = np.asarray(starts, dtype=float)
    if s.ndim == 1:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != world.ndim:
        raise ValueError(
            f"starts must be node indices of shape (s, {world.ndim}) in axis order; got {s.shape}"
        )
    if not np.all(s == np.round(s)):
        raise ValueError(
            "simulate_chain starts at grid nodes: give integer node indices (axis order); use "
            "world.to_index and round, or simulate_sde for arbitrary points"
        )
    si = s.astype(np.int64)
    inside = np.all((si >= 0) & (si < np.asarray(world.shape)), axis=1)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise ValueError(f"start {i} = {tuple(si[i])} is outside the grid of shape {world.shape}")
    ob = world.obstacle[tuple(si.T)]
    if ob.any():
        i = int(np.flatnonzero(ob)[0])
        raise ValueError(
            f"start {i} = {tuple(si[i])} is an obstacle node; start the chain on a free node"
        )
    return si


def _chain_starts(world: World, starts, nodes, starts_index) -> NDArray[np.int64]:
    """Start nodes of the chain: world points → nearest nodes, or the deprecated index form."""
    old = nodes if nodes is not None else starts_index
    if old is not None:
        if starts is not None:
            raise TypeError("give the starts once: world points (starts) or nodes=, not both")
        import warnings

        warnings.warn("simulate_chain(nodes=...) / starts_index= (node indices) is deprecated; pass "
                      "world points as starts (World.to_world(index) converts)", DeprecationWarning,
                      stacklevel=3)
        return _as_start_nodes(world, old)
    if starts is None:
        raise TypeError("simulate_chain() needs starts (world points)")
    p = np.asarray(starts, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != world.ndim or not np.isfinite(p).all():
        raise ValueError(f"starts must be finite world points of shape (s, {world.ndim}); got "
                         f"{repr(starts)[:80]}")
    return _as_start_nodes(world, world.nearest_node(p))


def simulate_chain(
    solution: Solution,
    starts: ArrayLike | None = None,
    n_runs: int | None = None,
    seed: int | np.random.Generator | None = 0,
    *,
    nodes: ArrayLike | None = None,
    starts_index: ArrayLike | None = None,
    sigma: float | None = None,
    gamma: float | None = None,
    policy: ArrayLike | None = None,
    running_cost: float | ArrayLike | None = None,
    max_steps: int | None = None,
    level: float = 0.99,
) -> MonteCarlo:
    """Simulate the controlled Markov chain of eq. (7) exactly under a policy.

    Parameters
    ----------
    solution : Solution
        Gives the world, the policy (``solution.policy``), σ and γ.
    starts : array_like, shape ``(s, n)`` or ``(n,)``
        Start points in world coordinates ``(x, y, ...)``, metres, as for ``descend`` and
        ``simulate_sde``; the chain starts at each point's nearest node
        (:meth:`World.nearest_node`). A goal start exits at once with its cost.
    n_runs : int
        Runs per start (vectorised).
    seed : int or numpy.random.Generator
        Seed of the ``numpy`` generator (runs are reproducible).
    sigma, gamma : float, optional
        Override ``solution.sigma`` / ``solution.gamma`` (required for a harmonic solution).
    policy : array_like, shape ``(*world.shape, n)``, optional
        Unit controls in axis order to use instead of ``solution.policy``.
    running_cost : float or array of the world's shape, optional
        c(x) paid per unit time on free nodes (as in ``solve_hjb``); default 0.
    max_steps : int, optional
        Steps before a run is a timeout; default ``100·size + 10,000``.
    level : float
        Confidence level of the interval (default 0.99).
    nodes, starts_index : array_like of int, shape ``(s, n)``, deprecated
        Start **node indices** in axis order instead of ``starts`` (the form of hjbplan 0.1;
        kept one release with a DeprecationWarning).

    Returns
    -------
    MonteCarlo

    Examples
    --------
    >>> import numpy as np
    >>> from hjbplan.world import World
    >>> from hjbplan.result import Solution, Status
    >>> ob = np.zeros(5, bool); go = np.zeros(5, bool); go[4] = True
    >>> w = World(ob, go)
    >>> pol = np.where(w.free, 1.0, 0.0)[:, None]             # always move right
    >>> sol = Solution(w, "hjb", np.zeros(5), pol, 0, (), Status.CONVERGED, "hand",
    ...                sigma=0.0, gamma=0.5)
    >>> mc = simulate_chain(sol, [[1.0]], 10, seed=1)          # x = 1: 3 unit steps, −γ³
    >>> round(float(mc.estimate[0]), 12), float(mc.probability["goal 1"][0])
    (-0.125, 1.0)
    """
    world = solution.world
    si = _chain_starts(world, starts, nodes, starts_index)
    if n_runs is None:
        raise TypeError("simulate_chain() needs n_runs (runs per start)")
    sig, gam = _params(solution, sigma, gamma)
    n_runs = _check_runs(n_runs)
    level = _check_level(level)
    n = world.ndim
    pol = np.asarray(solution.policy if policy is None else policy, dtype=float)
    if pol.shape != world.shape + (n,):
        raise ValueError(f"policy must have shape {world.shape + (n,)}; got {pol.shape}")
    rng = _rng(seed)
    size = int(np.prod(world.shape))
    sp = world.spacing
    lam = -np.log(gam)
    c_run = _running(world, running_cost).ravel()
    if max_steps is None:
        max_steps = 100 * size + 10_000

    # per node: cumulative move probabilities, step time τ, terminal costs / labels (+ edge slot)
    u = pol.reshape(size, n)
    w = np.empty((size, 2 * n))
    w[:, 0::2] = 0.5 * sig**2 + sp * np.maximum(-u, 0.0)
    w[:, 1::2] = 0.5 * sig**2 + sp * np.maximum(u, 0.0)
    N = w.sum(axis=1)
    free = world.free.ravel()
    stuck = free & (N <= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cum = np.cumsum(w, axis=1) / N[:, None]
        tau = np.where(N > 0, sp**2 / N, np.inf)
    nb = _neighbours(world)
    absorbing = np.append(~free, True)
    cost = np.append(world.cost.ravel(), world.edge_cost)
    lab = np.append(world.goal_labels()[0].ravel().astype(np.int64), 0)

    start_flat = np.ravel_multi_index(tuple(si.T), world.shape)
    s = start_flat.size
    node = np.repeat(start_flat, n_runs)
    R = node.size
    t = np.zeros(R)
    acc = np.zeros(R)
    label = np.full(R, _TIMEOUT, np.int64)
    done = absorbing[node]
    label[done] = lab[node[done]]
    acc[done] = cost[node[done]]
    never = ~done & stuck[node]  # σ = 0 and u = 0: the run never moves, γ^∞ C = 0
    t[never] = np.inf
    alive = np.flatnonzero(~done & ~stuck[node])
    steps = 0
    while alive.size and steps < max_steps:
        steps += 1
        x = node[alive]
        if c_run.any():
            acc[alive] += np.exp(-lam * t[alive]) * c_run[x] * tau[x]
        t[alive] += tau[x]
        r = rng.random(alive.size)
        k = np.minimum((r[:, None] >= cum[x]).sum(axis=1), 2 * n - 1)
        y = nb[x, k]
        node[alive] = y  # y == size: the edge slot, absorbing
        hit = absorbing[y]
        if hit.any():
            j = alive[hit]
            yj = y[hit]
            acc[j] += np.exp(-lam * t[j]) * cost[yj]
            label[j] = lab[yj]
            alive = alive[~hit]
    timed_out = label == _TIMEOUT
    cmax = float(np.abs(c_run).max(initial=0.0))
    tail = _tail(world, lam, t, cmax)
    return _summarise(
        world, "chain", si.astype(float), acc.reshape(s, n_runs), label.reshape(s, n_runs),
        np.where(timed_out, np.nan, t).reshape(s, n_runs), tail.reshape(s, n_runs), level,
    )


# --------------------------------------------------------------------------- the SDE
@renamed_keywords(control="direction")
def simulate_sde(
    solution: Solution,
    starts_world: ArrayLike,
    n_runs: int,
    dt: float,
    seed: int | np.random.Generator | None = 0,
    *,
    sigma: float | None = None,
    gamma: float | None = None,
    direction: SDEDirection = "policy",
    running_cost: float | ArrayLike | None = None,
    max_time: float | None = None,
    level: float = 0.99,
) -> MonteCarlo:
    """Euler–Maruyama for ``dx = u dt + σ dw`` under the greedy control, from world points.

    Parameters
    ----------
    solution : Solution
        Gives the world, the policy / value, σ and γ.
    starts_world : array_like, shape ``(s, n)`` or ``(n,)``
        Start points ``(x, y, ...)`` in metres; their nearest node must not be an obstacle.
    n_runs : int
        Runs per start (vectorised).
    dt : float
        Time step (seconds at unit speed), > 0.
    seed : int or numpy.random.Generator
    sigma, gamma : float, optional
        Override ``solution.sigma`` / ``solution.gamma`` (required for a harmonic solution).
    direction : {"policy", "gradient"}
        ``u`` = the n-linearly interpolated ``solution.policy`` normalised to unit length, or the
        unit vector along ``−∇J`` of the interpolated value; ``u = 0`` where it vanishes.
    running_cost : float or array of the world's shape, optional
        c at the nearest node, paid per unit time; default 0.
    max_time : float, optional
        Time after which a run is a timeout; default ``4 · free cells · spacing``.
    level : float
        Confidence level of the interval (default 0.99).

    Returns
    -------
    MonteCarlo
    """
    world = solution.world
    sig, gam = _params(solution, sigma, gamma)
    n_runs = _check_runs(n_runs)
    level = _check_level(level)
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive time step; got {dt!r}")
    if direction not in ("policy", "gradient"):
        raise ValueError(f"direction must be 'policy' or 'gradient'; got {direction!r}")
    n = world.ndim
    sp = world.spacing
    shape = np.asarray(world.shape)
    per = np.asarray(world.periodic)
    p0 = np.asarray(starts_world, dtype=float)
    if p0.ndim == 1:
        p0 = p0[None, :]
    if p0.ndim != 2 or p0.shape[1] != n:
        raise ValueError(f"starts_world must have shape (s, {n}) (x, y, ...); got {p0.shape}")
    idx0 = world.to_index(p0)
    idx0 = np.where(per, np.mod(idx0 + 0.5, shape) - 0.5, idx0)
    near0 = world.nearest_node(p0)
    near0 = np.where(per, np.mod(near0, shape), near0)
    if not np.all((near0 >= 0) & (near0 < shape)):
        raise ValueError("a start lies off the map; give world points on the map")
    if world.obstacle[tuple(near0.T)].any():
        i = int(np.flatnonzero(world.obstacle[tuple(near0.T)])[0])
        raise ValueError(f"start {i} at {tuple(p0[i])} lies in an obstacle cell; move it")
    if max_time is None:
        max_time = 4.0 * int(world.free.sum()) * sp
    max_steps = int(np.ceil(float(max_time) / dt))
    rng = _rng(seed)
    lam = -np.log(gam)
    c_run = _running(world, running_cost)
    refl = world.reflecting
    labels = world.goal_labels()[0]
    value = np.asarray(solution.value, dtype=float)
    pol = np.asarray(solution.policy, dtype=float)

    def drift(q):
        if direction == "policy":
            v = interpolate(pol, q, fill=0.0, periodic=world.periodic)
        else:
            _, g = interpolate_gradient(value, q, fill=world.edge_cost, periodic=world.periodic)
            v = -g
        nv = np.linalg.norm(v, axis=1)
        ok = nv > 1e-12
        return np.where(ok[:, None], v / np.where(ok, nv, 1.0)[:, None], 0.0)

    s = p0.shape[0]
    q = np.repeat(idx0, n_runs, axis=0)
    R = q.shape[0]
    t = np.zeros(R)
    acc = np.zeros(R)
    label = np.full(R, _TIMEOUT, np.int64)
    start_goal = world.goal[tuple(np.repeat(near0, n_runs, axis=0).T)]
    g0 = np.flatnonzero(start_goal)
    gn = np.repeat(near0, n_runs, axis=0)[g0]
    acc[g0] = world.cost[tuple(gn.T)]
    label[g0] = labels[tuple(gn.T)]
    alive = np.flatnonzero(~start_goal)
    scale = np.sqrt(dt) * sig / sp
    steps = 0
    while alive.size and steps < max_steps:
        steps += 1
        qa = q[alive]
        if c_run.any():
            na = _nearest(qa).astype(np.int64)
            acc[alive] += np.exp(-lam * t[alive]) * c_run[tuple(na.T)] * dt
        qn = qa + drift(qa) * (dt / sp) + scale * rng.standard_normal(qa.shape)
        qn = np.where(per, np.mod(qn + 0.5, shape) - 0.5, qn)
        t[alive] += dt
        near = _nearest(qn).astype(np.int64)
        off = ~np.all((near >= 0) & (near < shape), axis=1)
        safe = np.where(off[:, None], 0, near)
        ob = world.obstacle[tuple(safe.T)] & ~off
        go = world.goal[tuple(safe.T)] & ~off
        stay = (off & world.edge_reflecting) | (ob & refl[tuple(safe.T)])
        q[alive] = np.where(stay[:, None], qa, qn)
        exit_edge = off & ~stay
        exit_bnd = (ob | go) & ~stay
        ex = exit_edge | exit_bnd
        if ex.any():
            j = alive[ex]
            c = np.where(exit_edge[ex], world.edge_cost, world.cost[tuple(safe[ex].T)])
            acc[j] += np.exp(-lam * t[j]) * c
            label[j] = np.where(exit_edge[ex], _OBSTACLE, labels[tuple(safe[ex].T)])
            alive = alive[~ex]
    timed_out = label == _TIMEOUT
    tail = _tail(world, lam, t, float(np.abs(c_run).max(initial=0.0)))
    return _summarise(
        world, "sde", p0, acc.reshape(s, n_runs), label.reshape(s, n_runs),
        np.where(timed_out, np.nan, t).reshape(s, n_runs), tail.reshape(s, n_runs), level,
    )

"""General dynamics steered by a value function: the corollary of section III.

For a vehicle ``ṡ = f(s, u)`` with running cost ``c(s, u) ≥ 0`` and a computed field J over
positions (harmonic Φ or an optimal-control J_σ), the controller is

    u*(s) = argmin_{u ∈ U} { c(s, u) + ∇J(p(s)) · f_p(s, u) }                         (corollary)

over a finite control set U, where ``p(s)`` is the position part of the state (the coordinates the
field lives on) and ``f_p`` its rate of change. With c = 0 and a unit-speed holonomic point this
is the paper's θ* = direction of −∇J (eq. 4). A non-zero c can block the vehicle: where
``c(s, u) > −∇J·f_p`` for every moving control the cheapest control is to stop (the paper's
footnote) — outcome ``STALLED``.

Controls that act on state the field does not see (a car's turn rate changes its heading, not its
position) leave the first-order Hamiltonian tied. The controller therefore evaluates it over a
short **horizon** h (default for the car: one cell at top speed):

    u*(s) = argmin_u { h·c(s, u) + J(p(Φ_h(s, u))) − J(p(s)) },

``Φ_h`` the flow of the dynamics with u held for time h. As h → 0 this is h times the
corollary's bracket plus O(h²), the term that breaks the tie in favour of turning towards −∇J.
``horizon=0`` uses the bracket with the interpolated gradient exactly.

Outcome labels are those of :mod:`hjbplan.paths.trajectory` (:class:`~hjbplan.paths.trajectory.Outcome`):
``"goal k"`` when the position enters a cell of goal component k (cells: nodes' nearest-node
boxes, components from :meth:`World.goal_labels`), ``"obstacle"`` when it enters an obstacle cell
or leaves the map on a non-periodic axis, ``"stalled"`` when two consecutive time windows are idle
(net displacement below ``stall_radius``, or no decrease of J: stopped or circling),
``"max_length"`` when time runs out.

Built in: :class:`HolonomicPoint` (any dimension; unit directions, optional stop) and
:class:`UnicycleCar` (x, y, heading; bounded turn rate; forward speed in a range).
User dynamics: subclass :class:`Dynamics` or use :class:`CustomDynamics` with callables.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..result import Solution
from ..world import World
from .interpolate import cell_corners, interpolate, interpolate_gradient, unresolved_axes
from .outcome import Outcome, OutcomeLabels

__all__ = [
    "Dynamics",
    "HolonomicPoint",
    "UnicycleCar",
    "CustomDynamics",
    "VehicleTrajectories",
    "best_controls",
    "simulate",
]


class Dynamics:
    """A controlled vehicle ``ṡ = f(s, u)`` with a finite control set and running cost c(s, u).

    Subclasses set ``controls`` (k, p) and ``state_dim``, ``position_dim`` and implement
    :meth:`f`; they may override :meth:`cost` (default 0), :meth:`position` (default: the first
    ``position_dim`` state components, in world coordinate order ``(x, y, ...)``), :meth:`flow`
    (default: RK4 with the control held) and :meth:`max_speed`.
    """

    controls: NDArray[np.float64]
    state_dim: int
    position_dim: int

    def f(self, state: NDArray[np.float64], control: NDArray[np.float64]) -> NDArray[np.float64]:
        """State derivative, ``state (m, d)``, ``control (m, p)`` → ``(m, d)``."""
        raise NotImplementedError

    def cost(self, state: NDArray[np.float64], control: NDArray[np.float64]) -> NDArray[np.float64]:
        """Running cost c(s, u) ≥ 0 per unit time, ``(m, d)``, ``(m, p)`` → ``(m,)``. Default 0."""
        return np.zeros(state.shape[0])

    def position(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """World point of each state, ``(m, d)`` → ``(m, position_dim)``."""
        return state[:, : self.position_dim]

    def max_speed(self) -> float:
        """Upper bound of |d position/dt| over the control set (sets the default time step)."""
        raise NotImplementedError

    def flow(self, state: NDArray[np.float64], control: NDArray[np.float64],
             dt: float) -> NDArray[np.float64]:
        """State after time ``dt`` with the control held (classical RK4)."""
        k1 = self.f(state, control)
        k2 = self.f(state + 0.5 * dt * k1, control)
        k3 = self.f(state + 0.5 * dt * k2, control)
        k4 = self.f(state + dt * k3, control)
        return state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    def normalize(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """Wrap angles etc. after a step (default: unchanged)."""
        return state


def _check_controls(controls: ArrayLike) -> NDArray[np.float64]:
    u = np.asarray(controls, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.ndim != 2 or u.shape[0] == 0 or not np.all(np.isfinite(u)):
        raise ValueError(f"controls must be a finite (k, p) array with k >= 1; got shape {u.shape}")
    return u


class HolonomicPoint(Dynamics):
    """The paper's vehicle: ``ẋ = v·u`` with u a unit vector, in any dimension n.

    Parameters
    ----------
    ndim : int
        Dimension of the position (2 for a map, 3 for a building).
    speed : float
        Speed in metres per second (> 0).
    directions : int
        2-D: number of equally spaced headings (default 64). n-D: the 2n axis directions and the
        2^n diagonals (``directions`` is ignored).
    allow_stop : bool
        Include the zero control (stay). It is what a running cost can make optimal.
    cost_per_distance : float
        ``c(s, u) = cost_per_distance · |ẋ| + cost_per_time`` (both ≥ 0).
    cost_per_time : float
    """

    def __init__(self, ndim: int = 2, *, speed: float = 1.0, directions: int = 64,
                 allow_stop: bool = True, cost_per_distance: float = 0.0, cost_per_time: float = 0.0):
        if int(ndim) < 1:
            raise ValueError(f"ndim must be >= 1; got {ndim!r}")
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive number; got {speed!r}")
        if cost_per_distance < 0 or cost_per_time < 0:
            raise ValueError("running costs must be >= 0")
        n = int(ndim)
        if n == 2:
            if int(directions) < 4:
                raise ValueError(f"directions must be >= 4; got {directions!r}")
            a = 2 * np.pi * np.arange(int(directions)) / int(directions)
            dirs = np.stack([np.cos(a), np.sin(a)], axis=1)
        else:
            eye = np.eye(n)
            diag = np.array(np.meshgrid(*[[-1.0, 1.0]] * n)).reshape(n, -1).T / np.sqrt(n)
            dirs = np.concatenate([eye, -eye, diag]) if n > 1 else np.concatenate([eye, -eye])
        if allow_stop:
            dirs = np.concatenate([dirs, np.zeros((1, n))])
        self.controls = dirs
        self.state_dim = self.position_dim = n
        self.speed = float(speed)
        self.cost_per_distance = float(cost_per_distance)
        self.cost_per_time = float(cost_per_time)

    def f(self, state, control):
        return self.speed * control

    def cost(self, state, control):
        return self.cost_per_distance * self.speed * np.linalg.norm(control, axis=1) + self.cost_per_time

    def max_speed(self):
        return self.speed

    def flow(self, state, control, dt):
        return state + dt * self.speed * control


class UnicycleCar(Dynamics):
    """A Dubins-like car: state ``(x, y, θ)``, ``ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω``.

    Parameters
    ----------
    speed : (float, float)
        Forward speed range ``[v_min, v_max]`` in m/s, ``0 <= v_min <= v_max``, ``v_max > 0``
        (``v_min > 0``: a Dubins car that cannot stop; minimum turning radius ``v_min/ω_max``).
    max_turn_rate : float
        ``|ω| <= max_turn_rate`` in rad/s.
    n_speeds, n_turns : int
        Control set: ``n_speeds`` speeds × ``n_turns`` turn rates, evenly spaced (n_turns odd keeps
        ω = 0).
    cost_per_distance, cost_per_time, cost_per_turn : float
        ``c = cost_per_distance·v + cost_per_time + cost_per_turn·|ω|`` (all ≥ 0).
    """

    def __init__(self, *, speed: tuple[float, float] = (0.2, 1.0), max_turn_rate: float = 1.5,
                 n_speeds: int = 3, n_turns: int = 7, cost_per_distance: float = 0.0,
                 cost_per_time: float = 0.0, cost_per_turn: float = 0.0):
        vmin, vmax = (float(v) for v in speed)
        if not (0 <= vmin <= vmax and vmax > 0 and np.isfinite(vmax)):
            raise ValueError(
                f"speed must be (v_min, v_max) with 0 <= v_min <= v_max, v_max > 0; got {speed!r}")
        if not (np.isfinite(max_turn_rate) and max_turn_rate > 0):
            raise ValueError(f"max_turn_rate must be a positive number; got {max_turn_rate!r}")
        if int(n_speeds) < 1 or int(n_turns) < 2:
            raise ValueError("need n_speeds >= 1 and n_turns >= 2")
        if min(cost_per_distance, cost_per_time, cost_per_turn) < 0:
            raise ValueError("running costs must be >= 0")
        v = np.linspace(vmin, vmax, int(n_speeds)) if n_speeds > 1 else np.array([vmax])
        w = np.linspace(-max_turn_rate, max_turn_rate, int(n_turns))
        vv, ww = np.meshgrid(v, w, indexing="ij")
        self.controls = np.stack([vv.ravel(), ww.ravel()], axis=1)
        self.state_dim, self.position_dim = 3, 2
        self.speed_range = (vmin, vmax)
        self.max_turn_rate = float(max_turn_rate)
        self.cost_per_distance = float(cost_per_distance)
        self.cost_per_time = float(cost_per_time)
        self.cost_per_turn = float(cost_per_turn)

    @property
    def turning_radius(self) -> float:
        """Smallest turning radius ``v_min / ω_max`` in metres (0 if it can stop and turn)."""
        return self.speed_range[0] / self.max_turn_rate

    def f(self, state, control):
        v, w = control[:, 0], control[:, 1]
        th = state[:, 2]
        return np.stack([v * np.cos(th), v * np.sin(th), w], axis=1)

    def cost(self, state, control):
        return (self.cost_per_distance * control[:, 0] + self.cost_per_time
                + self.cost_per_turn * np.abs(control[:, 1]))

    def max_speed(self):
        return self.speed_range[1]

    def flow(self, state, control, dt):
        """Exact arc: straight where ω = 0, a circle of radius v/ω otherwise."""
        x, y, th = state[:, 0], state[:, 1], state[:, 2]
        v, w = control[:, 0], control[:, 1]
        wdt = w * dt
        small = np.abs(wdt) < 1e-9
        # sinc-like forms that are exact and stable near ω = 0
        safe = np.where(small, 1.0, wdt)
        a = np.where(small, 1.0 - wdt**2 / 6.0, np.sin(safe) / safe)
        b = np.where(small, wdt / 2.0, (1.0 - np.cos(safe)) / safe)
        dist = v * dt
        c, s = np.cos(th), np.sin(th)
        nx = x + dist * (a * c - b * s)
        ny = y + dist * (a * s + b * c)
        return np.stack([nx, ny, th + wdt], axis=1)

    def normalize(self, state):
        out = state.copy()
        out[:, 2] = np.mod(out[:, 2] + np.pi, 2 * np.pi) - np.pi
        return out


class CustomDynamics(Dynamics):
    """Dynamics from user callables.

    Parameters
    ----------
    f : callable ``(state (m, d), control (m, p)) -> (m, d)``
    controls : array (k, p)
        The finite control set U.
    position_dim : int
        The first ``position_dim`` state components are the position (world order x, y, ...).
    max_speed : float
        Bound of the position's speed (sets the default time step).
    cost : callable ``(state, control) -> (m,)``, optional
        Running cost c(s, u) ≥ 0 (default 0).
    """

    def __init__(self, f: Callable, controls: ArrayLike, *, position_dim: int, max_speed: float,
                 cost: Callable | None = None, state_dim: int | None = None):
        self._f, self._c = f, cost
        self.controls = _check_controls(controls)
        self.position_dim = int(position_dim)
        self.state_dim = int(state_dim) if state_dim is not None else self.position_dim
        if not (np.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be a positive number; got {max_speed!r}")
        self._vmax = float(max_speed)

    def f(self, state, control):
        return np.asarray(self._f(state, control), dtype=float)

    def cost(self, state, control):
        if self._c is None:
            return np.zeros(state.shape[0])
        return np.asarray(self._c(state, control), dtype=float)

    def max_speed(self):
        return self._vmax


# --------------------------------------------------------------------------- the field
class _Field:
    """Interpolated J (and gradient) over positions, with flat-cell detection."""

    def __init__(self, world: World, value, policy, flat_rtol: float):
        self.world = world
        self.value = value
        self.policy = policy
        self.edge = world.edge_cost
        self.rtol = flat_rtol

    def idx(self, pos):
        return self.world.to_index(pos)

    def value_at(self, pos):
        return interpolate(self.value, self.idx(pos), fill=self.edge, periodic=self.world.periodic)

    def grad_at(self, pos):
        """Gradient per metre in world order, and whether the cell is flat (|∇J| unresolved)."""
        idx = self.idx(pos)
        _, g = interpolate_gradient(self.value, idx, fill=self.edge, periodic=self.world.periodic)
        corners, _ = cell_corners(self.value, idx, fill=self.edge, periodic=self.world.periodic)
        flat = unresolved_axes(corners, self.rtol).all(axis=1)
        return g[:, ::-1] / self.world.spacing, flat

    def policy_at(self, pos):
        if self.policy is None:
            return np.zeros(pos.shape)
        p = interpolate(self.policy, self.idx(pos), fill=0.0, periodic=self.world.periodic)
        return p[:, ::-1]


def _field_from(source, world, policy):
    if isinstance(source, Solution):
        if world is not None and world is not source.world:
            raise ValueError("world differs from the solution's world; pass one or the other")
        return source.world, np.asarray(source.value, float), (
            source.policy if policy is None else np.asarray(policy, float))
    if world is None:
        raise ValueError("a plain array field needs world=...; or pass a Solution")
    value = np.asarray(source, dtype=float)
    if value.shape != world.shape:
        raise ValueError(f"the field must have the world's shape {world.shape}; got {value.shape}")
    return world, value, None if policy is None else np.asarray(policy, float)


def best_controls(
    dynamics: Dynamics,
    source: Solution | ArrayLike,
    states: ArrayLike,
    *,
    world: World | None = None,
    horizon: float | None = None,
    flat_rtol: float = 1e-12,
) -> NDArray[np.int64]:
    """Index into ``dynamics.controls`` of the minimising control for each state.

    ``horizon = 0``: ``argmin_u c(s, u) + ∇J(p(s))·f_p(s, u)`` with the n-linear gradient;
    ``horizon = h > 0``: ``argmin_u h·c(s, u) + J(p(Φ_h(s, u)))`` (see the module docs).
    Where the cell's values are flat (|∇J| unresolved), ``−∇J`` is replaced by the interpolated
    policy direction (arrays without a policy: every control ties, the first wins). Ties go to the
    first control in the set.
    """
    world, value, policy = _field_from(source, world, None)
    s = np.atleast_2d(np.asarray(states, dtype=float))
    fld = _Field(world, value, policy, flat_rtol)
    return _choose(dynamics, fld, s, _horizon(dynamics, world, horizon))


def _horizon(dynamics, world, horizon):
    if horizon is None:
        return world.spacing / dynamics.max_speed() if isinstance(dynamics, UnicycleCar) else 0.0
    h = float(horizon)
    if not (np.isfinite(h) and h >= 0):
        raise ValueError(f"horizon must be a number >= 0 (seconds); got {horizon!r}")
    return h


def _choose(dyn: Dynamics, fld: _Field, s: NDArray, h: float) -> NDArray[np.int64]:
    m = s.shape[0]
    U = dyn.controls
    k = U.shape[0]
    S = np.repeat(s, k, axis=0)
    Uk = np.tile(U, (m, 1))
    c = dyn.cost(S, Uk).reshape(m, k)
    p0 = dyn.position(s)
    g, flat = fld.grad_at(p0)
    pol = fld.policy_at(p0)
    if h > 0:
        p1 = dyn.position(dyn.flow(S, Uk, h))
        J1 = fld.value_at(p1).reshape(m, k)
        J0 = fld.value_at(p0)
        score = h * c + (J1 - J0[:, None])
        # flat cells: the policy direction stands in for −∇J (scale: |∇J| ~ 0 there)
        disp = (p1 - np.repeat(p0, k, axis=0)).reshape(m, k, -1)
        alt = h * c - np.einsum("mkn,mn->mk", disp, pol) * 1e-300
        score = np.where(flat[:, None], alt, score)
    else:
        fp = dyn.f(S, Uk)[:, : dyn.position_dim].reshape(m, k, -1)
        grad = np.where(flat[:, None], -pol * 1e-300, g)
        score = c + np.einsum("mkn,mn->mk", fp, grad)
    return np.argmin(score, axis=1)


# --------------------------------------------------------------------------- simulation
@dataclass(frozen=True, eq=False)
class VehicleTrajectories(OutcomeLabels):
    """Simulated vehicle runs (result of :func:`simulate`).

    Attributes
    ----------
    world : World
    states : tuple of ndarray, each ``(k_i, d)``
        States along each run, start first (world coordinates, metres; angles in radians).
    points : tuple of ndarray, each ``(k_i, n)``
        Positions along each run (world order x, y, ...).
    controls : tuple of ndarray, each ``(k_i - 1, p)``
        Control applied on each step.
    time : ndarray (m,)
        Duration of each run in seconds.
    length : ndarray (m,)
        Path length of the position in metres.
    outcome : tuple of Outcome
    goal : int ndarray (m,)
        Goal component reached (1..K), 0 if none.
    """

    world: World
    states: tuple[NDArray[np.float64], ...]
    points: tuple[NDArray[np.float64], ...]
    controls: tuple[NDArray[np.float64], ...]
    time: NDArray[np.float64]
    length: NDArray[np.float64]
    outcome: tuple[Outcome, ...]
    goal: NDArray[np.int64]


def _cell_kind(world: World, labels, pos):
    """0 free, 1 obstacle/off-map, 2 goal; and the goal label, for world points (m, n)."""
    idx = world.nearest_node(pos)
    shape = np.asarray(world.shape)
    per = np.asarray(world.periodic)
    idx = np.where(per, np.mod(idx, shape), idx)
    inside = np.all((idx >= 0) & (idx < shape), axis=1)
    safe = tuple(np.where(inside[:, None], idx, 0).T)
    kind = np.where(~inside, 1, np.where(world.obstacle[safe], 1, np.where(world.goal[safe], 2, 0)))
    lab = np.where(kind == 2, labels[safe], 0)
    return kind, lab


def simulate(
    dynamics: Dynamics,
    source: Solution | ArrayLike,
    starts: ArrayLike,
    *,
    world: World | None = None,
    dt: float | None = None,
    max_time: float | None = None,
    horizon: float | None = None,
    stall_window: float | None = None,
    stall_radius: float | None = None,
    flat_rtol: float = 1e-12,
) -> VehicleTrajectories:
    """Drive ``dynamics`` from each start with the controller of the module docs.

    Parameters
    ----------
    dynamics : Dynamics
    source : Solution or array of the world's shape
        Any computed field (harmonic Φ, J_σ); a Solution also gives the policy used where the
        field is flat.
    starts : array (m, d) or (d,)
        Initial states (position first, world coordinates in metres; the car: x, y, heading).
    world : World, optional
        Needed when ``source`` is a plain array. The position dimension must equal ``world.ndim``.
    dt : float, optional
        Time step in seconds; default ``spacing / (4 · max_speed)`` (a quarter cell per step).
    max_time : float, optional
        Longest run; default ``4 · (free cells + sum(shape)) · spacing / max_speed``.
    horizon : float, optional
        Look-ahead of the controller in seconds (see the module docs); default 0 for points and
        one cell at top speed for the car.
    stall_window, stall_radius : float, optional
        A window of ``stall_window`` seconds (default ``8·spacing/max_speed``) is idle when the
        net displacement over it is below ``stall_radius`` metres (default ``spacing``) or, where
        the field is resolved, J did not decrease over it (circling). Two idle windows in a row
        end the run as stalled.
    flat_rtol : float
        Relative spread of a cell's corner values below which |∇J| counts as unresolved.

    Returns
    -------
    VehicleTrajectories
    """
    if not isinstance(dynamics, Dynamics):
        raise TypeError(f"dynamics must be a hjbplan.paths.dynamics.Dynamics; got {type(dynamics).__name__}")
    world, value, policy = _field_from(source, world, None)
    if dynamics.position_dim != world.ndim:
        raise ValueError(
            f"the vehicle's position has {dynamics.position_dim} coordinates but the field is "
            f"{world.ndim}-D; use a vehicle of matching dimension"
        )
    if np.isnan(value[world.free]).any():
        raise ValueError("the field is NaN on some free node; simulate on a complete value function")
    s = np.atleast_2d(np.asarray(starts, dtype=float))
    if s.ndim != 2 or s.shape[1] != dynamics.state_dim or not np.all(np.isfinite(s)):
        raise ValueError(
            f"starts must be finite states of shape (m, {dynamics.state_dim}); got {s.shape}")
    vmax = dynamics.max_speed()
    sp = world.spacing
    dt = sp / (4 * vmax) if dt is None else float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds; got {dt!r}")
    if dt * vmax > sp:
        raise ValueError(f"dt·max_speed = {dt * vmax:g} m exceeds one cell ({sp:g} m); lower dt")
    if max_time is None:
        max_time = 4 * (int(world.free.sum()) + int(sum(world.shape))) * sp / vmax
    h = _horizon(dynamics, world, horizon)
    win = 8 * sp / vmax if stall_window is None else float(stall_window)
    rad = sp if stall_radius is None else float(stall_radius)
    labels = world.goal_labels()[0]
    kind0, lab0 = _cell_kind(world, labels, dynamics.position(s))
    if (kind0 == 1).any():
        i = int(np.flatnonzero(kind0 == 1)[0])
        raise ValueError(f"start {i} at {tuple(float(v) for v in s[i])} is in an obstacle cell "
                         "or off the map; move the starts into free space")
    fld = _Field(world, value, policy, flat_rtol)
    m = s.shape[0]
    code = {o: i for i, o in enumerate(Outcome)}
    order = list(Outcome)
    outcome = np.full(m, -1)
    goal = np.zeros(m, np.int64)
    outcome[kind0 == 2] = code[Outcome.GOAL]
    goal[kind0 == 2] = lab0[kind0 == 2]
    t = np.zeros(m)
    length = np.zeros(m)
    hist_s = [[row.copy()] for row in s]
    hist_u: list[list] = [[] for _ in range(m)]
    ck_pos = dynamics.position(s).copy()
    ck_J = fld.value_at(ck_pos)
    ck_t = np.zeros(m)
    idle_prev = np.zeros(m, bool)
    shape = np.asarray(world.shape, float)
    per = np.asarray(world.periodic)[::-1]  # world order
    period = (shape * sp)[::-1]
    state = s.copy()
    n_steps = int(np.ceil(max_time / dt))
    for _ in range(n_steps):
        act = np.flatnonzero(outcome < 0)
        if act.size == 0:
            break
        sa = state[act]
        k = _choose(dynamics, fld, sa, h)
        u = dynamics.controls[k]
        new = dynamics.normalize(dynamics.flow(sa, u, dt))
        p0, p1 = dynamics.position(sa), dynamics.position(new)
        mid = dynamics.position(dynamics.flow(sa, u, 0.5 * dt))
        km, lm = _cell_kind(world, labels, mid)
        k1, l1 = _cell_kind(world, labels, p1)
        kind = np.where(km != 0, km, k1)
        lab = np.where(km != 0, lm, l1)
        # wrap periodic position coordinates back onto the map
        origin = np.asarray(world.origin)
        p1w = np.where(per, origin - 0.5 * sp + np.mod(p1 - origin + 0.5 * sp, period), p1)
        new[:, : dynamics.position_dim] = p1w
        step_len = np.linalg.norm(np.where(per, (p1 - p0) - period * np.round((p1 - p0) / period),
                                           p1 - p0), axis=1)
        state[act] = new
        t[act] += dt
        length[act] += step_len
        for j, i in enumerate(act):
            hist_s[i].append(new[j].copy())
            hist_u[i].append(u[j].copy())
        outcome[act[kind == 1]] = code[Outcome.OBSTACLE]
        g = kind == 2
        outcome[act[g]] = code[Outcome.GOAL]
        goal[act[g]] = lab[g]
        # stall windows
        run = act[(kind == 0)]
        due = run[t[run] - ck_t[run] >= win - 1e-12]
        if due.size:
            pos = dynamics.position(state[due])
            d = pos - ck_pos[due]
            d = np.where(per, d - period * np.round(d / period), d)
            Jn = fld.value_at(pos)
            _, flat = fld.grad_at(pos)
            idle = (np.linalg.norm(d, axis=1) < rad) | (~flat & ~(Jn < ck_J[due]))
            outcome[due[idle & idle_prev[due]]] = code[Outcome.STALLED]
            idle_prev[due] = idle
            ck_pos[due], ck_J[due], ck_t[due] = pos, Jn, t[due]
    outcome[outcome < 0] = code[Outcome.MAX_LENGTH]
    states = tuple(np.array(hs) for hs in hist_s)
    return VehicleTrajectories(
        world=world,
        states=states,
        points=tuple(st[:, : dynamics.position_dim] for st in states),
        controls=tuple(np.array(hu).reshape(len(hu), dynamics.controls.shape[1]) for hu in hist_u),
        time=t,
        length=length,
        outcome=tuple(order[int(c)] for c in outcome),
        goal=goal,
    )

"""Control rules and the Bellman operator of eq. (8), in difference form.

All functions work on the neighbour differences ``d[k, j] = J(nb_j) − J(x_k)`` of the m free
nodes (neighbour order of :mod:`hjbplan.stencil`: column ``2i`` is ``x − e_i``, ``2i+1`` is
``x + e_i``), so that nothing is lost to round-off at large σ.

The chain (eq. 7, n-D form): for a unit control ``u`` (axis order),
``w(±e_i) = σ²/2 + δ·max(±u_i, 0)``, ``N = δ·Σ|u_i| + n·σ²``, ``τ = δ²/N``, and the Bellman
right-hand side with running cost c and λ = −ln γ is

    (BJ)(x) = c(x)·τ + e^(−λτ) · Σ_j (w_j/N) J(nb_j)
    (BJ)(x) − J(x) = c·τ + expm1(−λτ)·J(x) + e^(−λτ) · Σ_j w_j d_j / N.

Two rules choose ``u`` at each node:

* ``"paper"``: the steepest-descent direction of the piecewise-linear interpolation of J, i.e.
  upwind one-sided differences per axis: along axis i take the lower neighbour, slope
  ``g_i = max(J(x) − min(J(x ± e_i)), 0)/δ`` and ``u = ±g/|g|`` (eq. 8 as the paper states it). At a
  node where no neighbour is lower, ``u`` is the unit vector towards the least-uphill neighbour.
  Ties between ``x + e_i`` and ``x − e_i`` go to ``+e_i``.
* ``"exact"``: ``u`` minimises the right-hand side above over the unit sphere. Since τ depends on
  ``u``, this is not the gradient direction even at σ = 0. Writing ``a_i`` for the smaller of the
  two differences along axis i, the objective depends on ``u`` only through ``s = Σ u_i`` and
  ``t = Σ u_i a_i`` (u_i ≥ 0 towards the lower neighbour), is increasing in t, and its KKT points
  are ``u ∝ (c − a)^+`` for a scalar c: a one-parameter family. In 2-D that is the angle
  θ ∈ [0, π/4] from the lower axis, minimised by a coarse scan plus safeguarded Newton steps with
  analytic derivatives; in other dimensions by golden-section search over c.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .params import ChainParams

__all__ = [
    "ChainParams",
    "evaluation_system",
    "ControlRule",
    "paper_control",
    "exact_control",
    "chain_weights",
    "bellman_rhs",
    "bellman_increment",
    "improve",
]

ControlRule = Literal["paper", "exact"]


def _lower_neighbours(d: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Per axis: the smaller difference ``a`` (m, n) and the sign ±1 of its direction."""
    dm, dp = d[:, 0::2], d[:, 1::2]
    plus = dp <= dm
    return np.where(plus, dp, dm), np.where(plus, 1.0, -1.0)


def paper_control(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """The paper's rule: unit steepest-descent direction from upwind differences, shape (m, n)."""
    a, sign = _lower_neighbours(d)
    g = np.maximum(-a, 0.0)
    norm = np.sqrt(np.einsum("ij,ij->i", g, g))
    u = np.zeros_like(a)
    ok = norm > 0
    u[ok] = sign[ok] * g[ok] / norm[ok, None]
    if not ok.all():
        rows = np.flatnonzero(~ok)
        k = np.argmin(a[rows], axis=1)
        u[rows, k] = sign[rows, k]
    return u


def chain_weights(
    u: NDArray[np.float64], sigma: float, spacing: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Advective parts ``adv`` (m, 2n) of the weights of eq. (7) and their total ``N`` (m,).

    The full weights are ``w = σ²/2 + adv`` with ``adv(±e_i) = δ·max(±u_i, 0)``; they are kept
    apart because at σ = 10⁶ the sum ``σ²/2 + δ u`` cannot be split again without losing digits.
    """
    m, n = u.shape
    adv = np.empty((m, 2 * n))
    adv[:, 0::2] = spacing * np.maximum(-u, 0.0)
    adv[:, 1::2] = spacing * np.maximum(u, 0.0)
    N = n * sigma * sigma + spacing * np.abs(u).sum(axis=1)
    return adv, N


def evaluation_system(st, adv, N, sigma: float, lam: float, spacing: float, *,
                      weights: bool = True):
    """The chain's policy-evaluation matrix for fixed weights (eq. 7–8 in generator form).

    With ``w = σ²/2 + adv`` (m, 2n) and ``τ = δ²/N``: ``e1 = expm1(λτ)``, the diagonal
    ``N + N·e1 − Σ_{reflecting} w`` (formed without cancellation) and the weights ``W`` (m, 2n) to
    free neighbours (0 elsewhere; ``st`` the :class:`~hjbplan.stencil.Stencil`). Returns
    ``(w, e1, diag, W)``: the one copy used by policy evaluation and the goal-hitting measure.
    ``weights=False`` returns None for ``w``: then W is the only (m, 2n) array made (the
    reflecting self-weights are summed over the rows that have one).
    """
    tau = spacing**2 / N
    e1 = np.expm1(lam * tau)
    del tau
    W = 0.5 * sigma**2 + adv  # w, made W in place below
    diag = N + N * e1
    rows = np.flatnonzero(st.is_self.any(axis=1))
    if rows.size:
        diag[rows] -= np.where(st.is_self[rows], W[rows], 0.0).sum(axis=1)
    w = W.copy() if weights else None
    np.putmask(W, st.col < 0, 0.0)
    return w, e1, diag, W


def bellman_rhs(N, flow, J0, p: ChainParams):
    """``(BJ)(x) − J(x) = c·τ + expm1(−λτ)·J(x) + e^(−λτ)·flow/N`` with ``τ = δ²/N`` — the one
    copy of the Bellman right-hand side (eq. 8 in difference form), shape of ``N``.

    ``flow = Σ_j w_j d_j`` is the weighted sum of the neighbour differences. The exact rule's
    objectives below and the numba twin (:mod:`hjbplan.chain._sweep`) use this same arithmetic.
    """
    tau = p.spacing * p.spacing / N
    em1 = np.expm1(-p.lam * tau)
    return p.running_cost * tau + em1 * J0 + (1.0 + em1) * flow / N


def bellman_increment(
    d: NDArray[np.float64],
    J0: NDArray[np.float64],
    adv: NDArray[np.float64],
    N: NDArray[np.float64],
    p: ChainParams,
    dsum: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """``(BJ)(x) − J(x)`` for fixed weights (eq. 8 in difference form), shape (m,).

    ``dsum`` (m,) replaces ``d.sum(axis=1)`` in the diffusion term ``σ²/2 · Σ_j d_j`` (the
    deviation formulation passes the differences of U only, see :mod:`hjbplan.solvers.hjb`).
    """
    s = d.sum(axis=1) if dsum is None else dsum
    flow = 0.5 * p.sigma2 * s + np.einsum("ij,ij->i", adv, d)
    return bellman_rhs(N, flow, J0, p)


def _objective_2d(theta, dc1, dc2, L, J0, p: ChainParams, derivs=False):
    """G(θ) = BJ − J for u = (cos θ, sin θ) towards the lower neighbours (axis with dc1 first);
    with ``derivs``: ``(G, G', G'')``."""
    ct, st = np.cos(theta), np.sin(theta)
    dl = p.spacing
    N = 2.0 * p.sigma2 + dl * (ct + st)
    qt = L + dl * (dc1 * ct + dc2 * st)
    G = bellman_rhs(N, qt, J0, p)
    if not derivs:
        return G
    mm = p.lam * dl * dl
    h = p.running_cost * dl * dl
    E = np.exp(-mm / N)
    Np = dl * (ct - st)
    Npp = -dl * (ct + st)
    qp = dl * (-dc1 * st + dc2 * ct)
    qpp = -dl * (dc1 * ct + dc2 * st)
    N2 = N * N
    N3 = N2 * N
    Pp = J0 * E * mm / N2 - h / N2
    Ppp = J0 * E * (mm * mm / (N2 * N2) - 2.0 * mm / N3) + 2.0 * h / N3
    g1 = E * (mm / N3 - 1.0 / N2)
    g2 = E * (mm * mm / (N3 * N2) - 4.0 * mm / (N2 * N2) + 2.0 / N3)
    g0 = E / N
    F1 = Pp * Np + g1 * Np * qt + g0 * qp
    F2 = Ppp * Np * Np + Pp * Npp + g2 * Np * Np * qt + g1 * Npp * qt + 2.0 * g1 * Np * qp + g0 * qpp
    return G, F1, F2


def _exact_2d(d, J0, p: ChainParams, dsum):
    a, sign = _lower_neighbours(d)
    first = a[:, 0] <= a[:, 1]
    dc1 = np.where(first, a[:, 0], a[:, 1])
    dc2 = np.where(first, a[:, 1], a[:, 0])
    L = 0.5 * p.sigma2 * (d.sum(axis=1) if dsum is None else dsum)
    args = (dc1, dc2, L, J0, p)
    quarter = 0.25 * np.pi
    # coarse scan (5 angles) brackets the global minimum on [0, π/4]
    nscan = 5
    grid = np.linspace(0.0, quarter, nscan)
    Gs = np.stack([_objective_2d(np.full_like(dc1, t), *args) for t in grid])
    jbest = np.argmin(Gs, axis=0)
    h = grid[1] - grid[0]
    lo = np.maximum(grid[jbest] - h, 0.0)
    hi = np.minimum(grid[jbest] + h, quarter)
    theta = grid[jbest].copy()
    for _ in range(12):
        _, F1, F2 = _objective_2d(theta, *args, derivs=True)
        right = F1 > 0
        hi = np.where(right, theta, hi)
        lo = np.where(right, lo, theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = theta - F1 / F2
        ok = (F2 > 0) & (tn >= lo) & (tn <= hi)
        new = np.where(ok, tn, 0.5 * (lo + hi))
        if np.max(np.abs(new - theta)) < 1e-15:
            theta = new
            break
        theta = new
    # safeguard: keep the best of the Newton point, the scan's best and the paper's direction
    g = np.maximum(-np.stack([dc1, dc2], axis=1), 0.0)
    tpaper = np.where(g[:, 0] > 0, np.arctan2(g[:, 1], g[:, 0]), 0.0)
    cands = np.stack([theta, grid[jbest], tpaper])
    Gc = np.stack([_objective_2d(t, *args) for t in cands])
    theta = cands[np.argmin(Gc, axis=0), np.arange(theta.size)]
    u1, u2 = np.cos(theta), np.sin(theta)
    u = np.empty_like(a)
    u[:, 0] = np.where(first, u1, u2) * sign[:, 0]
    u[:, 1] = np.where(first, u2, u1) * sign[:, 1]
    return u


def _objective_family(uabs, a, L, J0, p: ChainParams):
    n = a.shape[1]
    N = n * p.sigma2 + p.spacing * uabs.sum(axis=1)
    q = L + p.spacing * np.einsum("ij,ij->i", uabs, a)
    return bellman_rhs(N, q, J0, p)


def _family(a, r, amin, spread):
    cc = amin + spread * r / (1.0 - r)
    v = np.maximum(cc[:, None] - a, 0.0)
    nv = np.sqrt(np.einsum("ij,ij->i", v, v))
    out = np.zeros_like(a)
    ok = nv > 0
    out[ok] = v[ok] / nv[ok, None]
    # c at the minimum itself: the pure axis
    if not ok.all():
        rows = np.flatnonzero(~ok)
        out[rows, np.argmin(a[rows], axis=1)] = 1.0
    return out


def _exact_nd(d, J0, p: ChainParams, dsum):
    a, sign = _lower_neighbours(d)
    m, n = a.shape
    if n == 1:
        return sign.copy()
    L = 0.5 * p.sigma2 * (d.sum(axis=1) if dsum is None else dsum)
    srt = np.sort(a, axis=1)
    # below the second-smallest a the family is the pure axis: start the search there
    a2 = srt[:, 1]
    spread = np.maximum(srt[:, -1] - srt[:, 0], 1e-300)
    f = lambda r: _objective_family(_family(a, r, a2, spread), a, L, J0, p)  # noqa: E731
    top = 1.0 - 1e-12
    scan = np.linspace(0.0, top, 17)
    Fs = np.stack([f(np.full(m, r)) for r in scan])
    j = np.argmin(Fs, axis=0)
    h = scan[1] - scan[0]
    lo = np.maximum(scan[j] - h, 0.0)
    hi = np.minimum(scan[j] + h, top)
    invphi = (np.sqrt(5.0) - 1.0) / 2.0
    x1 = hi - invphi * (hi - lo)
    x2 = lo + invphi * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(45):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + invphi * (hi - lo))
        x1n = np.where(left, hi - invphi * (hi - lo), x2)
        fnew = f(np.where(left, x1n, x2n))
        f1, f2 = np.where(left, fnew, f2), np.where(left, f1, fnew)
        x1, x2 = x1n, x2n
    cands = [_family(a, 0.5 * (lo + hi), a2, spread), _family(a, scan[j], a2, spread),
             _family(a, np.zeros(m), srt[:, 0], spread), np.abs(paper_control(d))]
    Gc = np.stack([_objective_family(u, a, L, J0, p) for u in cands])
    best = np.argmin(Gc, axis=0)
    uabs = np.stack(cands)[best, np.arange(m)]
    return uabs * sign


def exact_control(
    d: NDArray[np.float64],
    J0: NDArray[np.float64],
    p: ChainParams,
    dsum: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """The exact rule: unit ``u`` (m, n) minimising the Bellman right-hand side of eq. (8)."""
    c = np.broadcast_to(np.asarray(p.running_cost, dtype=float), J0.shape)
    p = ChainParams(p.sigma, p.lam, p.spacing, c)
    if d.shape[1] == 4:
        return _exact_2d(d, J0, p, dsum)
    return _exact_nd(d, J0, p, dsum)


def improve(
    d: NDArray[np.float64],
    J0: NDArray[np.float64],
    rule: ControlRule,
    p: ChainParams,
    dsum: NDArray[np.float64] | None = None,
):
    """Apply a control rule and evaluate the Bellman operator once.

    Parameters
    ----------
    d : ndarray, shape (m, 2n)
        Neighbour differences ``J(nb_j) − J(x)``.
    J0 : ndarray, shape (m,)
        J at the nodes.
    rule : {"paper", "exact"}
    p : ChainParams
        σ, λ, δ and the running cost.
    dsum : ndarray, shape (m,), optional
        Replaces ``d.sum(axis=1)`` in the diffusion term.

    Returns
    -------
    tuple
        ``(u, adv, N, inc)``: controls (m, n), advective weights (m, 2n), weight sums (m,)
        and ``BJ − J`` (m,).
    """
    if rule == "paper":
        u = paper_control(d)
    elif rule == "exact":
        u = exact_control(d, J0, p, dsum)
    else:  # pragma: no cover - validated by callers
        raise ValueError(f"control must be 'paper' or 'exact'; got {rule!r}")
    adv, N = chain_weights(u, p.sigma, p.spacing)
    inc = bellman_increment(d, J0, adv, N, p, dsum)
    return u, adv, N, inc

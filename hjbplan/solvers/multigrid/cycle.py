"""The cycle and the outer Krylov iterations of the multigrid solver.

Level numbering: 0 is the stencil-form operator (matrix-free), ``h.levels[ℓ-1]`` is level ℓ,
the last level is solved by sparse LU. ``h.aggs[ℓ]`` maps level ℓ to level ℓ+1.

**K-cycle** (Notay & Vassilevski 2008; the cycle of AGMG). Plain aggregation with piecewise
constant interpolation is a weak coarse space: a V-cycle needs ~30 iterations to 1e-10 on the
1020² maze and the count grows with size. The K-cycle solves each coarse problem (level ≥ 1)
with two steps of a Krylov method preconditioned by the cycle of the next level (GCR(2); for
symmetric operators the CG form of Notay), so each coarse correction is optimally scaled and
the iteration count stays flat with size, at the cost of two coarse visits per level (with 2ⁿ
coarsening the work stays bounded by ~2× a V-cycle in 2-D). The second step is skipped when the
first already reduced the coarse residual 4× (``_KCYCLE_T``); below ``KCYCLE_LEVELS`` the
levels get a plain over-corrected cycle.

The outer iteration is flexible conjugate residuals for symmetric operators (GCR truncated to
one previous direction: the K-cycle is a nonlinear preconditioner, so the new direction is
orthogonalised explicitly against the last, and each step minimises the residual norm that the
stopping test reads; against the flexible CG it replaced, one iteration fewer to 1e-10 on the
maze and room maps from 512² to 2048², the same count on the random and long-maze maps) and
right-preconditioned BiCGStab otherwise.
"""

from __future__ import annotations

import numpy as np

from hjbplan.result import Status

from .. import linalg
from .grid import RedBlackFine

__all__: list[str] = []

_KCYCLE_T = 0.25
#: Coarse levels solved by the two-step Krylov (K-cycle); deeper levels get one plain cycle with
#: Braess's over-correction (they hold < 1/16 of the unknowns; Krylov there only multiplies the
#: number of visits). Measured on the 1020² maze, harmonic, tol 1e-10: 15 iterations with K on
#: levels 1–2, 15 with K on every level, 19 on level 1 only, 31 with none.
KCYCLE_LEVELS = 2
OVERCORRECTION = 1.8


# ----------------------------------------------------------------------------- level operations
def _smooth_down_restrict(K, h, lvl, x, b, bc):
    """Coarse level ``lvl``: x = forward sweep from 0 on b, bc = Pᵀ(b − A x) (one kernel on an
    ELL or hybrid level, which gathers the residual behind its sweep; two on a CSR-only one)."""
    lv = h.levels[lvl - 1]
    if lv.ell is not None:
        ecol, ea, _, band = lv.ell
        if lv.over is None:
            K.ell_forward_zero_restrict(ecol, ea, band, lv.invdiag, x, b, h.aggs[lvl], bc)
        else:
            K.hyb_forward_zero_restrict(ecol, ea, band, *lv.over, lv.invdiag, x, b, h.aggs[lvl],
                                        bc)
        return
    K.gs_forward_zero(lv.indptr, lv.indices, lv.data, lv.invdiag, x, b)
    K.residual_restrict_agg(lv.indptr, lv.indices, lv.data, x, b, h.aggs[lvl], bc)


def _smooth_up(K, h, lvl, fine, x, b, y=None):
    """Backward sweep on x; with ``y`` also y = A x (fused: the Krylov iteration's product)."""
    if lvl == 0:
        diag, W, col, invdiag = fine
        if y is None:
            K.stencil_gs_backward(invdiag, W, col, x, b)
        else:
            K.stencil_gs_backward_matvec(diag, invdiag, W, col, x, b, y)
        return
    lv = h.levels[lvl - 1]
    if lv.ell is not None:
        ecol, ea, dg, _ = lv.ell
        y = lv.vec("y") if y is None else y
        if lv.over is None:
            K.ell_backward_matvec(ecol, ea, dg, lv.invdiag, x, b, y)
        else:
            K.hyb_backward_matvec(ecol, ea, *lv.over, dg, lv.invdiag, x, b, y)
        return
    K.gs_backward(lv.indptr, lv.indices, lv.data, lv.invdiag, x, b, 1)
    if y is not None:
        K.matvec(lv.indptr, lv.indices, lv.data, x, y)


def _coarse_solve(K, h, lvl, b, x):
    """x ≈ A_lvl⁻¹ b on a coarse level (lvl ≥ 1): LU on the last level, else the K-cycle."""
    L = len(h.levels)
    if lvl == L:
        x[:] = h.coarse_lu.solve(b.astype(np.float64))
        return
    if lvl > KCYCLE_LEVELS:
        two_grid(K, h, lvl, None, b, x)
        x *= OVERCORRECTION
        return
    lv = h.levels[lvl - 1]
    c1, v1 = lv.vec("c1"), lv.vec("v1")
    two_grid(K, h, lvl, None, b, c1, v1)  # and v1 = A c1
    bb = K.dot(b, b)
    rho1 = K.dot(c1, v1) if h.symmetric else K.dot(v1, v1)
    if not rho1 > 0:  # no usable coarse direction (e.g. b below float32 range): plain cycle
        x[:] = c1
        return
    alpha1 = (K.dot(c1, b) if h.symmetric else K.dot(v1, b)) / rho1
    rt = lv.vec("rt")
    rt[:] = b
    K.axpy(rt, -alpha1, v1)
    if not K.dot(rt, rt) > _KCYCLE_T**2 * bb:
        x[:] = c1
        x *= alpha1
        return
    c2, v2 = lv.vec("c2"), lv.vec("v2")
    two_grid(K, h, lvl, None, rt, c2, v2)
    if h.symmetric:
        gamma = K.dot(c2, v1)
        beta = K.dot(c2, v2)
        a2 = K.dot(c2, rt)
        rho2 = beta - gamma * gamma / rho1
        if not rho2 > 0:
            x[:] = c1
            x *= alpha1
            return
        x[:] = c1
        x *= alpha1 - gamma * a2 / (rho1 * rho2)
        K.axpy(x, a2 / rho2, c2)
    else:
        gamma = K.dot(v1, v2) / rho1
        K.axpy(v2, -gamma, v1)
        K.axpy(c2, -gamma, c1)
        rho2 = K.dot(v2, v2)
        alpha2 = K.dot(v2, rt) / rho2 if rho2 > 0 else 0.0
        x[:] = c1
        x *= alpha1
        K.axpy(x, alpha2, c2)


def two_grid(K, h, lvl, fine, b, x, y=None):
    """x = one cycle on level ``lvl`` applied to ``b`` from x = 0 (x overwritten); also y = A x
    when ``y`` is given."""
    nxt = h.levels[lvl]
    bc, xc = nxt.vec("b"), nxt.vec("x")
    if isinstance(fine, RedBlackFine) and lvl == 0:  # the red–black grid (flat vectors)
        shp = fine.q.shape
        b3, x3 = b.reshape(shp), x.reshape(shp)
        K.rb_forward_restrict(fine.q, b3, x3, fine.aggR, bc, fine.tmp, fine.d)
        _coarse_solve(K, h, 1, bc, xc)
        if y is None:  # a preconditioner of another operator: no Laplacian product
            K.rb_backward(fine.q, b3, x3, fine.aggR, xc, fine.tmp, fine.d)
        else:
            K.rb_backward_matvec(fine.q, b3, x3, fine.aggR, xc, y.reshape(shp), fine.tmp,
                                 fine.d)
        return
    lv = h.levels[lvl - 1] if lvl else None
    if lv is not None and lv.grid is not None:  # level 1 on its red–black box grid
        wts, dg, invd, agg2, tmp = lv.grid
        shp = invd.shape
        b3, x3 = b.reshape(shp), x.reshape(shp)
        K.rbw_forward_restrict(wts, invd, b3, x3, agg2, bc, tmp)
        _coarse_solve(K, h, lvl + 1, bc, xc)
        y3 = (lv.vec("y") if y is None else y).reshape(shp)
        K.rbw_backward_matvec(wts, dg, invd, b3, x3, agg2, xc, y3, tmp)
        return
    if lvl == 0:  # the fine sweep and the restriction of its residual in one pass
        _, W, col, invdiag = fine
        K.stencil_gs_forward_restrict(invdiag, W, col, x, b, h.aggs[0], bc)
    else:
        _smooth_down_restrict(K, h, lvl, x, b, bc)
    _coarse_solve(K, h, lvl + 1, bc, xc)
    K.prolong_agg(h.aggs[lvl], xc, x, 1.0)
    _smooth_up(K, h, lvl, fine, x, b, y)


#: The preconditioner is linear, so a residual far from unit size is scaled before it meets the
#: float32 coarse levels (at σ = 10⁶ the deviation form's residuals reach ~1e-22, whose squares
#: underflow float32) and scaled back after.
_SAFE_SCALE = (1e-12, 1e12)


def precondition(K, h, fine, r, z, y=None, rmax=None) -> bool:
    """z = M r: one K-cycle on the finest level (z overwritten).

    With ``y``: also y = A z, fused into the last fine sweep; returns whether y was filled
    (not on a hierarchy that is a single LU: the caller then multiplies). ``rmax``: max |r_i|
    when the caller has it (else one pass computes it).
    """
    if not h.levels:
        z[:] = h.coarse_lu.solve(r)
        return False
    s = K.absmax(r) if rmax is None else float(rmax)
    if s > 0 and np.isfinite(s) and not (_SAFE_SCALE[0] <= s <= _SAFE_SCALE[1]):
        two_grid(K, h, 0, fine, r / s, z, y)
        z *= s
        if y is not None:
            y *= s
        return y is not None
    two_grid(K, h, 0, fine, r, z, y)
    return y is not None


# ----------------------------------------------------------------------------- Krylov
# The vector updates are fused kernels working in place: no temporaries inside the iteration.
def _true_residual(K, fine, x, b, r, bnorm) -> float:
    """r = b − A x in float64; return ||r|| / ||b|| (recomputed, so no recurrence drift)."""
    if isinstance(fine, RedBlackFine):
        shp = fine.q.shape
        rr = K.rb_residual_norm(fine.q, b.reshape(shp), x.reshape(shp), r.reshape(shp), fine.tmp,
                                fine.d)
        return float(np.sqrt(rr) / bnorm)
    diag, W, col, _ = fine
    return float(np.sqrt(K.stencil_residual_norm(diag, W, col, x, b, r)) / bnorm)


def _work_vectors(b, work, names):
    """Work vectors like ``b``: zeros, or kept in ``work`` (a dict) across calls. Zeros, not
    empty: the red–black kernels never write the grid's padding cells, so a kept vector stays 0
    there (and every other entry is overwritten before it is read). ``np.zeros``, not
    ``zeros_like``: fresh zero pages, not a pass writing zeros (five red–black vectors of the
    1024² maps: 13.6 → 10.3 ms with their first write)."""
    if work is None:
        return [np.zeros(b.shape, b.dtype) for _ in names]
    out = []
    for nm in names:
        v = work.get(nm)
        if v is None or v.shape != b.shape:
            v = work[nm] = np.zeros(b.shape, b.dtype)
        out.append(v)
    return out


def fcr(K, h, fine, b, x, tol, max_iter, bnorm, res, work=None, minimise="residual"):
    """Flexible preconditioned conjugate residuals (GCR truncated to one previous direction) on
    the stencil operator: each step minimises ‖r‖₂ along the new direction, the quantity the
    stopping test reads (flexible CG, which minimises the A-norm of the error instead, lets ‖r‖₂
    stall for a step: a warm start whose residual sits on a ring of a few hundred cells,
    ``docs/incremental.md``). ``minimise="energy"``: flexible CG itself (the same passes; its
    β and α from the other two sums of :func:`krylov_direction`), for a solve whose result only
    starts another iteration: at a loose tolerance its iterate keeps less of the smooth error
    (the harmonic base of large-σ policy iteration, ``hjb.HARMONIC_BASE_TOL``).

    ``fine`` = (diag, W, col, invdiag): the stencil form (``col`` may be int32) and 1 / diag, or a
    :class:`~.grid.RedBlackFine` (then every vector is a flat red–black grid vector, and the
    preconditioner always returns the product, so the stencil form is never needed).
    ``work``: a dict that keeps the five work vectors across calls (a persistent solver state;
    allocating and first touching them costs about as much as an iteration at 1024²).
    """
    cg = minimise == "energy"  # checked by the callers (solve_stencil, solve_stencil_system)
    diag, W, col, _ = (None,) * 4 if isinstance(fine, RedBlackFine) else fine
    r, z, y, p, q = _work_vectors(b, work, ("r", "z", "y", "p", "q"))
    res.append(_true_residual(K, fine, x, b, r, bnorm))
    if res[-1] <= tol:
        return Status.CONVERGED, 0
    it = 0
    den = beta = 0.0
    rmax = None
    while True:
        # z = M r and y = A z (fused into the last fine sweep); p = z + beta p, q = A p
        if not precondition(K, h, fine, r, z, y, rmax):
            K.stencil_matvec_dot(diag, W, col, z, y)
        if it:  # the new q orthogonal to the last (CR), or the new p A-orthogonal to it (CG)
            beta = -K.dot(z if cg else y, q) / den
        pq, rp, qq, rq = K.krylov_direction(z, y, beta, p, q, r)
        den, num = (pq, rp) if cg else (qq, rq)
        it += 1
        if not den > 0:
            return Status.STAGNATED, it
        alpha = num / den
        rr, rmax = K.axpy2_norm_max(x, r, p, q, alpha)
        res.append(np.sqrt(rr) / bnorm)
        if res[-1] <= tol:
            res[-1] = _true_residual(K, fine, x, b, r, bnorm)
            if res[-1] <= tol:
                return Status.CONVERGED, it
        if it >= max_iter:
            return Status.MAX_ITERATIONS, it


#: BiCGStab stops as STAGNATED after this many iterations without a new lowest residual: near
#: the attainable accuracy (float32 coarse levels, round-off in the products; ~2e-11 relative at
#: 4096²) its residual wanders instead of falling (4096² maze, σ = 50: 100 iterations between
#: 1.5e-11 and 4.5e-10 for a tolerance of 1e-11, 91 s of a 136 s solve).
STAGNATION_WINDOW = 10
#: ... or after this many times the recurrence residual met the tolerance but the recomputed one
#: did not (the recurrence has drifted below what the arithmetic attains).
FALSE_CONVERGENCE = 3
#: ... or at once when its residual rose above this multiple of its lowest: it has diverged (510²
#: maze, σ = 3, an evaluation to 6.5e-11: 1.2e-9 → 4.7e-10 in 3 iterations, then 1.0e-6 and up
#: to 7.2e-5 by the 13th, when the window stopped it). The multigrid path then goes on with
#: :func:`fgmres`. Converging solves spike to ~70× their lowest (the 2048² level of the 4096²
#: maze at σ = 0.5: 2.1e-8 → 1.4e-6, then down to its tolerance): 100 stopped such solves and
#: changed that solve's course (4 → 7 fine evaluations).
DIVERGENCE = 1e4
#: A step that takes the residual from its lowest to above SPIKE times it (a near-breakdown of
#: the Lanczos part: α large, ‖s‖ ≫ ‖r‖), but not above DIVERGENCE times it, is undone and the
#: recurrence restarted from the iterate before it, with that residual as the new shadow vector
#: (at most SPIKE_RESTARTS times a solve; the step's iteration is counted, and its residual entry
#: is the restored iterate's). 1024² room, σ = 1, exact rule: a fine evaluation went 1.6e-10 →
#: 1.4e-8 and took 9 more iterations to its tolerance (16 in all; the paper rule's took 4); undone,
#: 11. Smaller jumps are BiCGStab's irregular convergence, which the next step usually undoes
#: (random 1024², σ = 0.5: 2.1e-5 → 6.6e-4 (31×) → 7.4e-6). Every other benchmark solve checked
#: (the four families at 256²–1024², the maze's dial, 2048² and 4096²: benchmarks/analysis.md,
#: "Round 26") meets no such step: bit for bit the solve without the rule.
SPIKE = 50.0
SPIKE_RESTARTS = 3
#: BiCGStab's work vectors besides ``r``: :func:`fgmres`, its rescue, borrows them
_BICGSTAB_IDLE = ("rhat", "p", "v", "s", "phat", "shat", "t")


def _restart(r, rhat, p, v) -> float:
    """BiCGStab's recurrence restarted at residual ``r``: the shadow vector r̂ = r, p = v = 0;
    returns 1.0, the value ρ, α and ω start from."""
    rhat[:] = r
    p[:] = 0.0
    v[:] = 0.0
    return 1.0


def bicgstab(K, precond, fine, b, x, tol, max_iter, bnorm, res, work=None):
    """Right-preconditioned BiCGStab (restarted on breakdown) on the stencil operator (``fine``
    as in :func:`fcr`). ``precond(r, z, y)``: z = M r; returns True when it also set y = A z.
    Stops as STAGNATED after ``STAGNATION_WINDOW`` iterations without a new lowest residual, as
    soon as the residual exceeds ``DIVERGENCE`` × the lowest, or once the recurrence residual has
    met ``tol`` ``FALSE_CONVERGENCE`` times without the true one.
    ``work``: a dict that keeps the eight work vectors across calls (policy iteration's
    evaluations: allocating and first touching them cost ~20 ms per evaluation at 1024²)."""
    diag, W, col, _ = fine
    r, rhat, p, v, s, phat, shat, t = _work_vectors(b, work, ("r",) + _BICGSTAB_IDLE)
    res.append(_true_residual(K, fine, x, b, r, bnorm))
    if res[-1] <= tol:
        return Status.CONVERGED, 0
    rhat[:] = r
    if work is not None:  # kept vectors: p and v start at 0 (the others are written first)
        p[:] = 0.0
        v[:] = 0.0
    rho = alpha = omega = 1.0
    it = 0
    restarts = spikes = 0
    best, since, false = res[-1], 0, 0
    while it < max_iter:
        it += 1
        at_best = since == 0  # x is the lowest-residual iterate so far
        rho_new = K.dot(rhat, r)
        if rho_new == 0.0 or omega == 0.0:
            if restarts > 5:
                return Status.STAGNATED, it
            restarts += 1
            rho = alpha = omega = _restart(r, rhat, p, v)
            rho_new = K.dot(rhat, r)
        beta = (rho_new / rho) * (alpha / omega)
        K.bicg_p(r, beta, omega, v, p)
        if not precond(p, phat, v):  # v = A phat (fused into the preconditioner where it can)
            K.stencil_matvec_dot(diag, W, col, phat, v)
        rv = K.dot(rhat, v)
        if rv == 0.0:
            return Status.STAGNATED, it
        alpha = rho_new / rv
        snorm = np.sqrt(K.axpy_to_norm(r, alpha, v, s)) / bnorm
        if snorm <= tol:
            K.axpy(x, alpha, phat)
            res.append(snorm)
        else:
            if not precond(s, shat, t):
                K.stencil_matvec_dot(diag, W, col, shat, t)
            tt = K.dot(t, t)
            omega = K.dot(t, s) / tt if tt > 0 else 0.0
            res.append(np.sqrt(K.bicg_update(x, alpha, phat, omega, shat, s, t, r)) / bnorm)
            if (at_best and SPIKE * best < res[-1] <= DIVERGENCE * best
                    and spikes < SPIKE_RESTARTS):
                # undo the step (x back to the lowest iterate) and restart the recurrence there
                spikes += 1
                K.axpy(x, -alpha, phat)
                K.axpy(x, -omega, shat)
                res[-1] = _true_residual(K, fine, x, b, r, bnorm)
                rho = alpha = omega = _restart(r, rhat, p, v)
                continue
        rho = rho_new
        if res[-1] <= tol:
            res[-1] = _true_residual(K, fine, x, b, r, bnorm)
            if res[-1] <= tol:
                return Status.CONVERGED, it
            false += 1
            if false >= FALSE_CONVERGENCE:
                return Status.STAGNATED, it
        if res[-1] < best:
            best, since = res[-1], 0
        else:
            since += 1
            if since >= STAGNATION_WINDOW or res[-1] > DIVERGENCE * best:
                return Status.STAGNATED, it
    return Status.MAX_ITERATIONS, it


def kernels():
    return linalg.kernels()


#: Flexible GMRES keeps its Krylov basis V and preconditioned vectors Z, 2k + 1 vectors of m
#: float64 for a restart length k: k is FGMRES_BYTES / (16 m), clipped to [FGMRES_MIN_K,
#: FGMRES_MAX_K] (1024² maze, 829 430 unknowns: 18; 4096²: 6). Seven of them are BiCGStab's work
#: vectors, idle while FGMRES runs (it is BiCGStab's rescue): a rescue at 4096² adds 6 vectors
#: (48 B per cell), not 13.
FGMRES_BYTES = 2.5e8
FGMRES_MIN_K = 6
FGMRES_MAX_K = 20
#: a second Gram–Schmidt pass where the first left less than this fraction of ‖A z_j‖
#: (the classical "twice is enough" test)
REORTHOGONALIZE = 0.5


def _project_out(K, V, n, w):
    """Classical Gram–Schmidt: h_i = V_i · w for i < n, then w −= Σ h_i V_i; returns h."""
    h = np.array([K.dot(V[i], w) for i in range(n)])
    for i in range(n):
        K.axpy(w, -float(h[i]), V[i])
    return h


def fgmres(K, precond, fine, b, x, tol, max_iter, bnorm, res, work=None):
    """Right-preconditioned flexible GMRES(k) (Saad 1993) on the stencil operator.

    ``precond(r, z, y)`` as for :func:`bicgstab`; it may vary from call to call (the K-cycle's
    inner Krylov steps and float32 coarse levels make it nonlinear): each z_j is kept, and the
    update x += Z y minimises the residual over their span. Orthogonalisation is classical
    Gram–Schmidt, repeated where it cancelled (``REORTHOGONALIZE``).
    ``fine`` is the stencil form (diag, W, col, invdiag), not a red–black grid. ``max_iter`` counts
    preconditioner applications; ``res`` gets the (exact-arithmetic) GMRES residual estimate
    after each, the true residual after each restart. Stops as :func:`bicgstab` does: CONVERGED
    on the recomputed residual, STAGNATED after ``STAGNATION_WINDOW`` applications without a new
    lowest residual or a restart that did not lower it.
    """
    diag, W, col, _ = fine
    m = b.shape[0]
    k = int(min(FGMRES_MAX_K, max(FGMRES_MIN_K, FGMRES_BYTES // (16 * max(m, 1)))))
    idle = list(_BICGSTAB_IDLE)
    names = idle + [f"fgmres_{i}" for i in range(2 * k + 1 - len(idle))]
    vecs = _work_vectors(b, work, names)
    V, Z = vecs[: k + 1], vecs[k + 1:]
    (r,) = _work_vectors(b, work, ("r",))
    res.append(_true_residual(K, fine, x, b, r, bnorm))
    if res[-1] <= tol:
        return Status.CONVERGED, 0
    it = 0
    best, since = res[-1], 0
    H = np.zeros((k + 1, k))
    while True:
        beta = res[-1] * bnorm
        start = res[-1]
        V[0][:] = r
        V[0] *= 1.0 / beta
        g = np.zeros(k + 1)
        g[0] = beta
        cs, sn = np.zeros(k), np.zeros(k)
        j = 0
        stop = None
        while j < k:
            w = V[j + 1]
            if not precond(V[j], Z[j], w):  # w = A z_j (fused where the cycle can)
                K.stencil_matvec_dot(diag, W, col, Z[j], w)
            it += 1
            wn = float(np.sqrt(K.dot(w, w)))
            h = _project_out(K, V, j + 1, w)
            hn = float(np.sqrt(K.dot(w, w)))
            if hn < REORTHOGONALIZE * wn:  # cancellation: Gram–Schmidt once more
                h += _project_out(K, V, j + 1, w)
                hn = float(np.sqrt(K.dot(w, w)))
            col_j = np.empty(j + 2)
            col_j[: j + 1] = h
            col_j[j + 1] = hn
            for i in range(j):  # the earlier rotations
                a, c = col_j[i], col_j[i + 1]
                col_j[i], col_j[i + 1] = cs[i] * a + sn[i] * c, -sn[i] * a + cs[i] * c
            den = float(np.hypot(col_j[j], col_j[j + 1]))
            if den == 0.0:
                stop = Status.STAGNATED
                break
            cs[j], sn[j] = col_j[j] / den, col_j[j + 1] / den
            col_j[j], col_j[j + 1] = den, 0.0
            g[j + 1] = -sn[j] * g[j]
            g[j] *= cs[j]
            H[: j + 2, j] = col_j
            j += 1
            est = abs(g[j]) / bnorm
            res.append(est)
            if est < best:
                best, since = est, 0
            else:
                since += 1
            if est <= tol or hn == 0.0:
                break
            if since >= STAGNATION_WINDOW or it >= max_iter:
                break
            w *= 1.0 / hn
        if j:
            y = np.linalg.solve(np.triu(H[:j, :j]), g[:j])
            for i in range(j):
                K.axpy(x, float(y[i]), Z[i])
        res.append(_true_residual(K, fine, x, b, r, bnorm))
        if res[-1] <= tol:
            return Status.CONVERGED, it
        if stop is not None:
            return stop, it
        if res[-1] < best:
            best, since = res[-1], 0
        if since >= STAGNATION_WINDOW or not res[-1] < start:
            return Status.STAGNATED, it
        if it >= max_iter:
            return Status.MAX_ITERATIONS, it

"""The 2-D scalar kernels of hjbplan.chain._sweep against naive references written here.

* ``_exact_theta`` (the exact rule's angle search) against a dense brute-force scan over θ;
* ``_improve2`` / ``_sweeps2`` (2-D kernels) against the generic n-D kernels and against a
  Gauss–Seidel sweep done node by node with the vectorised rule of hjbplan.chain.control;
* ``_sweeps2`` in the deviation form (Φ's difference sum taken out of the diffusion term) against
  that naive sweep on U, and a σ = 5 solve it used to stall against sparse LU.
"""

import numpy as np
import pytest

from hjbplan import World
from hjbplan.chain import _sweep
from hjbplan.chain.control import improve
from hjbplan.chain.params import ChainParams
from hjbplan.stencil import build_stencil

pytestmark = pytest.mark.skipif(not _sweep.AVAILABLE, reason="numba not installed")


def _objective(theta, dc1, dc2, L, J0, sig2, lam, dl, c, cs=None):
    """BJ − J for u = (cos θ, sin θ) (or ``cs`` = (u_1, u_2)) towards the lower neighbours (eq. 8
    in difference form), and the sum of the magnitudes of its terms (the scale of its round-off)."""
    ct, st = (np.cos(theta), np.sin(theta)) if cs is None else cs
    N = 2.0 * sig2 + dl * (ct + st)
    tau = dl * dl / N
    E = np.exp(-lam * tau)
    G = c * tau + np.expm1(-lam * tau) * J0 + E * (L + dl * (dc1 * ct + dc2 * st)) / N
    scale = (np.abs(c * tau) + np.abs(np.expm1(-lam * tau) * J0)
             + E * (np.abs(L) + dl * (np.abs(dc1) * ct + np.abs(dc2) * st)) / N)
    return G, scale


def _dense_min(args):
    """min over θ ∈ [0, π/4]: a 20001-point scan, then golden-section search to 1e-13 rad around
    its best point (the objective is smooth, so nothing is missed below the scan's step)."""
    th = np.linspace(0.0, np.pi / 4, 20001)
    G, _ = _objective(th, *args)
    j = int(np.argmin(G))
    lo, hi = th[max(j - 1, 0)], th[min(j + 1, th.size - 1)]
    r = (np.sqrt(5.0) - 1.0) / 2.0
    while hi - lo > 1e-13:
        x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
        if _objective(x1, *args)[0] <= _objective(x2, *args)[0]:
            hi = x2
        else:
            lo = x1
    return min(G[j], _objective(0.5 * (lo + hi), *args)[0])


def _random_cases(rng, k):
    """Lower differences dc1 <= dc2 with the diffusion term, J0 and the chain parameters, over
    wide ranges (log-uniform scales; about half without a running cost)."""
    out = []
    for _ in range(k):
        lu = lambda a, b: 10 ** rng.uniform(a, b)  # noqa: E731
        d = rng.normal(size=4) * lu(-3, 1)
        a = np.minimum(d[0::2], d[1::2])
        dc1, dc2 = float(a.min()), float(a.max())
        if rng.uniform() < 0.1:
            dc2 = dc1  # a tie between the axes
        sig2 = float(rng.choice([0.0, lu(-3, 2)]))
        c = float(rng.choice([0.0, lu(-3, 1)]))
        out.append((dc1, dc2, 0.5 * sig2 * float(d.sum()), float(rng.normal() * lu(-2, 1)), sig2,
                    lu(-3, 0.5), lu(-1, 0.5), c))
    return out


#: instances where G has more than one local minimum on [0, π/4] at the scan's resolution (found by
#: a random search with large λ and diffusion terms): they take the G-value scan's path
MULTI = [
    (-2.41850357e-02, -2.03793326e-02, 1.34384341e-01, 5.68133650e-03, 6.70420881, 7.52217169,
     9.91945732, 0.0),
    (-4.87590154e-01, -4.32071084e-01, 1.90867625, 5.63230151e-02, 2.94951728, 6.40053204,
     2.57778457, 1.19724017e-03),
    (-5.46603560e-01, -5.32750467e-01, 6.29073509, 6.95424933e-03, 0.632214777, 2.53644140,
     1.08643152, 0.0),
    (-2.94484615e01, -2.69852032e01, 5.30903930e01, 2.32618838e01, 3.78895579, 0.312056635,
     8.62005337, 0.0),
]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_theta_is_the_dense_minimum(seed):
    rng = np.random.default_rng(seed)
    cases = _random_cases(rng, 150) + (MULTI if seed == 0 else [])
    for args in cases:
        ct, st, G = _sweep._exact_theta(*args, False)
        assert ct >= st >= 0.0 and abs(ct * ct + st * st - 1.0) < 1e-15
        Gt, scale = _objective(None, *args, cs=(ct, st))
        assert G == pytest.approx(Gt, abs=1e-15 * scale)  # the value returned is G(θ) there
        best = _dense_min(args)
        assert G <= best + 1e-15 * scale, (args, G, best)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_sweeps_exact_update_is_the_dense_minimum_without_the_paper_candidate(seed):
    # the sweeps' exact-rule update (_exact2_inc) drops the paper direction as a candidate: it is
    # still the minimum over θ (against the dense scan), and the improvement step's value at the
    # node (_node2, with the candidate) to round-off, never below it
    rng = np.random.default_rng(10 + seed)
    for _ in range(150):
        lu = lambda a, b: 10 ** rng.uniform(a, b)  # noqa: E731
        d = rng.normal(size=4) * lu(-3, 1)
        sig2, lam, dl = lu(-3, 2), lu(-3, 0.5), lu(-1, 0.5)
        c = float(rng.choice([0.0, lu(-3, 1)]))
        J0 = float(rng.normal() * lu(-2, 1))
        L = 0.5 * sig2 * float(d.sum())
        tab = _sweep._scan_table(sig2, lam, dl, True)
        got = _sweep._exact2_inc(*d, J0, L, sig2, lam, dl, c, tab)
        a = np.minimum(d[0::2], d[1::2])
        args = (float(a.min()), float(a.max()), L, J0, sig2, lam, dl, c)
        best = _dense_min(args)
        _, scale = _objective(np.linspace(0.0, np.pi / 4, 9), *args)
        assert abs(got - best) <= 1e-15 * scale.max() + 1e-300, (args, got, best)
        withp = _sweep._node2(*d, J0, L, sig2, lam, dl, c, True, tab)[4]
        assert withp <= got <= withp + 1e-15 * scale.max()


def test_the_multi_minimum_instances_have_several_minima():
    """MULTI above exercises the scan-by-values path: its objectives really have two minima."""
    th = np.linspace(0.0, np.pi / 4, 2001)
    for args in MULTI:
        G, _ = _objective(th, *args)
        interior = np.sum((G[1:-1] < G[:-2]) & (G[1:-1] < G[2:]))
        assert interior + (G[0] < G[1]) + (G[-1] < G[-2]) >= 2


def _world(kind, shape=(13, 17)):
    rng = np.random.default_rng(7)
    ob = rng.uniform(size=shape) < 0.2
    goal = np.zeros(shape, bool)
    goal[3, 4] = goal[10, 12] = True
    ob[goal] = False
    if kind == "periodic":
        return World(ob, goal, spacing=0.8, periodic=(True, False))
    if kind == "reflecting":
        return World(ob, goal, spacing=0.8, edge_reflecting=True)
    return World(ob, goal, spacing=0.8)


def _field(w, st, rng):
    J = np.where(w.free, rng.uniform(-1.0, 0.3, size=w.shape), w.cost)
    return st.extend(J, w.edge_cost)


@pytest.mark.parametrize("kind", ["plain", "periodic", "reflecting"])
@pytest.mark.parametrize("rule", ["paper", "exact"])
@pytest.mark.parametrize("sigma", [0.0, 0.6])
def test_improve2_equals_generic_and_vectorised(kind, rule, sigma):
    w = _world(kind)
    st = build_stencil(w)
    rng = np.random.default_rng(1)
    base = _field(w, st, rng)
    uext = np.zeros(st.size + 1)
    uext[st.free_flat] = rng.uniform(-0.2, 0.2, st.m)
    lam, dl, exact = -np.log(0.9), 0.8, rule == "exact"
    cost = rng.uniform(0, 0.3, st.m)
    for deviation in (False, True):
        outs = []
        for kernel in ("2d", "generic"):
            u, adv, N, inc = (np.empty((st.m, 2)), np.empty((st.m, 4)), np.empty(st.m),
                              np.empty(st.m))
            if kernel == "2d":
                _sweep._improve2(base, uext, st.nbr, st.free_flat, sigma**2, lam, dl, cost, 1, exact,
                                 deviation, u, adv, N, inc)
            else:
                _sweep._improve_all(base, uext, st.nbr, st.free_flat, 2, sigma**2, lam, dl, cost,
                                    exact, deviation, u, adv, N, inc)
            outs.append((u, adv, N, inc))
        if rule == "paper":  # the same operations in the same order
            for a, b in zip(*outs, strict=True):
                np.testing.assert_array_equal(a, b)
        else:  # BJ − J is the angle search's own value of the objective there
            for a, b in zip(*outs, strict=True):
                np.testing.assert_allclose(a, b, atol=1e-15, rtol=1e-14)
        # and the vectorised rule of chain.control
        ext = base + uext
        d = st.differences(ext)
        dU = uext[st.nbr] - uext[st.free_flat][:, None]
        ref = improve(d, ext[st.free_flat], rule, ChainParams(sigma, lam, dl, cost),
                      dU.sum(axis=1) if deviation else None)
        u, adv, N, inc = outs[0]
        tol = 1e-7 if exact else 1e-14  # the exact rule's minimiser is flat to ~1e-8
        np.testing.assert_allclose(u, ref[0], atol=tol)
        np.testing.assert_allclose(adv, ref[1], atol=tol)
        np.testing.assert_allclose(N, ref[2], rtol=tol)
        np.testing.assert_allclose(inc, ref[3], atol=1e-14)


def _case(kind, seed):
    """A test world, its stencil, a generator and a random extended field J on it."""
    w = _world(kind)
    st = build_stencil(w)
    rng = np.random.default_rng(seed)
    return w, st, rng, _field(w, st, rng)


def _naive_sweeps(ext, st, order, sigma, lam, dl, cost, rule, nsweeps, base=None):
    """Gauss–Seidel in ``order``, one node at a time with the vectorised rule (the slow way).

    With ``base``: the deviation form, ``ext`` holds U = J − base and the diffusion sum is U's."""
    ext = ext.copy()
    b = np.zeros_like(ext) if base is None else base
    for _ in range(nsweeps):
        for k in order:
            x = st.free_flat[k]
            dU = ext[st.nbr[k]] - ext[x]
            d = b[st.nbr[k]] - b[x] + dU
            p = ChainParams(sigma, lam, dl, np.array([cost[k]]))
            dsum = None if base is None else np.array([dU.sum()])
            inc = improve(d[None], np.array([b[x] + ext[x]]), rule, p, dsum)[3]
            ext[x] += inc[0]
    return ext


@pytest.mark.parametrize("kind", ["plain", "periodic", "reflecting"])
@pytest.mark.parametrize("rule", ["paper", "exact"])
def test_sweeps2_equal_generic_and_a_naive_sweep(kind, rule):
    w, st, rng, ext0 = _case(kind, 2)
    sigma, lam, dl, exact = 0.5, -np.log(0.9), 0.8, rule == "exact"
    cost = rng.uniform(0, 0.2, st.m)
    order = np.argsort(ext0[st.free_flat], kind="stable").astype(np.int64)
    a, b = ext0.copy(), ext0.copy()
    _sweep._sweeps2(a, order, st.nbr, st.free_flat, sigma**2, lam, dl, cost, 1, exact, 2, 1,
                    np.zeros(1), 0)
    _sweep._sweeps(b, order, st.nbr, st.free_flat, 2, sigma**2, lam, dl, cost, exact, 2, 1)
    # the paper rule's 2-D sweeps take expm1 from a polynomial here (λδ² = 0.067 ≤ 0.08·(2σ² + δ)):
    # equal to round-off; with the library expm1 they are the generic kernel bit for bit
    np.testing.assert_allclose(a, b, atol=1e-15, rtol=0)
    if rule == "paper":
        assert lam * dl**2 <= _sweep.EM1_POLY_MAX * (2 * sigma**2 + dl)  # the polynomial ran
        e = ext0.copy()
        _sweep._sweeps2_paper(e, order, st.nbr, st.free_flat, sigma**2, lam, dl, cost, 1, 2, 1,
                              np.zeros(1), 0, False)
        np.testing.assert_array_equal(e, b)
    ref = _naive_sweeps(ext0, st, order, sigma, lam, dl, cost, rule, 2)
    np.testing.assert_allclose(a, ref, atol=1e-13, rtol=0)
    assert np.max(np.abs(a - ext0)) > 1e-3  # the sweeps did change the field
    # a scalar running cost (stride 0) is the same as the array of it
    c, cs = _sweep._cost_array(0.1, st.m)
    x, y = ext0.copy(), ext0.copy()
    _sweep._sweeps2(x, order, st.nbr, st.free_flat, sigma**2, lam, dl, c, cs, exact, 1, 3,
                    np.zeros(1), 0)
    _sweep._sweeps2(y, order, st.nbr, st.free_flat, sigma**2, lam, dl, np.full(st.m, 0.1), 1,
                    exact, 1, 3, np.zeros(1), 0)
    np.testing.assert_array_equal(x, y)


def test_em1_polynomial_is_expm1_to_round_off():
    # over the whole range the sweeps use it on, against math.expm1 (correctly rounded to ~1 ulp)
    import math

    t = -np.concatenate([np.linspace(0.0, _sweep.EM1_POLY_MAX, 20001), np.geomspace(1e-300, 1e-3, 301)])
    got = np.array([_sweep._em1_poly(x) for x in t])
    want = np.array([math.expm1(x) for x in t])
    nz = want != 0.0
    assert np.all(got[~nz] == 0.0)
    assert np.max(np.abs(got[nz] - want[nz]) / np.abs(want[nz])) < 4e-16
    # beyond the range the truncated series is wrong by more than round-off: the bound matters
    x = -4 * _sweep.EM1_POLY_MAX
    assert abs(_sweep._em1_poly(x) - math.expm1(x)) > 1e-14 * abs(math.expm1(x))


@pytest.mark.parametrize("kind", ["plain", "reflecting"])
@pytest.mark.parametrize("gamma", [0.9, 0.05])
def test_paper_sweeps_with_a_large_discount_rate_use_the_library_expm1(gamma, kind):
    # λδ²/(2σ² + δ) above EM1_POLY_MAX (γ = 0.05: 0.92 here) takes math.expm1: the sweeps are then
    # the generic n-D kernel bit for bit; below it (γ = 0.9) equal to round-off. Two local
    # iterations a node: a reflecting link (a neighbour that is the node itself) reads the update
    w, st, rng, ext0 = _case(kind, 4)
    sigma, lam, dl = 0.5, -np.log(gamma), 0.8
    cost = rng.uniform(0, 0.2, st.m)
    order = np.argsort(ext0[st.free_flat], kind="stable").astype(np.int64)
    a, b = ext0.copy(), ext0.copy()
    _sweep._sweeps2(a, order, st.nbr, st.free_flat, sigma**2, lam, dl, cost, 1, False, 2, 2,
                    np.zeros(1), 0)
    _sweep._sweeps(b, order, st.nbr, st.free_flat, 2, sigma**2, lam, dl, cost, False, 2, 2)
    poly = lam * dl**2 <= _sweep.EM1_POLY_MAX * (2 * sigma**2 + dl)
    assert poly == (gamma == 0.9)
    if poly:
        np.testing.assert_allclose(a, b, atol=1e-15, rtol=0)
    else:
        np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - ext0)) > 1e-3


@pytest.mark.parametrize("m", [1, 2, 3, 1000, 70_000])
def test_sweep_order_sorts_by_value_up_to_its_key_resolution(m):
    rng = np.random.default_rng(m)
    v = rng.choice([-1.0, 1.0], m) * np.exp(-rng.uniform(0, 40, m))
    v[rng.integers(0, m, max(1, m // 10))] = 0.0  # ties (and ±0)
    if m > 3:
        v[:3] = [-0.0, 1e-300, -1e-300]
        v[3:6] = v[3] * (1 + np.array([0.0, 1e-13, -1e-13]))  # nearer than the key resolves
    o = _sweep.sweep_order(v)
    assert o.dtype == np.int64 and np.array_equal(np.sort(o), np.arange(m))
    sv = v[o]
    res = 2.0 ** (max(1, (m - 1).bit_length()) - 52)
    assert np.all(np.diff(sv) >= -res * 2 * np.abs(sv[1:]))  # non-decreasing up to resolution
    ref = np.argsort(v, kind="stable")
    # equal values keep index order; only values within the key's resolution may trade places
    swapped = o != ref
    assert np.all(np.abs(v[o[swapped]] - v[ref[swapped]]) <= res * 2 * np.abs(v[ref[swapped]]))
    if m > 6:
        assert np.mean(swapped) < 0.01


@pytest.mark.parametrize("kind", ["plain", "periodic", "reflecting"])
@pytest.mark.parametrize("rule", ["paper", "exact"])
def test_deviation_sweeps_equal_a_naive_sweep(kind, rule):
    w, st, rng, base = _case(kind, 3)
    u0 = np.zeros(st.size + 1)
    u0[st.free_flat] = rng.uniform(-0.2, 0.2, st.m)
    sigma, lam, dl, exact = 1.3, -np.log(0.9), 0.8, rule == "exact"
    cost = rng.uniform(0, 0.2, st.m)
    order = np.argsort(base[st.free_flat] + u0[st.free_flat], kind="stable").astype(np.int64)
    # the kernel sweeps J = base + U and takes the base's own difference sum out of the diffusion
    # (given in sweep order)
    lap = (base[st.nbr] - base[st.free_flat][:, None]).sum(axis=1)
    ext = base + u0
    _sweep._sweeps2(ext, order, st.nbr, st.free_flat, sigma**2, lam, dl, cost, 1, exact, 2, 1,
                    lap[order], 1)
    e2 = base + u0
    _sweep.upwind_sweeps(e2, st, sigma, lam, dl, cost, exact, 2, 1, lap=lap)  # the wrapper orders it
    np.testing.assert_allclose(e2, ext, atol=1e-15, rtol=0)
    ref = _naive_sweeps(u0, st, order, sigma, lam, dl, cost, rule, 2, base=base)
    got = ext - base
    np.testing.assert_allclose(got[st.free_flat], ref[st.free_flat], atol=1e-13, rtol=0)
    assert np.max(np.abs(got - u0)) > 1e-3  # the sweeps did change the field
    # and it is not the standard form's sweep: that one has Φ's difference sum in its diffusion
    std = base + u0
    _sweep._sweeps2(std, order, st.nbr, st.free_flat, sigma**2, lam, dl, cost, 1, exact, 2, 1,
                    np.zeros(1), 0)
    assert np.max(np.abs(std - ext)) > 1e-3


def test_deviation_form_sweeps_share_the_evaluations_fixed_point():
    # Before, the deviation form at σ² ≤ 25δ swept J = Φ + U in the standard form. That re-adds
    # Φ's round-off Laplacian times σ²/2 and stalled the Bellman residual above tol. On this
    # map at σ = 5 it stagnated at 2.7e-10 after 24 iterations; it now converges in 4.
    from hjbplan.problems import mapgen
    from hjbplan.solvers.hjb import solve_hjb

    w = mapgen.random_map(180, 0.3, 0)  # 22,242 free cells: Φ and the evaluations by multigrid
    kw = dict(sigma=5.0, gamma=0.95, multilevel=False)
    got = solve_hjb(w, max_iter=30, throw=False, **kw)
    assert got.deviation is not None and got.converged, got.residuals
    ref = solve_hjb(w, linear_solver="direct", **kw)
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)

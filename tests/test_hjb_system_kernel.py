"""The numba kernel of the scaled policy-evaluation system (hjbplan.solvers._hjb_kernels) against
its NumPy twin ``_Problem.system_numpy``, on worlds with reflecting walls, periodic axes, running
costs, both formulations and 1-D to 3-D stencils."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from hjbplan.solvers import hjb  # noqa: E402
from hjbplan.stencil import build_stencil  # noqa: E402
from hjbplan.world import World  # noqa: E402


def world(shape, seed, periodic=False, reflecting=False):
    rng = np.random.default_rng(seed)
    ob = rng.random(shape) < 0.15
    go = np.zeros(shape, bool)
    go.ravel()[rng.choice(ob.size, 3, replace=False)] = True
    ob &= ~go
    kw = {}
    if periodic:
        kw["periodic"] = (True,) + (False,) * (len(shape) - 1)
    if reflecting:
        kw["reflecting"] = ob & (rng.random(shape) < 0.7)  # obstacle cells that reflect
    return World(ob, go, spacing=0.5, **kw)


CASES = [((40,), 0, {}), ((24, 30), 1, {}), ((24, 30), 2, dict(periodic=True)),
         ((24, 30), 3, dict(reflecting=True)), ((8, 9, 10), 4, {})]


@pytest.mark.parametrize("shape, seed, kw", CASES)
@pytest.mark.parametrize("sigma", [0.0, 0.3, 1.0, 50.0])
@pytest.mark.parametrize("cost", [False, True])
def test_kernel_matches_the_numpy_twin(shape, seed, kw, sigma, cost):
    w = world(shape, seed, **kw)
    st = build_stencil(w)
    rng = np.random.default_rng(seed + 10)
    c = rng.random(st.m) * 0.3 if cost else 0.0
    deviation = sigma**2 >= w.spacing
    prob = hjb._Problem(w, st, sigma, 0.9, "paper", c, deviation)
    U = rng.normal(scale=0.1, size=st.m)
    _, adv, N, _ = prob.step(U)
    adv = np.array(adv)
    d0, W0, r0 = prob.system_numpy(adv, N)
    d1, W1, r1 = prob.system(adv.copy(), N)
    np.testing.assert_allclose(d1, d0, rtol=1e-15, atol=0)
    np.testing.assert_allclose(W1, W0, rtol=1e-15, atol=0)
    np.testing.assert_allclose(r1, r0, rtol=1e-14, atol=1e-15 * np.max(np.abs(r0)))
    if kw.get("reflecting"):  # the reflecting self-weights really left the diagonal
        assert st.is_self.any()


@pytest.mark.parametrize("control", ["paper", "exact"])
@pytest.mark.parametrize("deviation", [False, True])
def test_the_threaded_improvement_is_the_serial_one_bit_for_bit(monkeypatch, control, deviation):
    # hjbplan.chain._sweep.PARALLEL_MIN: the 2-D improvement in pieces (even and uneven) gives
    # exactly the one-piece result; the nodes are independent
    from hjbplan.chain import _sweep

    w = world((60, 70), 5)
    st = build_stencil(w)
    rng = np.random.default_rng(6)
    c = rng.random(st.m) * 0.3
    prob = hjb._Problem(w, st, 1.5, 0.9, control, c, deviation)
    U = rng.normal(scale=0.1, size=st.m)
    monkeypatch.setattr(_sweep, "PARALLEL_MIN", 10**9)
    serial = prob.step(U)
    monkeypatch.setattr(_sweep, "PARALLEL_MIN", 1)
    for chunks in (3, 16, st.m + 5):
        monkeypatch.setattr(_sweep, "PARALLEL_CHUNKS", chunks)
        for a, b in zip(prob.step(U), serial, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("shape, seed, kw", [c for c in CASES if len(c[0]) == 2])
@pytest.mark.parametrize("deviation", [False, True])
def test_the_width_4_kernel_is_the_generic_one_bit_for_bit(shape, seed, kw, deviation):
    # _mg_fine_kernels.by_width: on 2-D stencils the entry point compiled for 4 links per row
    # (its loop unrolled) does the generic kernel's operations in the same order
    from hjbplan.solvers import _hjb_kernels as SK

    w = world(shape, seed, **kw)
    st = build_stencil(w)
    rng = np.random.default_rng(seed + 20)
    c = np.atleast_1d(rng.random(st.m) * 0.3)
    prob = hjb._Problem(w, st, 1.0, 0.9, "paper", c, deviation)
    _, adv, N, _ = prob.step(rng.normal(scale=0.1, size=st.m))
    args = (st.nbr, st.col, st.is_self, prob.base_ext, prob.base0, c, 1.0, prob.p.lam,
            float(prob.delta), deviation)
    a4, an = np.array(adv), np.array(adv)
    out4 = SK.scaled_system.k4(a4, N, *args)
    outn = SK.scaled_system.kn(an, N, *args)
    assert adv.shape[1] == 4
    for x, y in zip(out4 + (a4,), outn + (an,), strict=True):
        np.testing.assert_array_equal(x, y)

"""n-linear interpolation: exactness on multilinear fields, edge ring, periodic wrap, gradients."""

import itertools

import numpy as np
import pytest

from hjbplan.paths.interpolate import interpolate, interpolate_gradient, sample_field
from hjbplan.world import World


def _naive(values, p, fill):
    """Reference: sum over the 2**n corners with explicit weights, virtual ring = fill."""
    n = len(p)
    lo = [int(np.floor(np.clip(p[i], -1, values.shape[i]))) for i in range(n)]
    lo = [min(lo[i], values.shape[i] - 1) for i in range(n)]
    q = [np.clip(p[i], -1, values.shape[i]) for i in range(n)]
    total = 0.0
    for off in itertools.product((0, 1), repeat=n):
        idx = [lo[i] + off[i] for i in range(n)]
        w = np.prod([(q[i] - lo[i]) if off[i] else (1 - (q[i] - lo[i])) for i in range(n)])
        inside = all(0 <= idx[i] < values.shape[i] for i in range(n))
        total += w * (values[tuple(idx)] if inside else fill)
    return total


@pytest.mark.parametrize("shape", [(7,), (4, 5), (3, 4, 5)])
def test_matches_naive_corner_sum(shape):
    rng = np.random.default_rng(1)
    v = rng.normal(size=shape)
    pts = rng.uniform(-1.7, np.array(shape) + 0.7, size=(200, len(shape)))
    got = interpolate(v, pts, fill=3.25)
    ref = np.array([_naive(v, p, 3.25) for p in pts])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)


def test_exact_on_multilinear_field_and_gradient():
    # f = 1 + 2 i + 3 j - 0.5 i j is bilinear: reproduced exactly inside the array
    i, j = np.mgrid[0:6, 0:7].astype(float)
    f = 1 + 2 * i + 3 * j - 0.5 * i * j
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, [5, 6], size=(100, 2))
    val, grad = interpolate_gradient(f, pts)
    a, b = pts[:, 0], pts[:, 1]
    np.testing.assert_allclose(val, 1 + 2 * a + 3 * b - 0.5 * a * b, atol=1e-12)
    np.testing.assert_allclose(grad[:, 0], 2 - 0.5 * b, atol=1e-12)
    np.testing.assert_allclose(grad[:, 1], 3 - 0.5 * a, atol=1e-12)


def test_gradient_matches_finite_differences_3d():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(4, 5, 3))
    # points away from cell faces so a central difference stays inside one cell
    base = rng.integers(0, [3, 4, 2], size=(50, 3)) + rng.uniform(0.2, 0.8, size=(50, 3))
    _, g = interpolate_gradient(v, base)
    eps = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        fd = (interpolate(v, base + e) - interpolate(v, base - e)) / (2 * eps)
        np.testing.assert_allclose(g[:, k], fd, atol=1e-7)


def test_vector_field_and_fill_beyond_edge():
    pol = np.zeros((3, 3, 2))
    pol[..., 1] = 1.0
    out = interpolate(pol, [[1.0, 1.0], [1.0, 2.5], [1.0, 9.0]], fill=0.0)
    np.testing.assert_allclose(out, [[0, 1], [0, 0.5], [0, 0]])


def test_periodic_axis_wraps():
    v = np.arange(5.0)
    np.testing.assert_allclose(interpolate(v[:, None] * np.ones((1, 2)), [[-0.5, 0], [4.5, 1]],
                                           periodic=(True, False)), [2.0, 2.0])
    np.testing.assert_allclose(interpolate(v, [[7.25]], periodic=True), [2.25])


def test_nan_point_reads_nan():
    assert np.isnan(interpolate(np.ones((3, 3)), [[np.nan, 1.0]])[0])


def test_sample_field_world_coordinates():
    ob = np.zeros((4, 6), bool)
    go = np.zeros((4, 6), bool)
    go[0, 0] = True
    w = World(ob, go, spacing=0.5, origin=(10.0, -1.0), edge_cost=7.0)
    row, col = np.mgrid[0:4, 0:6].astype(float)
    x, y = 10 + 0.5 * col, -1 + 0.5 * row
    f = 2 * x - 3 * y                     # linear: exact, gradient (2, -3) per metre in (x, y)
    val, g = sample_field(w, f, [[11.1, -0.3], [12.0, 0.2]], gradient=True)
    np.testing.assert_allclose(val, [2 * 11.1 + 0.9, 24 - 0.6], atol=1e-12)
    np.testing.assert_allclose(g, [[2, -3], [2, -3]], atol=1e-12)
    # beyond the array's edge the edge ring holds edge_cost
    assert sample_field(w, f, [[9.0, -1.0]])[()] == pytest.approx(7.0)
    with pytest.raises(ValueError, match="world's shape"):
        sample_field(w, np.ones((3, 3)), [[0.0, 0.0]])

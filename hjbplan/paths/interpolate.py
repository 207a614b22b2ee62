"""n-linear interpolation of node fields (values, policies) and of their gradients.

Conventions (see :mod:`hjbplan.world`)
-------------------------------------
* Positions are **fractional node indices in axis order** (``index[..., i]`` runs along array
  axis ``i``); :func:`sample_field` takes world points ``(x, y, ...)`` instead and converts them
  with :meth:`World.to_index`.
* The field lives on the nodes. Between nodes it is the n-linear (bilinear in 2-D, trilinear in
  3-D) interpolant of the ``2**n`` corner nodes of the cell ``[floor(p), floor(p) + 1]``.
* **Beyond the array's edge** there is one ring of virtual nodes (index ``-1`` and ``n_i``) that
  hold ``fill`` (for a value field: the world's ``edge_cost``; for a policy: 0). Points further out
  are clamped onto that ring, so they read ``fill``. Periodic axes wrap instead.
* Gradients are derivatives with respect to the **index** coordinate (per node step) in axis
  order; divide by ``spacing`` for per-metre derivatives (:func:`sample_field` does this and also
  reorders them into ``(x, y, ...)``). On a cell face, where the n-linear gradient jumps, the cell
  on the ``+`` side is used (``floor``).

Examples
--------
>>> import numpy as np
>>> v = np.array([[0.0, 1.0], [2.0, 3.0]])          # v[row, col] = 2 row + col
>>> interpolate(v, [[0.5, 0.25]])                    # row 0.5, col 0.25
array([1.25])
>>> val, grad = interpolate_gradient(v, [[0.5, 0.25]])
>>> grad                                             # d/d(row), d/d(col)
array([[2., 1.]])
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..world import World

__all__ = ["interpolate", "interpolate_gradient", "sample_field", "cell_corners", "unresolved_axes"]


def _periodic_tuple(periodic: bool | Sequence[bool], n: int) -> tuple[bool, ...]:
    if isinstance(periodic, bool | np.bool_):
        return (bool(periodic),) * n
    p = tuple(bool(v) for v in periodic)
    if len(p) != n:
        raise ValueError(f"periodic must be one bool or {n} bools (one per axis); got {periodic!r}")
    return p


def cell_corners(
    values: ArrayLike,
    index: ArrayLike,
    *,
    fill: float = np.nan,
    periodic: bool | Sequence[bool] = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Corner values of the interpolation cell of each point and the point's offset in it.

    Parameters
    ----------
    values : array_like, shape ``(*grid, *extra)``
        Node field; the first ``n = index.shape[-1]`` axes are the grid.
    index : array_like, shape ``(m, n)``
        Fractional node indices in axis order.
    fill : float
        Value of the virtual nodes beyond the array's edge.
    periodic : bool or sequence of n bools
        Axes that wrap around.

    Returns
    -------
    corners : ndarray, shape ``(m, 2**n, *extra)``
        Corner ``c`` (bit ``i`` of ``c`` = offset along axis ``i``) of each point's cell.
    frac : ndarray, shape ``(m, n)``
        Position of the point inside its cell, in ``[0, 1]`` per axis.
    """
    v = np.asarray(values, dtype=float)
    p = np.asarray(index, dtype=float)
    if p.ndim != 2:
        raise ValueError(f"index must have shape (m, n); got shape {p.shape}")
    n = p.shape[1]
    if v.ndim < n:
        raise ValueError(
            f"values has {v.ndim} axes but the points have {n} coordinates; the first n axes of "
            "values must be the grid"
        )
    shape = np.asarray(v.shape[:n])
    per = np.asarray(_periodic_tuple(periodic, n))
    # non-periodic axes: clamp onto the virtual ring [-1, n_i]; the cell start stays in [-1, n_i - 1]
    clamped = np.where(per, p, np.clip(p, -1.0, shape - 0.0))
    lo = np.floor(clamped)
    lo = np.where(per, lo, np.minimum(lo, shape - 1))
    frac = clamped - lo
    nan_pt = np.isnan(p).any(axis=1)
    if nan_pt.any():
        lo[nan_pt] = 0.0
        frac[nan_pt] = np.nan
    extra = v.shape[n:]
    idx = lo.astype(np.int64)[:, None, :] + _offsets(n)[None]  # (m, 2**n, n)
    if per.any():
        idx = np.where(per, np.mod(idx, shape), idx)
    inside = np.all((idx >= 0) & (idx < shape), axis=2)
    strides = np.ones(n, np.int64)
    for i in range(n - 2, -1, -1):
        strides[i] = strides[i + 1] * shape[i + 1]
    flat = np.where(inside, idx @ strides, 0)
    got = v.reshape((-1,) + extra)[flat]
    mask = inside.reshape(inside.shape + (1,) * len(extra))
    corners = np.where(mask, got, fill)
    if nan_pt.any():
        corners[nan_pt] = np.nan
    return corners, frac


@functools.lru_cache(maxsize=8)
def _offsets(n: int) -> NDArray[np.int64]:
    """Corner offsets (2**n, n): row c has bit i of c in column i."""
    c = np.arange(2**n)[:, None]
    out = (c >> np.arange(n)[None, :]) & 1
    out.setflags(write=False)
    return out


def _weights(frac: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """n-linear weights (m, 2**n) and their derivatives (m, 2**n, n) w.r.t. each coordinate."""
    m, n = frac.shape
    bits = _offsets(n).astype(bool)  # (2**n, n)
    f = np.where(bits[None], frac[:, None, :], 1.0 - frac[:, None, :])  # (m, 2**n, n)
    w = f.prod(axis=2)
    dw = np.empty((m, 2**n, n))
    sign = np.where(bits, 1.0, -1.0)
    for j in range(n):
        others = sign[None, :, j] * np.ones((m, 2**n))
        for i in range(n):
            if i != j:
                others = others * f[:, :, i]
        dw[:, :, j] = others
    return w, dw


def _drop_unweighted(w: NDArray[np.float64], corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """Zero the corners of weight 0, so that a NaN ``fill`` does not leak onto the last node."""
    mask = (w == 0).reshape(w.shape + (1,) * (corners.ndim - 2))
    return np.where(mask & ~np.isnan(w).reshape(mask.shape), 0.0, corners)


def _flatten_points(index: ArrayLike) -> tuple[NDArray[np.float64], tuple[int, ...]]:
    p = np.asarray(index, dtype=float)
    if p.ndim < 1:
        raise ValueError("index must have a last axis of length n (the grid dimension)")
    return p.reshape(-1, p.shape[-1]), p.shape[:-1]


def interpolate(
    values: ArrayLike,
    index: ArrayLike,
    *,
    fill: float = np.nan,
    periodic: bool | Sequence[bool] = False,
) -> NDArray[np.float64]:
    """n-linear interpolation of a node field at fractional node indices.

    Parameters
    ----------
    values : array_like, shape ``(*grid, *extra)``
        Node field (a value function: ``extra = ()``; a policy: ``extra = (n,)``).
    index : array_like, shape ``(..., n)``
        Fractional node indices in axis order.
    fill : float
        Value beyond the array's edge (use ``world.edge_cost`` for values, 0 for policies).
        Default NaN: points more than one node outside the array read NaN-mixed values.
    periodic : bool or sequence of n bools
        Axes that wrap around.

    Returns
    -------
    ndarray, shape ``(..., *extra)``
        Interpolated values; NaN where an index is NaN.
    """
    p, lead = _flatten_points(index)
    corners, frac = cell_corners(values, p, fill=fill, periodic=periodic)
    w, _ = _weights(frac)
    out = np.einsum("mc,mc...->m...", w, _drop_unweighted(w, corners))
    return out.reshape(lead + out.shape[1:])


def interpolate_gradient(
    values: ArrayLike,
    index: ArrayLike,
    *,
    fill: float = np.nan,
    periodic: bool | Sequence[bool] = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """n-linear interpolation and its gradient with respect to the index coordinates.

    Parameters are those of :func:`interpolate`.

    Returns
    -------
    value : ndarray, shape ``(..., *extra)``
    gradient : ndarray, shape ``(..., *extra, n)``
        ``∂value/∂index_i`` in axis order (per node step; divide by ``spacing`` for per metre).
        On a cell face the cell on the ``+`` side (``floor``) is used.
    """
    p, lead = _flatten_points(index)
    corners, frac = cell_corners(values, p, fill=fill, periodic=periodic)
    w, dw = _weights(frac)
    val = np.einsum("mc,mc...->m...", w, _drop_unweighted(w, corners))
    grad = np.einsum("mcj,mc...->m...j", dw, corners)
    return val.reshape(lead + val.shape[1:]), grad.reshape(lead + grad.shape[1:])


def sample_field(
    world: World,
    values: ArrayLike,
    points: ArrayLike,
    *,
    fill: float | None = None,
    gradient: bool = False,
) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Interpolate a node field of ``world`` at world points ``(x, y, ...)``.

    Parameters
    ----------
    world : World
        Gives spacing, origin and periodic axes.
    values : array_like, shape ``(*world.shape, *extra)``
        Node field.
    points : array_like, shape ``(..., n)``
        World points in coordinate order ``(x, y, ...)``, metres.
    fill : float, optional
        Value beyond the array's edge; default ``world.edge_cost``.
    gradient : bool
        Also return the gradient, in **world coordinate order** ``(x, y, ...)`` and per metre.

    Returns
    -------
    value : ndarray, shape ``(..., *extra)``
    gradient : ndarray, shape ``(..., *extra, n)``, only if ``gradient=True``
    """
    v = np.asarray(values, dtype=float)
    if v.shape[: world.ndim] != world.shape:
        raise ValueError(
            f"values must start with the world's shape {world.shape}; got shape {v.shape}"
        )
    idx = world.to_index(points)
    f = world.edge_cost if fill is None else float(fill)
    if not gradient:
        return interpolate(v, idx, fill=f, periodic=world.periodic)
    val, g = interpolate_gradient(v, idx, fill=f, periodic=world.periodic)
    return val, g[..., ::-1] / world.spacing


def unresolved_axes(corners: NDArray[np.float64], rtol: float) -> NDArray[np.bool_]:
    """Which gradient components of a cell are round-off only: the one "is the field flat here"
    test of :mod:`hjbplan.paths` (descent and vehicles).

    Component ``i`` is unresolved where every corner difference along axis ``i`` is at most
    ``rtol`` times the largest corner magnitude of the cell.

    Parameters
    ----------
    corners : ndarray, shape ``(m, 2**n)``
        Corner values from :func:`cell_corners` (bit ``i`` of the corner number = axis ``i``).
    rtol : float
        Relative tolerance (1e-12 in the path followers).

    Returns
    -------
    ndarray of bool, shape ``(m, n)``

    Examples
    --------
    >>> import numpy as np
    >>> unresolved_axes(np.array([[1.0, 1.0, 2.0, 2.0]]), 1e-12).tolist()  # varies along axis 1
    [[True, False]]
    """
    c = np.asarray(corners, dtype=float)
    m, k = c.shape
    n = k.bit_length() - 1
    scale = np.abs(c).max(axis=1)
    out = np.empty((m, n), bool)
    for i in range(n):
        lo = [j for j in range(k) if not (j >> i) & 1]
        hi = [j | (1 << i) for j in lo]
        r = np.abs(c[:, hi] - c[:, lo]).max(axis=1)
        out[:, i] = ~(r > rtol * scale)
    return out

"""The convergence theorems as experiments (section III).

* Theorem 3.2 (discrete): for a fixed grid, ``max|J_σ^δ − Φ^δ| → 0`` as σ → ∞. We measure it, with
  the discrete H¹ distance, on a map over a range of σ and fit the slope in log-log (it is 2: the
  deviation U = J − Φ solves a system whose σ²/2-weighted Laplacian balances O(1) terms). The
  observed constant ``σ²·max|J_σ − Φ|`` is reported.
* Theorem 3.1 (continuous) and the diagram of section III: on a fixed physical domain, J_σ^δ → J_σ
  as δ → 0 for each σ and Φ^δ → Φ; so ``‖J_σ^δ − Φ^δ‖`` approaches ``‖J_σ − Φ‖``, which falls with
  σ. We tabulate both limits.

All functions are pure: they return dataclasses; printing and plotting live in the CLI and
:mod:`hjbplan.plotting`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..solvers.harmonic import solve_harmonic
from ..solvers.hjb import solve_hjb
from ..world import World

__all__ = [
    "h1_distance",
    "SigmaSweep",
    "sigma_sweep",
    "RefinementStudy",
    "refinement_study",
    "unit_square_world",
]


def h1_distance(a: NDArray[np.float64], b: NDArray[np.float64], spacing: float) -> float:
    """Discrete H¹ distance ``(δⁿ Σ e² + δⁿ Σ_edges ((e(x+e_i) − e(x))/δ)²)^½`` of ``e = a − b``.

    Both fields live on the same grid (boundary nodes included; there ``e`` is 0 when both hold C).
    """
    e = np.asarray(a, float) - np.asarray(b, float)
    vol = spacing**e.ndim
    total = np.sum(e * e)
    for ax in range(e.ndim):
        g = np.diff(e, axis=ax) / spacing
        total += np.sum(g * g)
    return float(np.sqrt(vol * total))


@dataclass(frozen=True)
class SigmaSweep:
    """max|J_σ − Φ| and the H¹ distance against σ on one map (Theorem 3.2)."""

    sigmas: NDArray[np.float64]
    max_dev: NDArray[np.float64]
    h1_dev: NDArray[np.float64]
    slope_max: float
    slope_h1: float
    constant: NDArray[np.float64]  # σ²·max|J_σ − Φ|
    gamma: float


def _slope(x, y) -> float:
    return float(-np.polyfit(np.log(x), np.log(y), 1)[0])


def sigma_sweep(world: World, sigmas, *, gamma: float = 0.95, control: str = "paper") -> SigmaSweep:
    """Solve J_σ for each σ (reusing one Φ) and measure its distance to Φ."""
    sigmas = np.asarray(sigmas, dtype=float)
    phi = solve_harmonic(world, tol=1e-14)
    md, hd = [], []
    for s in sigmas:
        sol = solve_hjb(world, sigma=s, gamma=gamma, control=control, harmonic=phi)
        dev = sol.deviation if sol.deviation is not None else sol.value - phi.value
        md.append(float(np.max(np.abs(dev))))
        hd.append(h1_distance(dev, 0.0 * dev, world.spacing))
    md, hd = np.array(md), np.array(hd)
    return SigmaSweep(sigmas, md, hd, _slope(sigmas, md), _slope(sigmas, hd), sigmas**2 * md, gamma)


def unit_square_world(M: int) -> World:
    """A fixed physical domain [0, 1]² on an (M+1)² grid (δ = 1/M): a goal disc of radius 0.1 at
    (0.8, 0.8) and a wall from (0.2, 0.5) to (0.65, 0.5) (thickness 0.05, at least one cell)."""
    h = 1.0 / M
    y, x = np.mgrid[0 : M + 1, 0 : M + 1] * h
    goal = np.hypot(x - 0.8, y - 0.8) <= 0.1 + 1e-12
    half = max(0.025, 0.5 * h + 1e-12)
    ob = (np.abs(y - 0.5) <= half) & (x >= 0.2 - 1e-12) & (x <= 0.65 + 1e-12)
    return World(ob, goal, spacing=h)


@dataclass(frozen=True)
class RefinementStudy:
    """‖J_σ^δ − Φ^δ‖ (max and H¹) on a grid of δ × σ, and δ-convergence of J_σ^δ itself."""

    Ms: tuple[int, ...]
    sigmas: NDArray[np.float64]
    max_dev: NDArray[np.float64]  # (len(Ms), len(sigmas))
    h1_dev: NDArray[np.float64]
    successive: NDArray[np.float64]  # discrete L² norm of J^δ − J^(δ/2) on the coarse nodes
    slope_sigma_h1: NDArray[np.float64]  # fitted σ-slope of the H¹ distance per δ (large-σ half)
    gamma: float


def refinement_study(Ms=(16, 32, 64), sigmas=(0.1, 0.3, 1.0, 3.0, 10.0, 30.0), *, gamma: float = 0.95,
                     control: str = "paper") -> RefinementStudy:
    """δ → 0 at several σ on :func:`unit_square_world` (Theorem 3.1 seen numerically)."""
    sigmas = np.asarray(sigmas, dtype=float)
    Ms = tuple(int(m) for m in Ms)
    md = np.zeros((len(Ms), sigmas.size))
    hd = np.zeros_like(md)
    fields = []
    for i, M in enumerate(Ms):
        w = unit_square_world(M)
        phi = solve_harmonic(w, tol=1e-14)
        row = []
        for j, s in enumerate(sigmas):
            J = solve_hjb(w, sigma=s, gamma=gamma, control=control, harmonic=phi).value
            md[i, j] = np.max(np.abs(J - phi.value))
            hd[i, j] = h1_distance(J, phi.value, w.spacing)
            row.append(J)
        fields.append(row)
    succ = np.zeros((len(Ms) - 1, sigmas.size))
    for i in range(len(Ms) - 1):
        r = Ms[i + 1] // Ms[i]
        for j in range(sigmas.size):
            e = fields[i][j] - fields[i + 1][j][::r, ::r]
            succ[i, j] = np.sqrt(np.sum(e * e)) / Ms[i]
    big = sigmas >= np.median(sigmas)
    slopes = np.array([_slope(sigmas[big], hd[i, big]) for i in range(len(Ms))])
    return RefinementStudy(Ms, sigmas, md, hd, succ, slopes, gamma)

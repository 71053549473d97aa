"""Placement of the first-level models in the parameter box (Section 3.3.1).

* :func:`box_vertices` -- the 2^p corners (eq. 3.43 with nu_l = 2).
* :func:`grid` -- the Cartesian grid of eq. (3.43)-(3.44).
* :func:`explicit` -- a given list, validated against the box.
* :func:`low_discrepancy` -- a scrambled Sobol or Halton design (scipy.stats.qmc).
* :func:`enclosing_simplex` -- p + 1 vertices of a simplex containing the box:
  the fewest models whose convex hull is guaranteed to hold every parameter
  in the box (Theorem 3.2's premise), at the price of vertices outside it.
* :func:`hull_distance` -- whether a point lies in the convex hull of a
  placement (an LP) and how far it is from it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike, NDArray
from scipy.stats import qmc

from .projection import check_box

__all__ = [
    "HullDistance",
    "box_vertices",
    "enclosing_simplex",
    "explicit",
    "grid",
    "hull_distance",
    "low_discrepancy",
]

FloatArray = NDArray[np.float64]
MAX_VERTEX_DIM = 20


def box_vertices(lower: ArrayLike, upper: ArrayLike) -> FloatArray:
    """All 2^p corners of the box, shape (2^p, p), in binary counting order."""
    lo, hi = check_box(lower, upper)
    p = lo.size
    if p > MAX_VERTEX_DIM:
        raise ValueError(f"2^{p} vertices is too many; use enclosing_simplex or qmc")
    bits = np.array(list(itertools.product((0, 1), repeat=p)), dtype=float)
    return lo + bits * (hi - lo)


def grid(lower: ArrayLike, upper: ArrayLike, counts: ArrayLike) -> FloatArray:
    """Cartesian grid with ``counts[l]`` points per parameter, ends included (3.43-3.44)."""
    lo, hi = check_box(lower, upper)
    nu = np.asarray(counts, dtype=int).reshape(-1)
    if nu.size != lo.size or np.any(nu < 1):
        raise ValueError(f"grid needs {lo.size} counts >= 1, got {nu.tolist()}")
    axes = [np.linspace(a, b, int(k)) if k > 1 else np.array([0.5 * (a + b)])
            for a, b, k in zip(lo, hi, nu)]
    return np.array(list(itertools.product(*axes)), dtype=float)


def explicit(models: ArrayLike, lower: ArrayLike, upper: ArrayLike,
             allow_outside: bool = False) -> FloatArray:
    """Validate an explicit (N, p) list of models against the box."""
    lo, hi = check_box(lower, upper)
    M = np.atleast_2d(np.asarray(models, dtype=float))
    if M.shape[1] != lo.size:
        raise ValueError(f"models have {M.shape[1]} parameters, the box has {lo.size}")
    if not np.all(np.isfinite(M)):
        raise ValueError("models must be finite")
    if not allow_outside:
        bad = np.nonzero(np.any((M < lo) | (M > hi), axis=1))[0]
        if bad.size:
            raise ValueError(f"model {int(bad[0])} = {M[bad[0]].tolist()} lies outside the box")
    return M


def low_discrepancy(lower: ArrayLike, upper: ArrayLike, n: int,
                    method: str = "sobol", seed: int = 0) -> FloatArray:
    """``n`` points of a scrambled, seeded Sobol or Halton sequence scaled to the box."""
    lo, hi = check_box(lower, upper)
    if n < 1:
        raise ValueError("need at least one model")
    if method == "sobol":
        sampler: qmc.QMCEngine = qmc.Sobol(d=lo.size, scramble=True, seed=seed)
    elif method == "halton":
        sampler = qmc.Halton(d=lo.size, scramble=True, seed=seed)
    else:
        raise ValueError(f"unknown low-discrepancy method {method!r} (sobol or halton)")
    pts = sampler.random(n)
    return qmc.scale(pts, lo, hi) if np.all(hi > lo) else lo + pts * (hi - lo)


def enclosing_simplex(lower: ArrayLike, upper: ArrayLike) -> FloatArray:
    """p + 1 vertices of the corner simplex that contains the box.

    Vertices ``lower`` and ``lower + p (upper_i - lower_i) e_i``: a box point
    with normalized coordinates ``s in [0, 1]^p`` has ``sum s_i <= p`` and so
    is a convex combination of them. All but the first vertex lie outside the box.
    """
    lo, hi = check_box(lower, upper)
    p = lo.size
    V = np.tile(lo, (p + 1, 1))
    V[1:] += np.diag(p * (hi - lo))
    return V


@dataclass(frozen=True)
class HullDistance:
    """Result of :func:`hull_distance`."""

    inside: bool
    distance: float  #: Euclidean distance to the hull
    weights: FloatArray  #: convex weights of the nearest hull point
    nearest: FloatArray  #: nearest point of the hull


def hull_distance(point: ArrayLike, models: ArrayLike, tol: float = 1e-9) -> HullDistance:
    """Membership (LP) and Euclidean distance of ``point`` to conv(models).

    Membership is decided by the feasibility LP ``M^T lam = point, lam >= 0,
    sum lam = 1`` (scipy's HiGHS). The distance is the minimum of
    ``||M^T lam - point||`` over the simplex, solved by SLSQP from the LP's
    answer or the uniform weights.
    """
    x = np.asarray(point, dtype=float).reshape(-1)
    M = np.atleast_2d(np.asarray(models, dtype=float))
    if M.shape[1] != x.size:
        raise ValueError(f"point has {x.size} entries, models have {M.shape[1]}")
    N = M.shape[0]
    A_eq = np.vstack([M.T, np.ones((1, N))])
    b_eq = np.concatenate([x, [1.0]])
    lp = scipy.optimize.linprog(np.zeros(N), A_eq=A_eq, b_eq=b_eq,
                                bounds=[(0, None)] * N, method="highs")
    if lp.status == 0:
        lam = np.clip(lp.x, 0.0, None)
        lam /= lam.sum()
        return HullDistance(True, 0.0, lam, lam @ M)
    scale = max(1.0, float(np.max(np.abs(M))), float(np.max(np.abs(x))))
    Ms, xs = M / scale, x / scale

    def obj(lam: FloatArray) -> float:
        r = lam @ Ms - xs
        return float(r @ r)

    def jac(lam: FloatArray) -> FloatArray:
        return 2.0 * Ms @ (lam @ Ms - xs)

    res = scipy.optimize.minimize(
        obj, np.full(N, 1.0 / N), jac=jac, method="SLSQP",
        bounds=[(0.0, 1.0)] * N,
        constraints=[{"type": "eq", "fun": lambda lam: float(np.sum(lam) - 1.0),
                      "jac": lambda lam: np.ones(N)}],
        options={"ftol": 1e-16, "maxiter": 500},
    )
    lam = np.clip(res.x, 0.0, None)
    lam /= lam.sum()
    near = lam @ M
    dist = float(np.linalg.norm(near - x))
    return HullDistance(dist <= tol * scale, dist, lam, near)

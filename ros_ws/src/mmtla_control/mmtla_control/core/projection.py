"""Projections used by the adaptation laws.

Three operators keep the adaptive quantities where the theory needs them:

* :func:`project_box` -- Euclidean projection onto the parameter box
  ``S_theta = [lower, upper]`` (eq. 3.61's ``Proj``); applied after every
  integration step so that every first-level estimate stays inside the box.
* :func:`project_rate` -- the continuous-time projection operator of the
  adaptive law (Sastry & Bodson, ref. [48] of the thesis): a rate component
  that would push an estimate already on the boundary outwards is zeroed.
* :func:`project_simplex` -- Euclidean projection onto the probability simplex
  ``{w : w >= 0, sum w = 1}`` for the second-level weights (Theorem 3.3's
  conditions), by the exact sort-based algorithm (Held, Wolfe & Crowder 1974;
  Duchi et al. 2008).

All three are vectorized: leading axes are batch axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["check_box", "project_box", "project_rate", "project_simplex"]

FloatArray = NDArray[np.float64]


def check_box(lower: ArrayLike, upper: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Validate and return a parameter box as two float arrays.

    Raises
    ------
    ValueError
        If the bounds differ in shape, are not finite, or are not ordered.
    """
    lo = np.asarray(lower, dtype=float).reshape(-1)
    hi = np.asarray(upper, dtype=float).reshape(-1)
    if lo.shape != hi.shape:
        raise ValueError(f"box bounds differ in length: {lo.size} lower vs {hi.size} upper")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("box bounds must be finite")
    bad = np.nonzero(lo > hi)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"box bounds inverted at index {i}: lower {lo[i]} > upper {hi[i]}")
    return lo, hi


def project_box(theta: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> FloatArray:
    """Euclidean projection of ``theta`` (shape (..., p)) onto the box.

    Idempotent and non-expansive (it is the nearest-point map of a convex set).
    """
    return np.clip(np.asarray(theta, dtype=float), lower, upper)


def project_rate(
    theta: ArrayLike, dtheta: ArrayLike, lower: ArrayLike, upper: ArrayLike
) -> FloatArray:
    """Projection operator of the adaptive law for a box and a diagonal gain.

    Components of ``dtheta`` that point out of the box at an estimate lying on
    (or beyond) the boundary are set to zero; all others pass unchanged. For a
    box with a diagonal adaptation gain this is the exact projection of the
    gradient onto the tangent cone, so ``V = e'Pe + thetatilde' Gamma^-1
    thetatilde`` still does not increase (thesis Section 3.2.2, ref. [48]).
    """
    th = np.asarray(theta, dtype=float)
    d = np.array(dtheta, dtype=float, copy=True)
    out = ((th <= lower) & (d < 0.0)) | ((th >= upper) & (d > 0.0))
    d[out] = 0.0
    return d


def project_simplex(w: ArrayLike) -> FloatArray:
    """Euclidean projection of ``w`` (shape (..., N)) onto the probability simplex.

    Sort-based exact algorithm: with ``u`` sorted descending and ``rho`` the
    largest index with ``u_rho - (sum_{i<=rho} u_i - 1)/rho > 0``, the result is
    ``max(w - tau, 0)`` with ``tau = (sum_{i<=rho} u_i - 1)/rho``.
    Non-finite entries raise ``ValueError``: a NaN weight must never propagate.
    """
    v = np.asarray(w, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError("cannot project non-finite weights onto the simplex")
    # The projection is invariant to adding a constant to every entry: shifting the
    # largest entry to 0 keeps the cumulative sums well conditioned for any magnitude.
    # Then tau >= -1, so entries below -1 project to 0 whatever they are: flooring them
    # at -2 changes nothing and keeps the sums from overflowing.
    v = np.maximum(v - np.max(v, axis=-1, keepdims=True), -2.0)
    n = v.shape[-1]
    u = -np.sort(-v, axis=-1)
    css = np.cumsum(u, axis=-1) - 1.0
    ind = np.arange(1, n + 1, dtype=float)
    cond = u - css / ind > 0.0
    rho = n - 1 - np.argmax(cond[..., ::-1], axis=-1)
    tau = np.take_along_axis(css, rho[..., None], axis=-1) / (rho[..., None] + 1.0)
    return np.maximum(v - tau, 0.0)

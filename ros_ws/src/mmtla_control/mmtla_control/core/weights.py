"""Second level: adaptive convex weights over the first-level models.

Implements eq. (3.45)-(3.61) (Han & Narendra 2012, ref. [20]). If the true
parameter is a convex combination of the initial models and every model shares
``A``, ``P``, ``Gamma`` and starts with zero state error, the constant weights
``w`` with ``sum_j w_j theta_j(0) = theta`` also give ``E(t) w = 0`` for all
``t`` (eq. 3.47-3.48), ``E = [e_1 ... e_N]``. Writing ``w = (psi, 1 - sum psi)``
and ``Ebar = [e_1 - e_N, ..., e_{N-1} - e_N]`` turns ``E w = 0`` into
``Ebar psi = -e_N`` (eq. 3.50) and the gradient law (3.57) into::

    psi' = -gamma_w Ebar^T (Ebar psi + e_N) = -gamma_w Ebar^T E w

(the thesis has ``gamma_w = 1``). With ``normalized=True`` the right-hand side
is divided by ``eps + ||E||_F^2``, which makes the law independent of the size
of the errors and bounds its rate by ``2 gamma_w``. After each step ``w`` is
projected onto the probability simplex and ``theta_s = Proj_box(sum_j w_j
theta_j)`` (eq. 3.59, 3.61).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .projection import project_box, project_simplex

__all__ = ["SecondLevelWeights"]

FloatArray = NDArray[np.float64]


class SecondLevelWeights:
    """Adaptive convex weights ``w`` (w >= 0, sum w = 1).

    Parameters
    ----------
    N : int
        Number of first-level models. ``N = 1`` is a pass-through.
    gamma : float
        Adaptation gain ``gamma_w`` of the weight law.
    w0 : (N,) array_like, optional
        Initial weights (projected onto the simplex); uniform if omitted.
    normalized : bool
        Use the normalized gradient (see module docstring).
    eps : float
        Regularization of the normalization.
    """

    def __init__(
        self,
        N: int,
        gamma: float = 1.0,
        w0: ArrayLike | None = None,
        normalized: bool = True,
        eps: float = 1e-12,
    ) -> None:
        if N < 1:
            raise ValueError("the bank needs at least one model")
        if not (np.isfinite(gamma) and gamma >= 0.0):
            raise ValueError("weight gain gamma_w must be finite and >= 0")
        self.N = int(N)
        self.gamma = float(gamma)
        self.normalized = bool(normalized)
        self.eps = float(eps)
        if w0 is None:
            w = np.full(self.N, 1.0 / self.N)
        else:
            w = np.asarray(w0, dtype=float).reshape(-1)
            if w.size != self.N:
                raise ValueError(f"w0 has {w.size} entries, expected {self.N}")
            w = project_simplex(w)
        self.w0 = w.copy()
        self.w = w.copy()

    def reset(self) -> None:
        """Return to the initial weights."""
        self.w = self.w0.copy()

    def derivative(self, w: FloatArray, E: FloatArray) -> FloatArray:
        """Right-hand side of the weight law for errors ``E`` of shape (N, n)."""
        if self.N == 1:
            return np.zeros(1)
        s = w @ E  # sum_j w_j e_j, shape (n,)
        g = (E[:-1] - E[-1]) @ s  # Ebar^T E w, shape (N-1,)
        if self.normalized:
            g = g / (self.eps + float(np.sum(E * E)))
        dw = np.empty(self.N)
        dw[:-1] = -self.gamma * g
        dw[-1] = self.gamma * float(np.sum(g))
        return dw

    def step(self, E: ArrayLike, dt: float, substeps: int = 1) -> None:
        """Advance by ``dt`` with ``E`` held (RK4), then project onto the simplex.

        With ``E`` held the law is linear, ``w' = L w``; an RK4 step is
        ``w + h L (w + h/2 L (w + h/3 L (w + h/4 L w)))``.
        """
        if self.N == 1:
            return
        Ev = np.asarray(E, dtype=float)
        if not np.all(np.isfinite(Ev)):
            raise FloatingPointError("non-finite identification errors")
        scale = self.gamma
        if self.normalized:
            scale /= self.eps + float(np.sum(Ev * Ev))
        C = (Ev[:-1] - Ev[-1]) @ Ev.T  # Ebar^T E, shape (N-1, N)
        L = np.empty((self.N, self.N))
        L[:-1] = -scale * C
        L[-1] = scale * C.sum(axis=0)
        h = dt / substeps
        w = self.w
        for _ in range(substeps):
            v = w + (h / 4.0) * (L @ w)
            v = w + (h / 3.0) * (L @ v)
            v = w + (h / 2.0) * (L @ v)
            w = w + h * (L @ v)
        self.w = project_simplex(w)

    def combine(self, theta: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> FloatArray:
        """Second-level estimate ``theta_s = Proj_box(sum_j w_j theta_j)`` (eq. 3.61)."""
        return project_box(self.w @ np.asarray(theta, dtype=float), lower, upper)

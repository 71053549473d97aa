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
of the errors and bounds its rate by ``2 gamma_w``; ``eps`` is the squared error
size below which the errors are treated as uninformative (the law slows down
instead of amplifying residuals). After each step ``w`` is projected onto the
probability simplex and ``theta_s = Proj_box(sum_j w_j theta_j)`` (eq. 3.59, 3.61).

``method="algebraic"`` is Han & Narendra's least-squares alternative: with the
information matrix ``R(t) = int_0^t exp(-lambda (t - tau)) E^T E dtau`` the true
weights satisfy ``R w = 0``, and ``w = argmin_{w in simplex} w^T R w`` is found
by projected-gradient iterations warm-started at the previous weights.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kernels import weights_gradient_step
from .projection import project_box, project_simplex

__all__ = ["SecondLevelWeights", "simplex_qp"]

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
        eps: float = 1e-6,
        method: str = "gradient",
        forgetting: float = 1.0,
        iterations: int = 20,
    ) -> None:
        if N < 1:
            raise ValueError("the bank needs at least one model")
        if not (np.isfinite(gamma) and gamma >= 0.0):
            raise ValueError("weight gain gamma_w must be finite and >= 0")
        self.N = int(N)
        self.gamma = float(gamma)
        self.normalized = bool(normalized)
        if not (np.isfinite(eps) and eps > 0.0):
            raise ValueError("normalization floor eps must be > 0")
        self.eps = float(eps)
        if method not in ("gradient", "algebraic"):
            raise ValueError(f"unknown weight method {method!r} (gradient or algebraic)")
        if not forgetting > 0.0:
            raise ValueError("forgetting rate must be > 0")
        self.method = method
        self.forgetting = float(forgetting)
        self.iterations = int(iterations)
        self.R = np.zeros((self.N, self.N))
        #: Periods in which the law was too stiff for RK4 and was solved exactly.
        self.exact_steps = 0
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
        self.R = np.zeros((self.N, self.N))
        self.exact_steps = 0

    def reseed(self, w: ArrayLike | None = None) -> None:
        """Restart the second level at ``w`` (projected onto the simplex; ``w0`` if omitted).

        Used by jump-aware MMTLA after the first-level models are re-seeded: the
        errors the weights (and the information matrix ``R`` of the algebraic
        method) have learned from belong to the old parameter, so ``R`` is
        cleared too. ``exact_steps`` keeps counting over the run.
        """
        if w is None:
            self.w = self.w0.copy()
        else:
            wv = np.asarray(w, dtype=float).reshape(-1)
            if wv.size != self.N:
                raise ValueError(f"w has {wv.size} entries, expected {self.N}")
            self.w = project_simplex(wv)
        self.R = np.zeros((self.N, self.N))

    def drop(self, which: ArrayLike) -> None:
        """Give the models of the boolean mask ``which`` weight zero, renormalized.

        The remaining weights are rescaled to sum to one (the nearest point of the
        face of the simplex that excludes the dropped models, along the rays from
        the origin). If every model with weight is dropped, the weights restart at
        ``w0`` restricted to the kept models (uniform over them if ``w0`` gives them
        nothing).

        Jump-aware MMTLA re-adds each dropped model elsewhere, with zero state error.
        The information matrix ``R`` of the algebraic method keeps the dropped
        model's rows and columns as the re-added model's prior, fading at the
        forgetting rate: cleared, they would make the new model free in ``w^T R w``
        (``R_jj = 0``), and the minimizer would hand it the weight before any error
        of it has been seen.
        """
        mask = np.asarray(which, dtype=bool).reshape(-1)
        if mask.size != self.N:
            raise ValueError(f"model mask has {mask.size} entries, expected {self.N}")
        if mask.all():
            raise ValueError("cannot drop every model of the bank")
        w = np.where(mask, 0.0, self.w)
        tot = float(w.sum())
        if not tot > 0.0:
            w = np.where(mask, 0.0, self.w0)
            tot = float(w.sum())
            if not tot > 0.0:
                w = (~mask).astype(float)
                tot = float(w.sum())
        self.w = w / tot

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
        ``w + h L (w + h/2 L (w + h/3 L (w + h/4 L w)))``; when ``h ||L||`` is too large
        for RK4 the held law is solved exactly (counted in ``exact_steps``). Compiled:
        :func:`~mmtla_control.core.kernels.weights_gradient_step`.
        """
        if self.N == 1:
            return
        Ev = np.asarray(E, dtype=float)
        if not math.isfinite(float(Ev.sum())):
            raise FloatingPointError("non-finite identification errors")
        if self.method == "algebraic":
            self._algebraic_step(Ev, dt)
            return
        self.w, exact = weights_gradient_step(self.w, Ev, self.gamma, self.normalized,
                                              self.eps, float(dt), int(substeps))
        self.exact_steps += int(exact)

    def _algebraic_step(self, E: FloatArray, dt: float) -> None:
        lam = self.forgetting
        decay = np.exp(-lam * dt)
        self.R = decay * self.R + (1.0 - decay) / lam * (E @ E.T)
        R = self.R
        tr = float(np.trace(R))
        if tr <= self.eps:
            return  # no information yet: keep the weights
        self.w = simplex_qp(R + (1e-9 * tr) * np.eye(self.N), self.w)

    def combine(self, theta: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> FloatArray:
        """Second-level estimate ``theta_s = Proj_box(sum_j w_j theta_j)`` (eq. 3.61)."""
        return project_box(self.w @ np.asarray(theta, dtype=float), lower, upper)


def simplex_qp(R: FloatArray, w_prev: FloatArray, max_iter: int | None = None) -> FloatArray:
    """Exact minimizer of ``w' R w`` over the probability simplex (``R`` SPD).

    Active-set method: on a support ``S`` the equality-constrained minimizer is
    ``R_SS^-1 1 / (1' R_SS^-1 1)`` with multiplier ``mu = 1 / (1' R_SS^-1 1)``;
    negative entries leave ``S``, and an index outside ``S`` whose gradient
    ``(R w)_j`` is below ``mu`` (a KKT violation) enters it. Falls back to the
    previous weights if it does not settle in ``max_iter`` (default 4 N) rounds.
    """
    N = R.shape[0]
    support = np.ones(N, dtype=bool)
    for _ in range(max_iter or 4 * N):
        idx = np.nonzero(support)[0]
        z = np.linalg.solve(R[np.ix_(idx, idx)], np.ones(idx.size))
        mu = 1.0 / float(z.sum())
        wS = z * mu
        if float(wS.min()) < 0.0:
            support[idx[int(np.argmin(wS))]] = False
            continue
        w = np.zeros(N)
        w[idx] = wS
        grad = R @ w
        viol = np.where(support, np.inf, grad - mu)
        j = int(np.argmin(viol))
        if viol[j] >= -1e-12 * max(1.0, abs(mu)):
            return w
        support[j] = True
    return w_prev

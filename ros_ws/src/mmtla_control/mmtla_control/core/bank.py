"""First level: a bank of N identical observer-based estimation models.

Linear parameterization (eq. 3.40-3.42, and 5.20-5.22 for the MIMO form)::

    xhat_j' = A (xhat_j - x) + f0(x, u) + W(x, u) theta_j
    theta_j' = -Gamma W(x, u)^T P (xhat_j - x),      A^T P + P A = -Q

Nonlinear parameterization (eq. 4.28-4.30) for ``x_n' = (f0 + w_f.theta + g u) /
(w_d.theta)``::

    xhat_ij' = lambda_i (xhat_ij - x_i) + x_{i+1},  i < n
    xhat_nj' = lambda_n (xhat_nj - x_n) + (f0 + w_f.theta_j + g u) / d_j
    theta_j' = -Gamma phi_j e_nj,  phi_j = (w_f d_j - w_d (f0 + w_f.theta_j + g u)) / d_j^2

Every model shares ``A``, ``P`` and ``Gamma`` and starts with zero state error,
which is what makes the second level identifiable (see ``weights``).
All arithmetic is vectorized over the model axis: ``xhat`` is (N, n), ``theta``
is (N, p). One :meth:`step` integrates every model over one control period with
the measured state and the applied input held (zero-order hold), by RK4, and
then projects every estimate onto the box (eq. 3.61).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .integrate import rk4_step2
from .kernels import affine_bank_step
from .lyapunov import check_pd, is_hurwitz, lyapunov_P
from .projection import check_box, project_rate

__all__ = [
    "EstimatorBank",
    "LinearRegressorModel",
    "NonlinearEstimatorBank",
    "NonlinearRegressorModel",
    "check_gain",
]

FloatArray = NDArray[np.float64]


class LinearRegressorModel(Protocol):
    """What the bank needs of a linearly parameterized plant: ``x' = f0 + W theta``."""

    n: int
    p: int

    def regressor(self, x: FloatArray, u: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """Return ``(f0 (n,), W (n, p))`` at state ``x`` and input ``u``."""
        ...


class NonlinearRegressorModel(Protocol):
    """What the nonlinear bank needs: ``x_n' = (f0 + w_f.theta + g u)/(w_d.theta)``."""

    n: int
    p: int

    def np_terms(self, x: FloatArray) -> tuple[float, FloatArray, FloatArray, float]:
        """Return ``(f0, w_f (p,), w_d (p,), g)`` at state ``x``."""
        ...


def check_gain(Gamma: ArrayLike, p: int) -> FloatArray:
    """Adaptation gain as a (p, p) SPD matrix; a scalar or a vector means diagonal."""
    G = np.asarray(Gamma, dtype=float)
    if G.ndim == 0:
        G = np.full(p, float(G))
    if G.ndim == 1:
        if G.size != p:
            raise ValueError(f"adaptation gain has {G.size} entries, expected {p}")
        if np.any(~np.isfinite(G)) or np.any(G < 0.0):
            raise ValueError("adaptation gain entries must be finite and >= 0")
        return np.diag(G)
    if G.shape != (p, p):
        raise ValueError(f"adaptation gain must be ({p}, {p}), got {G.shape}")
    if np.allclose(G, 0.0):
        return G
    return check_pd(G, "adaptation gain Gamma")


class _BankBase:
    """State, projection bookkeeping and the RK4 step shared by both banks."""

    def __init__(
        self,
        n: int,
        p: int,
        lower: ArrayLike,
        upper: ArrayLike,
        theta0: ArrayLike,
        Gamma: ArrayLike,
        adapt: bool,
        project: bool = True,
    ) -> None:
        self.lower, self.upper = check_box(lower, upper)
        #: Project every first-level model onto the box after each step (the
        #: thesis's choice). ``False`` leaves the models free and projects only
        #: the combined estimate (eq. 3.61), as in Han & Narendra (2012).
        self.project = bool(project)
        if self.lower.size != p:
            raise ValueError(f"box has {self.lower.size} parameters, the model has {p}")
        th0 = np.atleast_2d(np.asarray(theta0, dtype=float))
        if th0.ndim != 2 or th0.shape[1] != p:
            raise ValueError(f"initial models must have shape (N, {p}), got {th0.shape}")
        if not np.all(np.isfinite(th0)):
            raise ValueError("initial models must be finite")
        outside = np.any((th0 < self.lower - 1e-12) | (th0 > self.upper + 1e-12), axis=1)
        if np.any(outside):
            j = int(np.nonzero(outside)[0][0])
            raise ValueError(
                f"initial model {j} = {th0[j].tolist()} lies outside the projection box "
                f"[{self.lower.tolist()}, {self.upper.tolist()}]"
            )
        self.n, self.p = n, p
        self.N = th0.shape[0]
        self.theta0 = th0.copy()
        self.Gamma = check_gain(Gamma, p) if adapt else np.zeros((p, p))
        self.adapt = adapt
        self.xhat = np.zeros((self.N, n))
        self.theta = th0.copy()
        #: Number of model-steps in which a projection was active (breaks the
        #: linearity the second level relies on; see ../shared notes).
        self.projection_count = 0

    def reset(self, x0: ArrayLike) -> None:
        """Restart every model at ``theta0`` with zero state error ``xhat_j = x0``."""
        self.xhat = np.tile(np.asarray(x0, dtype=float), (self.N, 1))
        self.theta = self.theta0.copy()
        self.projection_count = 0

    def reseed(self, x: ArrayLike, theta: ArrayLike | None = None,
               which: ArrayLike | None = None) -> int:
        """Restart models at new parameters with zero state error (jump-aware MMTLA).

        Sets ``xhat_j = x`` and ``theta_j`` to the rows of ``theta`` (clipped onto the
        box) for every model selected by ``which`` (a boolean mask over the N models;
        all models if omitted); ``theta`` is (N, p) and defaults to the initial
        placement ``theta0``. Vectorized over the bank: one masked assignment.

        With every model restarted at ``x`` the identification errors vanish at
        once, ``e_j(t_r) = 0``, so ``sum_j w_j e_j(t_r) = 0`` holds for *any*
        weights, and with ``theta0`` spanning the box the true parameter is again in
        the convex hull of the models: the two premises of Theorem 3.2 and of the
        constant-weight argument (eq. 3.46-3.48) hold again from ``t_r`` on.
        Returns the number of models restarted. ``projection_count`` is kept
        (it counts over the whole run).
        """
        xv = np.asarray(x, dtype=float).reshape(-1)
        if xv.size != self.n:
            raise ValueError(f"state has {xv.size} entries, the bank has {self.n}")
        th = self.theta0 if theta is None else np.asarray(theta, dtype=float)
        if th.shape != (self.N, self.p):
            raise ValueError(f"re-seeded models must have shape ({self.N}, {self.p}), "
                             f"got {th.shape}")
        if not np.all(np.isfinite(th)):
            raise ValueError("re-seeded models must be finite")
        mask = (np.ones(self.N, dtype=bool) if which is None
                else np.asarray(which, dtype=bool).reshape(-1))
        if mask.size != self.N:
            raise ValueError(f"model mask has {mask.size} entries, the bank has {self.N}")
        xhat = self.xhat.copy()
        theta_new = self.theta.copy()
        xhat[mask] = xv
        theta_new[mask] = np.minimum(np.maximum(th[mask], self.lower), self.upper)
        self.xhat, self.theta = xhat, theta_new
        return int(mask.sum())

    def errors(self, x: ArrayLike) -> FloatArray:
        """Identification errors ``e_j = xhat_j - x`` as an (N, n) array (eq. 3.41)."""
        return self.xhat - np.asarray(x, dtype=float)

    def finish(self, xhat: FloatArray, theta: FloatArray) -> None:
        """Accept a new state integrated elsewhere (checked, then projected)."""
        self._finish(xhat, theta)

    def _finish(self, xhat: FloatArray, theta: FloatArray) -> None:
        # A NaN or Inf anywhere makes the sum non-finite: one reduction checks all.
        if not math.isfinite(float(xhat.sum()) + float(theta.sum())):
            raise FloatingPointError("estimator bank state became non-finite")
        if not self.project:
            self.xhat, self.theta = xhat, theta
            return
        clipped = np.minimum(np.maximum(theta, self.lower), self.upper)
        moved = (clipped != theta).any(axis=1)
        self.projection_count += int(moved.sum())
        self.xhat, self.theta = xhat, clipped


class EstimatorBank(_BankBase):
    """Bank of observer-based models for a linearly parameterized plant (eq. 3.40-3.42).

    Parameters
    ----------
    model : LinearRegressorModel
        Supplies ``f0(x, u)`` and ``W(x, u)``.
    A : (n, n) array_like
        Hurwitz observer matrix, shared by every model.
    Gamma : float, (p,) or (p, p)
        Adaptation gain (the thesis uses identity).
    lower, upper : (p,) array_like
        Parameter box ``S_theta``.
    theta0 : (N, p) array_like
        Initial parameter vectors (the model placement).
    Q : (n, n) array_like, optional
        Right-hand side of the Lyapunov equation; identity if omitted.
    adapt : bool
        ``False`` freezes the parameters (fixed models of the switching baseline).
    """

    def __init__(
        self,
        model: LinearRegressorModel,
        A: ArrayLike,
        Gamma: ArrayLike,
        lower: ArrayLike,
        upper: ArrayLike,
        theta0: ArrayLike,
        Q: ArrayLike | None = None,
        adapt: bool = True,
        project: bool = True,
    ) -> None:
        super().__init__(model.n, model.p, lower, upper, theta0, Gamma, adapt, project)
        Am = np.atleast_2d(np.asarray(A, dtype=float))
        if Am.shape != (model.n, model.n):
            raise ValueError(f"observer matrix must be ({model.n}, {model.n}), got {Am.shape}")
        if not is_hurwitz(Am):
            raise ValueError("observer matrix A is not Hurwitz")
        self.model = model
        self.A = Am
        self.P = lyapunov_P(Am, Q)
        self._eye = np.eye(model.n + model.p)
        self._M0 = np.zeros((model.n + model.p, model.n + model.p))
        self._M0[: model.n, : model.n] = Am

    def derivative(
        self, xhat: FloatArray, theta: FloatArray, x: FloatArray, f0: FloatArray, W: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Right-hand side of (3.40) and (3.42) for all models at once."""
        e = xhat - x
        dxhat = e @ self.A.T + f0 + theta @ W.T
        if not self.adapt:
            return dxhat, np.zeros_like(theta)
        dtheta = -((e @ self.P) @ W) @ self.Gamma.T
        if not self.project:
            return dxhat, dtheta
        return dxhat, project_rate(theta, dtheta, self.lower, self.upper)

    def rhs(self, xhat: FloatArray, theta: FloatArray, x: FloatArray,
            u: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """Right-hand side at a continuously varying plant state and input."""
        f0, W = self.model.regressor(x, u)
        return self.derivative(xhat, theta, x, f0, W)

    def transition(self, x: FloatArray, f0: FloatArray, W: FloatArray,
                   h: float) -> tuple[FloatArray, FloatArray]:
        """RK4 transition ``z -> Phi z + psi`` of one model ``z = [xhat; theta]``.

        With ``x``, ``u`` held the unprojected bank is the affine system
        ``z' = M z + b``, ``M = [[A, W], [-Gamma W^T P, 0]]``,
        ``b = [f0 - A x; Gamma W^T P x]``, the same for every model. One classical
        RK4 step of it is exactly ``Phi = I + h M S``, ``psi = h S b`` with
        ``S = I + hM/2 + (hM)^2/6 + (hM)^3/24``, so the whole bank advances by
        one (N, n+p) x (n+p, n+p) product.
        """
        n, p = self.n, self.p
        M = self._M0.copy()
        M[:n, n:] = W
        b = np.empty(n + p)
        b[:n] = f0 - self.A @ x
        if self.adapt:
            GWP = self.Gamma @ W.T @ self.P
            M[n:, :n] = -GWP
            b[n:] = GWP @ x
        else:
            b[n:] = 0.0
        hM = h * M
        eye = self._eye
        S = eye + hM @ (eye + hM @ (eye + hM / 4.0) / 3.0) / 2.0
        return eye + hM @ S, h * (S @ b)

    def step(self, x: ArrayLike, u: ArrayLike | float, dt: float, substeps: int = 1) -> None:
        """Advance every model by ``dt`` with ``x`` and ``u`` held (RK4), then project.

        The arithmetic of :meth:`transition` and the box projection, compiled
        (:func:`~mmtla_control.core.kernels.affine_bank_step`).
        """
        xv = np.asarray(x, dtype=float)
        f0, W = self.model.regressor(xv, u)
        xhat, theta, moved, ok = affine_bank_step(
            self.xhat, self.theta, xv, np.asarray(f0, dtype=float), np.asarray(W, dtype=float),
            self.A, self.P, self.Gamma, self.adapt, dt / substeps, substeps, self.lower,
            self.upper, self.project)
        if not ok:
            raise FloatingPointError("estimator bank state became non-finite")
        self.projection_count += moved
        self.xhat, self.theta = xhat, theta


class NonlinearEstimatorBank(_BankBase):
    """Bank of estimation models for the nonlinear parameterization (eq. 4.28-4.30).

    ``d_min`` > 0 is a known lower bound of ``d(x, theta) / ||w_d(x)||_1``
    (assumption (i) of Section 4.2 says ``d > 0``; the ratio makes the bound
    independent of the size of ``w_d``): a model whose ``w_d.theta_j`` falls
    below ``d_min ||w_d||_1`` uses that floor instead, so no model divides by
    zero or flips the sign of the input gain. Each such use is counted in
    ``floor_count``.
    """

    def __init__(
        self,
        model: NonlinearRegressorModel,
        lambdas: ArrayLike,
        Gamma: ArrayLike,
        lower: ArrayLike,
        upper: ArrayLike,
        theta0: ArrayLike,
        d_min: float = 0.05,
        adapt: bool = True,
        project: bool = True,
    ) -> None:
        super().__init__(model.n, model.p, lower, upper, theta0, Gamma, adapt, project)
        lam = np.asarray(lambdas, dtype=float).reshape(-1)
        if lam.size != model.n or not np.all(lam < 0.0):
            raise ValueError(f"observer poles lambda must be {model.n} negative numbers")
        if not d_min > 0.0:
            raise ValueError("d_min must be > 0")
        self.model = model
        self.lambdas = lam
        self.d_min = float(d_min)
        self.floor_count = 0

    def reset(self, x0: ArrayLike) -> None:
        super().reset(x0)
        self.floor_count = 0

    def derivative(
        self,
        xhat: FloatArray,
        theta: FloatArray,
        x: FloatArray,
        u: float,
        terms: tuple[float, FloatArray, FloatArray, float],
    ) -> tuple[FloatArray, FloatArray]:
        """Right-hand side of (4.28) and (4.30) for all models at once."""
        f0, wf, wd, g = terms
        e = xhat - x
        dxhat = np.empty_like(xhat)
        dxhat[:, :-1] = self.lambdas[:-1] * e[:, :-1] + x[1:]
        d = np.maximum(theta @ wd, self.d_min * float(np.abs(wd).sum()))
        num = f0 + theta @ wf + g * u
        dxhat[:, -1] = self.lambdas[-1] * e[:, -1] + num / d
        if not self.adapt:
            return dxhat, np.zeros_like(theta)
        phi = (wf[None, :] * d[:, None] - wd[None, :] * num[:, None]) / (d * d)[:, None]
        dtheta = -(phi * e[:, -1:]) @ self.Gamma.T
        if not self.project:
            return dxhat, dtheta
        return dxhat, project_rate(theta, dtheta, self.lower, self.upper)

    def rhs(self, xhat: FloatArray, theta: FloatArray, x: FloatArray,
            u: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """Right-hand side at a continuously varying plant state and input."""
        return self.derivative(xhat, theta, x, float(u), self.model.np_terms(x))

    def note_state(self, x: FloatArray) -> None:
        """Count the models on the ``d`` floor at state ``x`` (joint integration)."""
        wd = self.model.np_terms(x)[2]
        self.floor_count += int(np.count_nonzero(self.theta @ wd < self.d_min * np.abs(wd).sum()))

    def step(self, x: ArrayLike, u: ArrayLike | float, dt: float, substeps: int = 1) -> None:
        """Advance every model by ``dt`` with ``x`` and ``u`` held."""
        xv = np.asarray(x, dtype=float)
        uu = float(np.asarray(u, dtype=float).reshape(-1)[0])
        terms = self.model.np_terms(xv)
        floor = self.d_min * float(np.abs(terms[2]).sum())
        self.floor_count += int(np.count_nonzero(self.theta @ terms[2] < floor))
        h = dt / substeps
        xhat, theta = self.xhat, self.theta

        def rhs(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
            return self.derivative(a, b, xv, uu, terms)

        for _ in range(substeps):
            xhat, theta = rk4_step2(rhs, xhat, theta, h)
        self._finish(xhat, theta)

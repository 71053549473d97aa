"""Extended Kalman filter (Appendix A.4) for the unmeasured states, on filterpy.

A continuous-discrete EKF: between samples the state is propagated by RK4 of
the nonlinear model ``x' = f(x, u, theta)`` with ``u`` held, the covariance by
the discretized Jacobian ``F_d = I + F h + (F h)^2 / 2`` of ``F = df/dx`` (A.4.2);
at a sample the encoder angles update it with the Joseph-form update of filterpy's
``ExtendedKalmanFilter.update``. The filter state lives in a filterpy
``ExtendedKalmanFilter``; since ``H`` only selects states, both steps run as
compiled kernels (:mod:`.kernels`), tested against filterpy's own update
(:meth:`ContinuousDiscreteEKF.update_filterpy`).

The thesis gives ``Q = 1/3``, ``R = 0.1/3`` and ``Gamma(0) = I`` for the
continuous-time filter (A.4.3). With ``noise_time="continuous"`` (default) they
are spectral densities and the sampled filter uses ``Q h`` and ``R / h``; with
``"discrete"`` they are taken as per-sample covariances. Which parameter vector
the EKF's model uses (the nominal one or the second-level estimate) is the
caller's choice at each :meth:`predict`.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike, NDArray

from .kernels import ekf_predict_covariance, ekf_update_selected
from .lyapunov import check_pd

__all__ = ["ContinuousDiscreteEKF", "StateModel"]

FloatArray = NDArray[np.float64]


class StateModel(Protocol):
    n: int

    def f(self, x: FloatArray, u: FloatArray, th: FloatArray) -> FloatArray: ...
    # optional: ``ekf_predict(x, u, th, h, P, Qd)``, an RK4 step of ``f`` plus the
    # covariance prediction in one compiled call (a faster equivalent)
    def jacobian(self, x: FloatArray, u: FloatArray, th: FloatArray) -> FloatArray: ...


def _cov(v: ArrayLike, n: int, name: str) -> FloatArray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.ndim == 1:
        if a.size != n or np.any(a <= 0) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must have {n} positive finite entries")
        return np.diag(a)
    if a.shape != (n, n):
        raise ValueError(f"{name} must be ({n}, {n}), got {a.shape}")
    return check_pd(a, name)


class ContinuousDiscreteEKF:
    """EKF over the model's states from measurements ``y = H x`` (selected states).

    Parameters
    ----------
    model : StateModel
        Supplies ``f`` and its Jacobian.
    measured : sequence of int
        Indices of the measured states (TRMS: pitch 0 and yaw 2).
    Q, R, P0 : scalar, vector or matrix
        Process and measurement noise, initial covariance (thesis: 1/3, 0.1/3, I).
    noise_time : {"continuous", "discrete"}
        How ``Q`` and ``R`` are read (see module docstring).
    x0 : array_like, optional
        Initial estimate (zeros).
    """

    def __init__(self, model: StateModel, measured: ArrayLike, Q: ArrayLike = 1.0 / 3.0,
                 R: ArrayLike = 0.1 / 3.0, P0: ArrayLike = 1.0,
                 noise_time: str = "continuous", x0: ArrayLike | None = None) -> None:
        if noise_time not in ("continuous", "discrete"):
            raise ValueError("noise_time must be 'continuous' or 'discrete'")
        n = model.n
        idx = np.asarray(measured, dtype=int).reshape(-1)
        if idx.size == 0 or np.any((idx < 0) | (idx >= n)):
            raise ValueError(f"measured state indices must lie in 0..{n - 1}")
        self.model = model
        self.n, self.m = n, idx.size
        self.H = np.zeros((idx.size, n))
        self.H[np.arange(idx.size), idx] = 1.0
        self._idx = idx.astype(np.int64)
        self.Qc = _cov(Q, n, "EKF process noise Q")
        self.Rc = _cov(R, idx.size, "EKF measurement noise R")
        self.P0 = _cov(P0, n, "EKF initial covariance P0")
        self.noise_time = noise_time
        self.x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).reshape(n)
        self.kf = ExtendedKalmanFilter(dim_x=n, dim_z=idx.size)
        self.rejected = 0
        self.reset()

    def reset(self) -> None:
        self.kf.x = self.x0.reshape(-1, 1).copy()
        self.kf.P = self.P0.copy()
        self.rejected = 0
        self._h = 0.0
        self._eye = np.eye(self.n)

    def set_noise(self, Q: ArrayLike | None = None, R: ArrayLike | None = None) -> None:
        """Replace Q and/or R (validated); the sampled versions follow at once."""
        if Q is not None:
            self.Qc = _cov(Q, self.n, "EKF process noise Q")
        if R is not None:
            self.Rc = _cov(R, self.m, "EKF measurement noise R")
        h = self._h
        if h:
            self._Qd = self.Qc * h if self.noise_time == "continuous" else self.Qc
            self._Rd = self.Rc / h if self.noise_time == "continuous" else self.Rc

    @property
    def x(self) -> FloatArray:
        """Current estimate, shape (n,)."""
        return self.kf.x[:, 0].copy()

    @property
    def P(self) -> FloatArray:
        return self.kf.P.copy()

    def predict(self, u: ArrayLike, theta: ArrayLike, dt: float) -> None:
        """Propagate over ``dt`` with ``u`` held, using the model at ``theta``."""
        uu = np.asarray(u, dtype=float)
        th = np.asarray(theta, dtype=float)
        if dt != self._h:
            self._Qd = self.Qc * dt if self.noise_time == "continuous" else self.Qc
            self._Rd = self.Rc / dt if self.noise_time == "continuous" else self.Rc
        x = self.kf.x[:, 0]
        fused = getattr(self.model, "ekf_predict", None)
        if fused is not None:  # the model's compiled RK4 + covariance step
            xn, P = fused(x, uu, th, float(dt), self.kf.P, self._Qd)
        else:  # any model with f and its Jacobian
            f = self.model.f
            k1 = f(x, uu, th)
            k2 = f(x + 0.5 * dt * k1, uu, th)
            k3 = f(x + 0.5 * dt * k2, uu, th)
            k4 = f(x + dt * k3, uu, th)
            xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            J = np.asarray(self.model.jacobian(x, uu, th), dtype=float)
            P = ekf_predict_covariance(self.kf.P, J, float(dt), self._Qd)
        # over Python floats: half the time of two numpy reductions on 6 + 36 values
        if not math.isfinite(sum(xn.tolist()) + sum(P.ravel().tolist())):
            raise FloatingPointError("EKF prediction became non-finite")
        self.kf.x = xn.reshape(-1, 1)
        self.kf.P = P
        self._h = dt

    def update(self, y: ArrayLike) -> bool:
        """Correct with the measured angles; a non-finite measurement is rejected."""
        z = np.asarray(y, dtype=float).reshape(-1)
        if z.size != self.m or not math.isfinite(float(z.sum())):
            self.rejected += 1
            return False
        R = self._Rd if self._h else self.Rc
        x, P = ekf_update_selected(self.kf.x[:, 0], self.kf.P, self._idx, z, R)
        self.kf.x = x.reshape(-1, 1)
        self.kf.P = P
        return True

    def update_filterpy(self, y: ArrayLike) -> None:
        """The same correction through filterpy's ``ExtendedKalmanFilter.update``.

        The reference the compiled :meth:`update` is tested against.
        """
        z = np.asarray(y, dtype=float).reshape(-1, 1)
        R = self._Rd if self._h else self.Rc
        self.kf.update(z, HJacobian=lambda _x: self.H, Hx=lambda x: self.H @ x, R=R)

    def x_view(self) -> FloatArray:
        """The current estimate without a copy (do not modify)."""
        return self.kf.x[:, 0]

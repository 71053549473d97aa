"""What the controller knows about the Twin Rotor MIMO System (thesis ch. 5).

The regressor form (5.20) ``x' = f0(x) + W(x, u) theta`` with the 16 parameters of
(5.51)-(5.52) (friction through ``sin(2 x1)``, see the plant notes), the static
decoupling of (5.7)-(5.10)::

    [y1''', y2''']^T = B(x, theta) + A(x, theta) [u_v, u_h]^T

with relative degree (3, 3) and the lower-triangular decoupling matrix
``A = [[A11, 0], [A21, A22]]``, ``A11 = th14 (2 th1 x5 + th2 - (2 th6 x5 + th7) x4 cos x1)``,
``A21 = -th14 (2 th11 x5 + th12)``, ``A22 = th16 (2 th8 x6 + th9)``; the output
derivatives used for certainty equivalence (5.15), and the thesis's model placement.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..core.kernels import ekf_predict_covariance
from .base import CompiledModel, vec

__all__ = [
    "BOX_LOWER",
    "BOX_UPPER",
    "NOMINAL_THETA",
    "SINGLE_MODEL",
    "THESIS_MODELS",
    "TRMSModel",
    "decoupling_matrix",
]

FloatArray = NDArray[np.float64]

#: Nominal parameters from Table 5.1 (plants notes).
NOMINAL_THETA = np.array([0.19853, 0.43235, 4.70588, 0.08824, 0.23971, 0.003077, 0.006702,
                          1.0, 4.5, 5.0, 0.23625, 0.5145, 0.90909, 1.0, 1.0, 0.8])

#: The four models of (5.53). Models 1 and 2 are printed with 15 entries; as the
#: notes say, model 1 gets th8 = -1 at position 8 (th8 = th1 as in models 3, 4) and
#: model 2 gets its missing trailing one (th13..16 = 1).
THESIS_MODELS = np.array([
    [-1, -1, 3, -1, -1, -1, -1, -1, 3, 3, -2, -2, -1, -1, -1, -1],
    [1, 1, 4, 0, 1, 0, 0, 1, 4, 4, -1, -1, 1, 1, 1, 1],
    [2, 2, 7, 1, 2, 1, 1, 2, 7, 7, 0, 0, 2, 2, 2, 2],
    [3, 3, 8, 2, 3, 2, 2, 3, 8, 8, 1, 1, 3, 3, 3, 3],
], dtype=float)

#: The single-model start of Section 5.7.
SINGLE_MODEL = np.array([3, 3, 8, 2, 3, 2, 2, 3, 8, 8, -2, -2, 3, 3, 3, 3], dtype=float)

#: The parameter box spanned by the thesis's models (model 1 to model 4).
BOX_LOWER = THESIS_MODELS[0].copy()
BOX_UPPER = THESIS_MODELS[3].copy()


def decoupling_matrix(x: FloatArray, th: FloatArray) -> FloatArray:
    """The 2 x 2 decoupling matrix A(x, theta) of (5.8)."""
    x1, x4, x5, x6 = x[0], x[3], x[4], x[5]
    a11 = th[13] * (2 * th[0] * x5 + th[1] - (2 * th[5] * x5 + th[6]) * x4 * math.cos(x1))
    a21 = -th[13] * (2 * th[10] * x5 + th[11])
    a22 = th[15] * (2 * th[7] * x6 + th[8])
    return np.array([[a11, 0.0], [a21, a22]])


@njit(cache=True)
def _f(x, u, t):  # pragma: no cover - compiled
    """(5.51) at parameter ``t``."""
    x1, x2, x4, x5, x6 = x[0], x[1], x[3], x[4], x[5]
    c1 = math.cos(x1)
    out = np.empty(6)
    out[0] = x2
    out[1] = (t[0] * x5 * x5 + t[1] * x5 - t[2] * math.sin(x1) - t[3] * x2
              + t[4] * x4 * x4 * math.sin(2 * x1) - (t[5] * x5 * x5 + t[6] * x5) * x4 * c1)
    out[2] = x4
    out[3] = t[7] * x6 * x6 + t[8] * x6 - t[9] * x4 - t[10] * x5 * x5 - t[11] * x5
    out[4] = -t[12] * x5 + t[13] * u[0]
    out[5] = -t[14] * x6 + t[15] * u[1]
    return out


@njit(cache=True)
def _rk4(x, u, t, h):  # pragma: no cover - compiled
    k1 = _f(x, u, t)
    k2 = _f(x + 0.5 * h * k1, u, t)
    k3 = _f(x + 0.5 * h * k2, u, t)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + _f(x + h * k3, u, t))


@njit(cache=True)
def _jacobian(x, t):  # pragma: no cover - compiled
    x1, x4, x5, x6 = x[0], x[3], x[4], x[5]
    s1, c1 = math.sin(x1), math.cos(x1)
    J = np.zeros((6, 6))
    J[0, 1] = 1.0
    J[1, 0] = (-t[2] * c1 + 2 * t[4] * x4 * x4 * math.cos(2 * x1)
               + (t[5] * x5 * x5 + t[6] * x5) * x4 * s1)
    J[1, 1] = -t[3]
    J[1, 3] = 2 * t[4] * x4 * math.sin(2 * x1) - (t[5] * x5 * x5 + t[6] * x5) * c1
    J[1, 4] = 2 * t[0] * x5 + t[1] - (2 * t[5] * x5 + t[6]) * x4 * c1
    J[2, 3] = 1.0
    J[3, 3] = -t[9]
    J[3, 4] = -2 * t[10] * x5 - t[11]
    J[3, 5] = 2 * t[7] * x6 + t[8]
    J[4, 4] = -t[12]
    J[5, 5] = -t[14]
    return J


@njit(cache=True)
def _regressor(x, u):  # pragma: no cover - compiled
    x1, x2, x4, x5, x6 = x[0], x[1], x[3], x[4], x[5]
    f0 = np.zeros(6)
    f0[0] = x2
    f0[2] = x4
    W = np.zeros((6, 16))
    c1 = math.cos(x1)
    W[1, 0] = x5 * x5
    W[1, 1] = x5
    W[1, 2] = -math.sin(x1)
    W[1, 3] = -x2
    W[1, 4] = x4 * x4 * math.sin(2 * x1)
    W[1, 5] = -x4 * x5 * x5 * c1
    W[1, 6] = -x4 * x5 * c1
    W[3, 7] = x6 * x6
    W[3, 8] = x6
    W[3, 9] = -x4
    W[3, 10] = -x5 * x5
    W[3, 11] = -x5
    W[4, 12] = -x5
    W[4, 13] = u[0]
    W[5, 14] = -x6
    W[5, 15] = u[1]
    return f0, W


@njit(cache=True)
def _control_terms(x, t):  # pragma: no cover - compiled
    """See :meth:`TRMSModel.control_terms`."""
    x1, x2, x3, x4, x5, x6 = x[0], x[1], x[2], x[3], x[4], x[5]
    s1, c1 = math.sin(x1), math.cos(x1)
    s2x, c2x = math.sin(2 * x1), math.cos(2 * x1)
    g = t[5] * x5 * x5 + t[6] * x5
    F2 = (t[0] * x5 * x5 + t[1] * x5 - t[2] * s1 - t[3] * x2 + t[4] * x4 * x4 * s2x
          - g * x4 * c1)
    F4 = t[7] * x6 * x6 + t[8] * x6 - t[9] * x4 - t[10] * x5 * x5 - t[11] * x5
    d1 = -t[2] * c1 + 2 * t[4] * x4 * x4 * c2x + g * x4 * s1
    d4 = 2 * t[4] * x4 * s2x - g * c1
    d5 = 2 * t[0] * x5 + t[1] - (2 * t[5] * x5 + t[6]) * x4 * c1
    e5 = -2 * t[10] * x5 - t[11]
    e6 = 2 * t[7] * x6 + t[8]
    B = np.empty(2)
    B[0] = d1 * x2 - t[3] * F2 + d4 * F4 - d5 * t[12] * x5
    B[1] = -t[9] * F4 - e5 * t[12] * x5 - e6 * t[14] * x6
    A = np.empty((2, 2))
    A[0, 0], A[0, 1], A[1, 0], A[1, 1] = t[13] * d5, 0.0, t[13] * e5, t[15] * e6
    yh = np.empty((2, 3))
    yh[0, 0], yh[0, 1], yh[0, 2] = x1, x2, F2
    yh[1, 0], yh[1, 1], yh[1, 2] = x3, x4, F4
    return B, A, yh


@njit(cache=True)
def _ekf_predict(x, u, t, h, P, Qd):  # pragma: no cover - compiled
    """The EKF's prediction: RK4 of the state, covariance through the Jacobian (A.4.2)."""
    return _rk4(x, u, t, h), ekf_predict_covariance(P, _jacobian(x, t), h, Qd)


class TRMSModel(CompiledModel):
    """Regressor form (5.20), dynamics, Jacobian and linearization terms of (5.51) (the
    shared methods are :class:`~.base.CompiledModel`'s)."""

    name = "trms"
    kind = "linear"
    n, p, m = 6, 16, 2
    gamma = (3, 3)

    _k_regressor = staticmethod(_regressor)
    _k_f = staticmethod(_f)
    _k_rk4 = staticmethod(_rk4)
    _k_ekf_predict = staticmethod(_ekf_predict)

    @staticmethod
    def _F2(x: FloatArray, th: FloatArray) -> float:
        x1, x2, x4, x5 = x[0], x[1], x[3], x[4]
        c1 = math.cos(x1)
        return (th[0] * x5 * x5 + th[1] * x5 - th[2] * math.sin(x1) - th[3] * x2
                + th[4] * x4 * x4 * math.sin(2 * x1) - th[5] * x4 * x5 * x5 * c1
                - th[6] * x4 * x5 * c1)

    @staticmethod
    def _F4(x: FloatArray, th: FloatArray) -> float:
        x4, x5, x6 = x[3], x[4], x[5]
        return (th[7] * x6 * x6 + th[8] * x6 - th[9] * x4 - th[10] * x5 * x5 - th[11] * x5)

    def jacobian(self, x: FloatArray, u: FloatArray, th: FloatArray) -> FloatArray:
        """``df/dx`` of (5.51) (the EKF's F, eq. A.4.2)."""
        return _jacobian(vec(x, 6), vec(th, 16))

    def lie_terms(self, x: FloatArray, th: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(B, A)`` with ``y''' = B + A u`` (eq. 5.8-5.9)."""
        x1, x2, x4, x5, x6 = x[0], x[1], x[3], x[4], x[5]
        s1, c1 = math.sin(x1), math.cos(x1)
        F2, F4 = self._F2(x, th), self._F4(x, th)
        dF2_dx1 = (-th[2] * c1 + 2 * th[4] * x4 * x4 * math.cos(2 * x1)
                   + (th[5] * x5 * x5 + th[6] * x5) * x4 * s1)
        dF2_dx4 = 2 * th[4] * x4 * math.sin(2 * x1) - (th[5] * x5 * x5 + th[6] * x5) * c1
        dF2_dx5 = 2 * th[0] * x5 + th[1] - (2 * th[5] * x5 + th[6]) * x4 * c1
        dF4_dx5 = -2 * th[10] * x5 - th[11]
        dF4_dx6 = 2 * th[7] * x6 + th[8]
        B1 = dF2_dx1 * x2 - th[3] * F2 + dF2_dx4 * F4 - dF2_dx5 * th[12] * x5
        B2 = -th[9] * F4 - dF4_dx5 * th[12] * x5 - dF4_dx6 * th[14] * x6
        A = np.array([[th[13] * dF2_dx5, 0.0], [th[13] * dF4_dx5, th[15] * dF4_dx6]])
        return np.array([B1, B2]), A

    def control_terms(self, x: FloatArray, th: FloatArray
                      ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(B, A, yhat)`` of :meth:`lie_terms` and :meth:`output_derivatives` in one pass."""
        return _control_terms(vec(x, 6), vec(th, 16))

    def output_derivatives(self, x: FloatArray, th: FloatArray) -> FloatArray:
        """``[[y1, y1', y1''], [y2, y2', y2'']]`` at the estimate (certainty equivalence)."""
        return np.array([[x[0], x[1], self._F2(x, th)], [x[2], x[3], self._F4(x, th)]])

"""What the controller knows about the 3-DOF helicopter (thesis ch. 6, eq. 6.19).

Regressor form ``x' = f0(x) + W(x, u) theta`` with the ten parameters of (6.20)
(plant notes: J_elevation = 0.86, th5 with (Mf - Mb)). The static decoupling
matrix ``[[th4 cos x3, 0], [th10 sin x3, 0]]`` is singular everywhere (u2 never
appears in y''), so the controller extends u1 through a double integrator,
``u1 = z1, z1' = z2, z2' = ubar1``; the extended system has vector relative
degree (4, 4) and the decoupling matrix

    [[th4 cos x3, -th4 th8 z1 sin x3], [th10 sin x3, th10 th8 z1 cos x3]],

with determinant ``th4 th8 th10 z1``: nonsingular whenever the thrust u1 is not 0.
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
    "HeliModel",
]

FloatArray = NDArray[np.float64]

NOMINAL_THETA = np.array([-1.378, -2.054, -0.00116, 0.3605, 0.0, -6.153, -0.0227, 2.011,
                          -0.0061, -0.378])

#: The four models of (6.21); Model 1 is also the single model's start.
THESIS_MODELS = np.array([
    [-2.5, -3.0, -0.5, 0.1, -0.8, -8.0, -0.8, 1.5, -0.8, -0.8],
    [-2.0, -2.4, -0.3, 0.3, -0.4, -7.0, -0.6, 1.7, -0.5, -0.6],
    [-1.4, -1.8, -0.1, 0.4, 0.1, -6.0, -0.3, 2.0, -0.2, -0.4],
    [-0.8, -1.2, 0.0, 0.6, 0.5, -5.2, 0.0, 2.2, 0.0, -0.2],
])
SINGLE_MODEL = THESIS_MODELS[0].copy()
BOX_LOWER = THESIS_MODELS[0].copy()
BOX_UPPER = THESIS_MODELS[3].copy()


@njit(cache=True)
def _f(x, u, t):  # pragma: no cover - compiled
    """(6.19) at parameter ``t`` (the equations are in :func:`_f_into`)."""
    out = np.empty(6)
    _f_into(x, u, t, out)
    return out


@njit(cache=True)
def _rk4(x, u, t, h):  # pragma: no cover - compiled
    out = np.empty(6)
    _rk4_into(x, u, t, h, out, np.empty((5, 6)))
    return out


@njit(cache=True)
def _jacobian(x, u, t):  # pragma: no cover - compiled
    J = np.empty((6, 6))
    _jacobian_into(x, u, t, J)
    return J


@njit(cache=True)
def _regressor(x, u):  # pragma: no cover - compiled
    f0, W = np.empty(6), np.empty((6, 10))
    _regressor_into(x, u, f0, W)
    return f0, W


@njit(cache=True)
def _extension_terms(x, z, t):  # pragma: no cover - compiled
    """See :meth:`HeliModel.extension_terms` (the terms are in :func:`_extension_terms_into`)."""
    B, A, yh = np.empty(2), np.empty((2, 2)), np.empty((2, 4))
    _extension_terms_into(x, z, t, B, A, yh)
    return B, A, yh


@njit(cache=True)
def _f_into(x, u, t, out):  # pragma: no cover - compiled
    """(6.19) at parameter ``t`` into ``out`` (allocation-free, for the compiled loop)."""
    x1, x2, x3, x4, x6 = x[0], x[1], x[2], x[3], x[5]
    c3, s3 = math.cos(x3), math.sin(x3)
    out[0] = x2
    out[1] = t[0] * math.cos(x1) + t[1] * math.sin(x1) + t[2] * x2 + t[3] * c3 * u[0]
    out[2] = x4
    out[3] = t[4] * c3 + t[5] * s3 + t[6] * x4 + t[7] * u[1]
    out[4] = x6
    out[5] = t[8] * x6 + t[9] * s3 * u[0]


@njit(cache=True)
def _rk4_into(x, u, t, h, out, w):  # pragma: no cover - compiled
    """:func:`_rk4` into ``out`` (which may be ``x``); ``w`` is (5, 6) work.

    The same operations in the same order as the array expressions of
    :func:`_rk4`, so the result is its result to the last bit.
    """
    k1, k2, k3, k4, xs = w[0], w[1], w[2], w[3], w[4]
    _f_into(x, u, t, k1)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _f_into(xs, u, t, k2)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _f_into(xs, u, t, k3)
    for i in range(6):
        xs[i] = x[i] + h * k3[i]
    _f_into(xs, u, t, k4)
    c = h / 6.0
    for i in range(6):
        out[i] = x[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def _jacobian_into(x, u, t, J):  # pragma: no cover - compiled
    """:func:`_jacobian` into ``J`` (6 x 6)."""
    x1, x3, u1 = x[0], x[2], u[0]
    J[:] = 0.0
    J[0, 1] = J[2, 3] = J[4, 5] = 1.0
    J[1, 0] = -t[0] * math.sin(x1) + t[1] * math.cos(x1)
    J[1, 1] = t[2]
    J[1, 2] = -t[3] * math.sin(x3) * u1
    J[3, 2] = -t[4] * math.sin(x3) + t[5] * math.cos(x3)
    J[3, 3] = t[6]
    J[5, 2] = t[9] * math.cos(x3) * u1
    J[5, 5] = t[8]


@njit(cache=True)
def _regressor_into(x, u, f0, W):  # pragma: no cover - compiled
    """:func:`_regressor` into ``f0`` (6) and ``W`` (6 x 10)."""
    x1, x2, x3, x4, x6 = x[0], x[1], x[2], x[3], x[5]
    u1, u2 = u[0], u[1]
    f0[:] = 0.0
    f0[0], f0[2], f0[4] = x2, x4, x6
    W[:] = 0.0
    c3, s3 = math.cos(x3), math.sin(x3)
    W[1, 0], W[1, 1], W[1, 2], W[1, 3] = math.cos(x1), math.sin(x1), x2, c3 * u1
    W[3, 4], W[3, 5], W[3, 6], W[3, 7] = c3, s3, x4, u2
    W[5, 8], W[5, 9] = x6, s3 * u1


@njit(cache=True)
def _extension_terms_into(x, z, t, B, A, yh):  # pragma: no cover - compiled
    """:func:`_extension_terms` into ``B`` (2), ``A`` (2 x 2) and ``yh`` (2 x 4)."""
    x1, x2, x3, x4, x5, x6 = x[0], x[1], x[2], x[3], x[4], x[5]
    z1, z2 = z[0], z[1]
    s1, c1, s3, c3 = math.sin(x1), math.cos(x1), math.sin(x3), math.cos(x3)
    F1 = t[0] * c1 + t[1] * s1 + t[2] * x2 + t[3] * c3 * z1
    F2 = t[8] * x6 + t[9] * s3 * z1
    q1 = -t[0] * s1 + t[1] * c1
    g1 = q1 * x2 + t[2] * F1 + t[3] * (-s3 * x4 * z1 + c3 * z2)
    g2 = t[8] * F2 + t[9] * (c3 * x4 * z1 + s3 * z2)
    x4d0 = t[4] * c3 + t[5] * s3 + t[6] * x4  # pitch acceleration without u2
    dg1_dx1 = (-t[0] * c1 - t[1] * s1) * x2 + t[2] * q1
    dg1_dx2 = q1 + t[2] * t[2]
    dg1_dx3 = -t[2] * t[3] * s3 * z1 + t[3] * (-c3 * x4 * z1 - s3 * z2)
    dg1_dx4 = -t[3] * s3 * z1
    dg1_dz1 = t[2] * t[3] * c3 - t[3] * s3 * x4
    B[0] = dg1_dx1 * x2 + dg1_dx2 * F1 + dg1_dx3 * x4 + dg1_dx4 * x4d0 + dg1_dz1 * z2
    dg2_dx3 = t[8] * t[9] * c3 * z1 + t[9] * (-s3 * x4 * z1 + c3 * z2)
    dg2_dx4 = t[9] * c3 * z1
    dg2_dx6 = t[8] * t[8]
    dg2_dz1 = t[8] * t[9] * s3 + t[9] * c3 * x4
    B[1] = dg2_dx3 * x4 + dg2_dx4 * x4d0 + dg2_dx6 * F2 + dg2_dz1 * z2
    A[0, 0], A[0, 1], A[1, 0], A[1, 1] = t[3] * c3, dg1_dx4 * t[7], t[9] * s3, dg2_dx4 * t[7]
    yh[0, 0], yh[0, 1], yh[0, 2], yh[0, 3] = x1, x2, F1, g1
    yh[1, 0], yh[1, 1], yh[1, 2], yh[1, 3] = x5, x6, F2, g2


@njit(cache=True)
def _ekf_predict(x, u, t, h, P, Qd):  # pragma: no cover - compiled
    """The EKF's prediction: RK4 of the state, covariance through the Jacobian (A.4.2)."""
    return _rk4(x, u, t, h), ekf_predict_covariance(P, _jacobian(x, u, t), h, Qd)


class HeliModel(CompiledModel):
    """Regressor form, dynamics and Jacobian of (6.19), and the dynamic-extension
    linearization terms (the shared methods are :class:`~.base.CompiledModel`'s)."""

    name = "heli"
    kind = "linear"
    n, p, m = 6, 10, 2

    _k_regressor = staticmethod(_regressor)
    _k_f = staticmethod(_f)
    _k_rk4 = staticmethod(_rk4)
    _k_ekf_predict = staticmethod(_ekf_predict)

    def jacobian(self, x: FloatArray, u: FloatArray, th: FloatArray) -> FloatArray:
        """``df/dx`` of (6.19) (the EKF's F)."""
        return _jacobian(vec(x, 6), vec(u, 2), vec(th, 10))

    @staticmethod
    def hover_thrust(x: FloatArray, th: FloatArray) -> float:
        """Total voltage u1 that holds the elevation still at ``x`` (x2 = 0 in (6.19))."""
        t = th.tolist()
        x1, x3 = float(x[0]), float(x[2])
        return -(t[0] * math.cos(x1) + t[1] * math.sin(x1)) / (t[3] * math.cos(x3))

    def extension_terms(self, x: FloatArray, z: FloatArray, th: FloatArray
                        ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(B, A, yhat)`` with ``[y1'''', y2''''] = B + A [ubar1, u2]``.

        ``yhat`` is (2, 4): each output and its first three derivatives along the
        extended system at the estimate ``th`` (certainty equivalence).
        """
        return _extension_terms(vec(x, 6), vec(z, 2), vec(th, 10))

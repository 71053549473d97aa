"""The methods the MIMO plant models have alike over their compiled kernels.

A plant's module writes its equations as numba kernels over plain arrays (the
regressor form ``x' = f0(x) + W(x, u) theta``, the dynamics, one RK4 step, the
EKF's prediction) and its model class names them; :class:`CompiledModel` checks
the shapes of the arguments and calls them, so the bank, the EKF and the loops
see one interface whatever the plant.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["CompiledModel", "vec"]

FloatArray = NDArray[np.float64]


def vec(v: object, n: int) -> FloatArray:
    """``v`` as a float vector of ``n`` entries (a ``ValueError`` when it has not ``n``)."""
    return np.asarray(v, dtype=float).reshape(n)


class CompiledModel:
    """Regressor, dynamics, RK4 and EKF prediction of a model through its kernels.

    A subclass sets ``n``, ``p``, ``m`` (states, parameters, inputs) and the
    kernels ``_k_regressor(x, u) -> (f0, W)``, ``_k_f(x, u, theta) -> x'``,
    ``_k_rk4(x, u, theta, h) -> x`` and ``_k_ekf_predict(x, u, theta, h, P, Qd) ->
    (x, P)`` (as ``staticmethod``); its docstring names the equations.
    """

    n: int
    p: int
    m: int
    _k_regressor: Any
    _k_f: Any
    _k_rk4: Any
    _k_ekf_predict: Any

    def regressor(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(f0, W)`` of the regressor form at the state and input (compiled)."""
        return self._k_regressor(vec(x, self.n), vec(u, self.m))

    def f(self, x: FloatArray, u: FloatArray, th: FloatArray) -> FloatArray:
        """The dynamics ``x'`` at parameter ``th``."""
        return self._k_f(vec(x, self.n), vec(u, self.m), vec(th, self.p))

    def rk4(self, x: FloatArray, u: FloatArray, th: FloatArray, h: float) -> FloatArray:
        """One RK4 step of the dynamics with ``u`` held (the EKF's prediction, compiled)."""
        return self._k_rk4(vec(x, self.n), vec(u, self.m), vec(th, self.p), float(h))

    def ekf_predict(self, x: FloatArray, u: FloatArray, th: FloatArray, h: float,
                    P: FloatArray, Qd: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`rk4` of the state and the covariance prediction in one compiled call."""
        return self._k_ekf_predict(vec(x, self.n), vec(u, self.m), vec(th, self.p), float(h),
                                   P, Qd)

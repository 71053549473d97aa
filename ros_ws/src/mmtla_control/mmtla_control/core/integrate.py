"""Fixed-step Runge-Kutta integration with inputs held (zero-order hold)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["rk4_step", "rk4_step2"]

FloatArray = NDArray[np.float64]


def rk4_step(f: Callable[[FloatArray], FloatArray], y: FloatArray, h: float) -> FloatArray:
    """One classical RK4 step of the autonomous ODE ``y' = f(y)`` (inputs held)."""
    k1 = f(y)
    k2 = f(y + 0.5 * h * k1)
    k3 = f(y + 0.5 * h * k2)
    k4 = f(y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_step2(
    f: Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]],
    a: FloatArray,
    b: FloatArray,
    h: float,
) -> tuple[FloatArray, FloatArray]:
    """RK4 step for a state split in two arrays ``(a, b)`` with ``(a', b') = f(a, b)``."""
    a1, b1 = f(a, b)
    a2, b2 = f(a + 0.5 * h * a1, b + 0.5 * h * b1)
    a3, b3 = f(a + 0.5 * h * a2, b + 0.5 * h * b2)
    a4, b4 = f(a + h * a3, b + h * b3)
    s = h / 6.0
    return a + s * (a1 + 2.0 * a2 + 2.0 * a3 + a4), b + s * (b1 + 2.0 * b2 + 2.0 * b3 + b4)

"""Simulators of the four SISO benchmark plants, written from the physical equations.

Each is ``f(t, x, u, theta) -> x'`` (python-control's ``updfcn`` contract),
with ``theta`` the plant's true parameter vector at time ``t``. They are
deliberately not written from the regressor forms of ``plants.siso``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SIMULATORS", "cart_pendulum", "make_plant", "numerical_3_84", "numerical_4_48",
           "robot_arm"]

FloatArray = NDArray[np.float64]


def numerical_3_84(t: float, x: FloatArray, u: float, theta: FloatArray) -> FloatArray:
    """Eq. (3.84)."""
    x1, x2, x3 = x
    return np.array([math.cos(x2) + x3 + theta[0] * math.atan(x1), x1 - x2, u])


def robot_arm(t: float, x: FloatArray, u: float, theta: FloatArray,
              R: float = 5.0, L: float = 25e-3, kb: float = 0.90,
              B0: float = 16.25e-3, kt: float = 0.90) -> FloatArray:
    """Eq. (3.86): ``J_l q'' + B_f q' + L_l sin q = I_a``, ``L I_a' + R I_a + k_b q' = v``.

    ``theta = [1/J_l, -L_l/J_l]`` (the lumped, torque-constant-scaled values).
    """
    q, qd, ia = x
    Jl = 1.0 / theta[0]
    Ll = -theta[1] * Jl
    Bf = B0 / kt
    qdd = (ia - Bf * qd - Ll * math.sin(q)) / Jl
    iad = (u - R * ia - kb * qd) / L
    return np.array([qd, qdd, iad])


def numerical_4_48(t: float, x: FloatArray, u: float, theta: FloatArray) -> FloatArray:
    """Eq. (4.48)."""
    x1, x2 = x
    return np.array([x2, (x1 * x1 + u) / (math.exp(-x1 * x1) * (theta[0] + theta[1] * x2 * x2))])


def cart_pendulum(t: float, x: FloatArray, u: float, theta: FloatArray,
                  grav: float = 9.81) -> FloatArray:
    """Eq. (4.52) in the physical constants recovered from ``theta`` (4.54)."""
    x1, x2 = x
    mt = theta[0]  # M + m
    ml = -theta[1]  # m l
    half_len = 3.0 * theta[2] / (4.0 * mt)
    m = ml / half_len
    s, c = math.sin(x1), math.cos(x1)
    den = half_len * (4.0 / 3.0 - m * c * c / mt)
    acc = (grav * s - ml * x2 * x2 * s * c / mt + c * u / mt) / den
    return np.array([x2, acc])


SIMULATORS = {
    "numerical_3_84": numerical_3_84,
    "robot_arm": robot_arm,
    "numerical_4_48": numerical_4_48,
    "cart_pendulum": cart_pendulum,
}


def make_plant(scn: Any, fidelity: str | None = None) -> Any:
    """The simulator of a scenario's plant (the registry's factory; one fidelity only)."""
    return SIMULATORS[scn.plant]

"""What the controller knows about the four SISO benchmark plants (thesis ch. 3-4).

Each class gives the regressor form used by the estimator bank and the Lie
derivative terms used by the linearizing controller. They are written from the
thesis's regressor and Lie-derivative expressions; the simulators in
``mmtla_control.simulators.siso`` are written independently from the physical
equations, and the tests hold the two against each other.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["MODELS", "CartPendulum", "Numerical384", "Numerical448", "RobotArm"]

FloatArray = NDArray[np.float64]


class Numerical384:
    """Case 3.1, eq. (3.84)-(3.85): ``x1' = cos x2 + x3 + theta atan x1``.

    Relative degree 2; ``L_f^2 h`` contains ``theta`` and ``theta^2``, so the
    multilinear vector is ``P = [1, theta, theta^2]`` (eq. 3.4).
    """

    name = "numerical_3_84"
    kind = "linear"
    n, p, gamma = 3, 1, 2

    def regressor(self, x: FloatArray, u: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        x1, x2, x3 = x
        f0 = np.array([math.cos(x2) + x3, x1 - x2, float(u)])
        W = np.array([[math.atan(x1)], [0.0], [0.0]])
        return f0, W

    def multilinear(self, theta: FloatArray) -> FloatArray:
        th = float(theta[0])
        return np.array([1.0, th, th * th])

    def lie_terms(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        x1, x2, x3 = x
        q = 1.0 + x1 * x1
        F = np.array([-math.sin(x2) * (x1 - x2), (math.cos(x2) + x3) / q, math.atan(x1) / q])
        return F, np.array([1.0, 0.0, 0.0])

    def output_derivatives(self, x: FloatArray, theta: FloatArray) -> FloatArray:
        x1, x2, x3 = x
        return np.array([x1, math.cos(x2) + x3 + float(theta[0]) * math.atan(x1)])


class RobotArm:
    """Case 3.2, eq. (3.87)-(3.89): one-link arm on a brushed DC motor (Table 3.2).

    ``theta = [1/J_l, -L_l/J_l]``; relative degree 3;
    ``L_f^3 h = P^T F`` with ``P = [th1, th2, th1 th2, th1^2]`` and
    ``L_g L_f^2 h = rho0 th1``.
    """

    name = "robot_arm"
    kind = "linear"
    n, p, gamma = 3, 2, 3

    def __init__(self, R: float = 5.0, L: float = 25e-3, kb: float = 0.90,
                 B0: float = 16.25e-3, kt: float = 0.90) -> None:
        self.rho0 = 1.0 / L
        self.rho1 = -kb / L
        self.rho2 = -R / L
        self.Bf = B0 / kt

    def regressor(self, x: FloatArray, u: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        x1, x2, x3 = x
        f0 = np.array([x2, 0.0, self.rho1 * x2 + self.rho2 * x3 + self.rho0 * float(u)])
        W = np.array([[0.0, 0.0], [-self.Bf * x2 + x3, math.sin(x1)], [0.0, 0.0]])
        return f0, W

    def multilinear(self, theta: FloatArray) -> FloatArray:
        t1, t2 = float(theta[0]), float(theta[1])
        return np.array([t1, t2, t1 * t2, t1 * t1])

    def lie_terms(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        x1, x2, x3 = x
        Bf = self.Bf
        F = np.array([
            self.rho1 * x2 + self.rho2 * x3,
            x2 * math.cos(x1),
            -Bf * math.sin(x1),
            Bf * Bf * x2 - Bf * x3,
        ])
        return F, np.array([self.rho0, 0.0, 0.0, 0.0])

    def output_derivatives(self, x: FloatArray, theta: FloatArray) -> FloatArray:
        x1, x2, x3 = x
        t1, t2 = float(theta[0]), float(theta[1])
        return np.array([x1, x2, t2 * math.sin(x1) - self.Bf * t1 * x2 + t1 * x3])


class Numerical448:
    """Case 4.1, eq. (4.48): ``x2' = (x1^2 + u) / (exp(-x1^2) (th1 + th2 x2^2))``.

    In the form (4.1)-(4.2): ``f0 = x1^2``, ``w_f = 0``,
    ``w_d = exp(-x1^2) [1, x2^2]``, ``g = 1``.
    """

    name = "numerical_4_48"
    kind = "nonlinear"
    n, p = 2, 2

    def np_terms(self, x: FloatArray) -> tuple[float, FloatArray, FloatArray, float]:
        x1, x2 = x
        ex = math.exp(-x1 * x1)
        return x1 * x1, np.zeros(2), np.array([ex, ex * x2 * x2]), 1.0


class CartPendulum:
    """Case 4.2, eq. (4.53)-(4.55): ``theta = [M + m, -m l, 4 l (M + m) / 3]``.

    ``w_f = [grav sin x1, x2^2 sin x1 cos x1, 0]``, ``w_d = [0, cos^2 x1, 1]``,
    ``g = cos x1`` (nonzero only for ``|x1| < pi/2``).
    """

    name = "cart_pendulum"
    kind = "nonlinear"
    n, p = 2, 3

    def __init__(self, grav: float = 9.81) -> None:
        self.grav = grav

    def np_terms(self, x: FloatArray) -> tuple[float, FloatArray, FloatArray, float]:
        x1, x2 = x
        s, c = math.sin(x1), math.cos(x1)
        wf = np.array([self.grav * s, x2 * x2 * s * c, 0.0])
        wd = np.array([0.0, c * c, 1.0])
        return 0.0, wf, wd, c


MODELS: dict[str, type] = {
    cls.name: cls for cls in (Numerical384, RobotArm, Numerical448, CartPendulum)
}
